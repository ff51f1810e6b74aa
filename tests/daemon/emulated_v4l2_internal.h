// Helpers shared by the files of the emulated V4L2 device (emulated_v4l2.cc,
// emulated_v4l2_ioctl.cc): names for the ioctl log and error messages,
// format arithmetic. Thread-compatible.
#pragma once

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include "tests/daemon/emulated_v4l2.h"

namespace umbra::emulated_v4l2_internal {

inline constexpr std::uint32_t kPageSize = 4096;
inline const auto kNever = std::chrono::steady_clock::time_point::max();

inline std::string Fourcc(std::uint32_t f) {
  std::string s;
  for (int i = 0; i < 4; ++i) s += static_cast<char>((f >> (8 * i)) & 0xff);
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

inline const char* ErrName(int e) {
  switch (e) {
    case EINVAL: return "EINVAL";
    case ENOTTY: return "ENOTTY";
    case EBUSY: return "EBUSY";
    case EAGAIN: return "EAGAIN";
    case ENODEV: return "ENODEV";
    case EACCES: return "EACCES";
    case ERANGE: return "ERANGE";
    case EBADF: return "EBADF";
    case ENOENT: return "ENOENT";
    case EIO: return "EIO";
    default: return "E?";
  }
}

inline const char* IoctlName(unsigned long request) {
  switch (request) {
    case VIDIOC_QUERYCAP: return "QUERYCAP";
    case VIDIOC_ENUM_FMT: return "ENUM_FMT";
    case VIDIOC_G_FMT: return "G_FMT";
    case VIDIOC_S_FMT: return "S_FMT";
    case VIDIOC_TRY_FMT: return "TRY_FMT";
    case VIDIOC_G_PARM: return "G_PARM";
    case VIDIOC_S_PARM: return "S_PARM";
    case VIDIOC_QUERY_EXT_CTRL: return "QUERY_EXT_CTRL";
    case VIDIOC_QUERYCTRL: return "QUERYCTRL";
    case VIDIOC_G_CTRL: return "G_CTRL";
    case VIDIOC_S_CTRL: return "S_CTRL";
    case VIDIOC_REQBUFS: return "REQBUFS";
    case VIDIOC_QUERYBUF: return "QUERYBUF";
    case VIDIOC_QBUF: return "QBUF";
    case VIDIOC_DQBUF: return "DQBUF";
    case VIDIOC_STREAMON: return "STREAMON";
    case VIDIOC_STREAMOFF: return "STREAMOFF";
    default: return "UNKNOWN_IOCTL";
  }
}

inline int BytesPerPixel(std::uint32_t fourcc) {
  switch (fourcc) {
    case V4L2_PIX_FMT_GREY: return 1;
    case V4L2_PIX_FMT_RGB24:
    case V4L2_PIX_FMT_BGR24: return 3;
    case V4L2_PIX_FMT_MJPEG:
    case V4L2_PIX_FMT_JPEG: return 0;  // compressed
    default: return 2;                 // Y16, YUYV, UYVY, RGB565, ...
  }
}

inline v4l2_fract FpsToFract(double fps) {
  if (std::abs(fps - std::round(fps)) < 1e-9) return {1, static_cast<std::uint32_t>(std::round(fps))};
  return {1000, static_cast<std::uint32_t>(std::round(fps * 1000))};
}

inline std::string CopyName(char* dst, size_t size, const std::string& src) {
  std::snprintf(dst, size, "%s", src.c_str());
  return src;
}

inline std::string ClassName(std::uint32_t ctrl_class) {
  switch (ctrl_class) {
    case V4L2_CTRL_CLASS_USER: return "User Controls";
    case V4L2_CTRL_CLASS_CAMERA: return "Camera Controls";
    case V4L2_CTRL_CLASS_IMAGE_SOURCE: return "Image Source Controls";
    default: return "Controls";
  }
}

}  // namespace umbra::emulated_v4l2_internal
