// The emulated V4L2 device; the rules it follows are listed in emulated_v4l2.h.
#include "tests/daemon/emulated_v4l2.h"

#include <fcntl.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <set>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace umbra {
namespace {

constexpr std::uint32_t kPageSize = 4096;
const auto kNever = std::chrono::steady_clock::time_point::max();

std::string Fourcc(std::uint32_t f) {
  std::string s;
  for (int i = 0; i < 4; ++i) s += static_cast<char>((f >> (8 * i)) & 0xff);
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

const char* ErrName(int e) {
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

const char* IoctlName(unsigned long request) {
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

int BytesPerPixel(std::uint32_t fourcc) {
  switch (fourcc) {
    case V4L2_PIX_FMT_GREY: return 1;
    case V4L2_PIX_FMT_RGB24:
    case V4L2_PIX_FMT_BGR24: return 3;
    case V4L2_PIX_FMT_MJPEG:
    case V4L2_PIX_FMT_JPEG: return 0;  // compressed
    default: return 2;                 // Y16, YUYV, UYVY, RGB565, ...
  }
}

v4l2_fract FpsToFract(double fps) {
  if (std::abs(fps - std::round(fps)) < 1e-9) return {1, static_cast<std::uint32_t>(std::round(fps))};
  return {1000, static_cast<std::uint32_t>(std::round(fps * 1000))};
}

std::string CopyName(char* dst, size_t size, const std::string& src) {
  std::snprintf(dst, size, "%s", src.c_str());
  return src;
}

std::string ClassName(std::uint32_t ctrl_class) {
  switch (ctrl_class) {
    case V4L2_CTRL_CLASS_USER: return "User Controls";
    case V4L2_CTRL_CLASS_CAMERA: return "Camera Controls";
    case V4L2_CTRL_CLASS_IMAGE_SOURCE: return "Image Source Controls";
    default: return "Controls";
  }
}

}  // namespace

std::vector<std::uint8_t> DefaultEmulatedFrame(const EmulatedFrameInfo& info) {
  const int w = info.width, h = info.height;
  const std::uint32_t bpl = info.bytesperline;
  std::vector<std::uint8_t> out;
  switch (info.fourcc) {
    case V4L2_PIX_FMT_GREY:
      out.assign(size_t(bpl) * h, 0);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) out[size_t(y) * bpl + x] = static_cast<std::uint8_t>(x + 2 * y + info.index);
      return out;
    case V4L2_PIX_FMT_Y16:
      out.assign(size_t(bpl) * h, 0);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          const auto v = static_cast<std::uint16_t>(x + 256 * y + info.index);
          out[size_t(y) * bpl + 2 * x] = static_cast<std::uint8_t>(v & 0xff);  // little-endian
          out[size_t(y) * bpl + 2 * x + 1] = static_cast<std::uint8_t>(v >> 8);
        }
      return out;
    case V4L2_PIX_FMT_YUYV:
      out.assign(size_t(bpl) * h, 0);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          out[size_t(y) * bpl + 2 * x] = static_cast<std::uint8_t>(x + 2 * y + info.index);
          out[size_t(y) * bpl + 2 * x + 1] = 128;  // U for even x, V for odd x
        }
      return out;
    case V4L2_PIX_FMT_MJPEG: {
      cv::Mat grey(h, w, CV_8UC1);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) grey.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(x + 2 * y + info.index);
      cv::Mat bgr;
      cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
      cv::imencode(".jpg", bgr, out);
      return out;
    }
    default: out.assign(bpl ? size_t(bpl) * h : size_t(w) * h * 2, 0x55); return out;
  }
}

std::vector<EmulatedControl> TypicalUvcControls() {
  std::vector<EmulatedControl> c;
  c.push_back({V4L2_CID_BRIGHTNESS, "Brightness", V4L2_CTRL_TYPE_INTEGER, -64, 64, 1, 0, 0, 0});
  c.push_back({V4L2_CID_CONTRAST, "Contrast", V4L2_CTRL_TYPE_INTEGER, 0, 64, 1, 32, 0, 0});
  c.push_back({V4L2_CID_GAIN, "Gain", V4L2_CTRL_TYPE_INTEGER, 0, 100, 1, 0, 0, 0});
  c.push_back({V4L2_CID_AUTO_WHITE_BALANCE, "White Balance, Automatic", V4L2_CTRL_TYPE_BOOLEAN, 0, 1, 1, 1, 0, 0});
  c.push_back({V4L2_CID_WHITE_BALANCE_TEMPERATURE, "White Balance Temperature", V4L2_CTRL_TYPE_INTEGER, 2800, 6500, 1,
               4600, V4L2_CTRL_FLAG_INACTIVE, 0});
  c.push_back({V4L2_CID_POWER_LINE_FREQUENCY, "Power Line Frequency", V4L2_CTRL_TYPE_MENU, 0, 2, 1, 1, 0, 0});
  // UVC cameras usually offer only manual and aperture priority.
  c.push_back({V4L2_CID_EXPOSURE_AUTO, "Auto Exposure", V4L2_CTRL_TYPE_MENU, 0, 3, 1, V4L2_EXPOSURE_APERTURE_PRIORITY,
               0, (1u << V4L2_EXPOSURE_AUTO) | (1u << V4L2_EXPOSURE_SHUTTER_PRIORITY)});
  c.push_back({V4L2_CID_EXPOSURE_ABSOLUTE, "Exposure Time, Absolute", V4L2_CTRL_TYPE_INTEGER, 1, 5000, 1, 157,
               V4L2_CTRL_FLAG_INACTIVE, 0});
  return c;
}

EmulatedV4l2Device::EmulatedV4l2Device(EmulatedV4l2Config config) : config_(std::move(config)) {
  if (!config_.generator) config_.generator = DefaultEmulatedFrame;
  ResetDeviceLocked();
  LoadNextFrameLocked();
}

EmulatedV4l2Device::~EmulatedV4l2Device() = default;

void EmulatedV4l2Device::Log(const std::string& entry) { log_.push_back(entry); }

int EmulatedV4l2Device::Fail(int error, const std::string& entry) {
  Log(entry + " -> " + ErrName(error));
  errno = error;
  return -1;
}

void EmulatedV4l2Device::ResetDeviceLocked() {
  FreeBuffersLocked();
  streaming_ = false;
  owner_fd_ = -1;
  sequence_ = 0;
  controls_.clear();
  std::set<std::uint32_t> classes;
  for (const EmulatedControl& c : config_.controls) {
    controls_.push_back(Control{c, c.default_value});
    classes.insert(V4L2_CTRL_ID2CLASS(c.id));
  }
  // v4l2-ctrls adds a read-only, write-only class control per class.
  for (const std::uint32_t cls : classes) {
    EmulatedControl c;
    c.id = cls | 1;
    c.name = ClassName(cls);
    c.type = V4L2_CTRL_TYPE_CTRL_CLASS;
    c.flags = V4L2_CTRL_FLAG_READ_ONLY | V4L2_CTRL_FLAG_WRITE_ONLY;
    controls_.push_back(Control{c, 0});
  }
  std::sort(controls_.begin(), controls_.end(),
            [](const Control& a, const Control& b) { return a.info.id < b.info.id; });
  format_ = v4l2_pix_format{};
  if (!config_.formats.empty()) {
    format_.pixelformat = config_.formats[0].fourcc;
    if (!config_.formats[0].sizes.empty()) {
      format_.width = static_cast<std::uint32_t>(config_.formats[0].sizes[0].first);
      format_.height = static_cast<std::uint32_t>(config_.formats[0].sizes[0].second);
    }
    SnapFormat(&format_);
  }
  fps_ = config_.frame_rates.empty() ? 30 : config_.frame_rates[0];
}

void EmulatedV4l2Device::FillBytesPerLine(v4l2_pix_format* pix) const {
  const int bpp = BytesPerPixel(pix->pixelformat);
  if (bpp == 0) {
    pix->bytesperline = 0;
    pix->sizeimage = pix->width * pix->height * 2;  // worst-case compressed size
  } else {
    pix->bytesperline = pix->width * static_cast<std::uint32_t>(bpp) + static_cast<std::uint32_t>(config_.row_padding);
    pix->sizeimage = pix->bytesperline * pix->height;
  }
}

void EmulatedV4l2Device::SnapFormat(v4l2_pix_format* pix) const {
  // Drivers must not reject an unsupported format: they pick one they have.
  const EmulatedFormat* format = &config_.formats[0];
  for (const EmulatedFormat& f : config_.formats)
    if (f.fourcc == pix->pixelformat) format = &f;
  const std::uint32_t want_w = pix->width, want_h = pix->height;
  *pix = v4l2_pix_format{};
  pix->pixelformat = format->fourcc;
  // v4l2_find_nearest_size: least |dw| + |dh|.
  long best = -1;
  for (const auto& [w, h] : format->sizes) {
    const long error = std::labs(long(w) - long(want_w)) + std::labs(long(h) - long(want_h));
    if (best < 0 || error < best) {
      best = error;
      pix->width = static_cast<std::uint32_t>(w);
      pix->height = static_cast<std::uint32_t>(h);
    }
  }
  pix->field = V4L2_FIELD_NONE;
  pix->colorspace = format->fourcc == V4L2_PIX_FMT_MJPEG ? V4L2_COLORSPACE_JPEG : V4L2_COLORSPACE_SRGB;
  FillBytesPerLine(pix);
}

EmulatedV4l2Device::Control* EmulatedV4l2Device::FindControl(std::uint32_t id) {
  for (Control& c : controls_)
    if (c.info.id == id) return &c;
  return nullptr;
}

const EmulatedV4l2Device::Control* EmulatedV4l2Device::NextControl(std::uint32_t after) const {
  for (const Control& c : controls_)  // sorted by id
    if (c.info.id > after) return &c;
  return nullptr;
}

bool EmulatedV4l2Device::ControlLocked(std::uint32_t id) const {
  if (!config_.lock_manual_controls) return false;
  auto value_of = [&](std::uint32_t auto_id, std::int64_t* value) {
    for (const Control& c : controls_)
      if (c.info.id == auto_id) {
        *value = c.value;
        return true;
      }
    return false;
  };
  std::int64_t v = 0;
  switch (id) {
    case V4L2_CID_EXPOSURE_ABSOLUTE:
      return value_of(V4L2_CID_EXPOSURE_AUTO, &v) && v != V4L2_EXPOSURE_MANUAL && v != V4L2_EXPOSURE_SHUTTER_PRIORITY;
    case V4L2_CID_GAIN: return value_of(V4L2_CID_AUTOGAIN, &v) && v != 0;
    case V4L2_CID_WHITE_BALANCE_TEMPERATURE: return value_of(V4L2_CID_AUTO_WHITE_BALANCE, &v) && v != 0;
    default: return false;
  }
}

void EmulatedV4l2Device::LoadNextFrameLocked() {
  const auto it = config_.script.find(frame_index_);
  current_ = it != config_.script.end() ? it->second : EmulatedFrameBehaviour{};
  pending_since_ = std::chrono::steady_clock::now();
}

void EmulatedV4l2Device::FreeBuffersLocked() {
  for (auto& [addr, m] : mappings_) m.buffer = -1;  // the memory lives on until munmap
  buffers_.clear();
  queue_.clear();
}

void EmulatedV4l2Device::UnplugLocked(int replug_after_opens) {
  present_ = false;
  opens_until_replug_ = replug_after_opens;
  for (auto& [fd, f] : fds_) f.dead = true;
  FreeBuffersLocked();
  streaming_ = false;
  owner_fd_ = -1;
  Log("UNPLUG");
  changed_.notify_all();
}

void EmulatedV4l2Device::Unplug(int replug_after_opens) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (present_) UnplugLocked(replug_after_opens);
}

void EmulatedV4l2Device::Replug() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (present_) return;
  present_ = true;
  ResetDeviceLocked();
  Log("REPLUG");
}

int EmulatedV4l2Device::FrameReadyLocked(std::chrono::steady_clock::time_point* ready_at) {
  *ready_at = kNever;
  if (!present_) return -1;
  if (!streaming_) return 0;
  if (current_.unplug) {
    const int replug = current_.replug_after_opens;
    ++frame_index_;  // the unplug takes the place of this frame
    LoadNextFrameLocked();
    UnplugLocked(replug);
    return -1;
  }
  if (current_.stall || queue_.empty()) return 0;
  const auto at = pending_since_ + std::chrono::milliseconds(current_.ready_after_ms);
  if (std::chrono::steady_clock::now() < at) {
    *ready_at = at;
    return 0;
  }
  return 1;
}

int EmulatedV4l2Device::DeliverLocked(v4l2_buffer* b) {
  const int index = queue_.front();
  queue_.erase(queue_.begin());
  Buffer& buffer = buffers_[static_cast<size_t>(index)];
  sequence_ += current_.sequence_jump;
  ticks_ += current_.sequence_jump;

  std::uint32_t bytesused = 0;
  std::vector<std::uint8_t>& memory = *buffer.memory;
  if (current_.error_flag) {
    std::fill(memory.begin(), memory.end(), 0xa5);
    bytesused = format_.sizeimage;
  } else {
    EmulatedFrameInfo info;
    info.index = frame_index_;
    info.fourcc = format_.pixelformat;
    info.width = static_cast<int>(format_.width);
    info.height = static_cast<int>(format_.height);
    info.bytesperline = format_.bytesperline;
    std::vector<std::uint8_t> payload = config_.generator(info);
    if (current_.corrupt) std::fill(payload.begin(), payload.end(), 0);
    const size_t n = std::min<size_t>(payload.size(), format_.sizeimage);
    std::copy(payload.begin(), payload.begin() + static_cast<std::ptrdiff_t>(n), memory.begin());
    bytesused = static_cast<std::uint32_t>(current_.short_payload ? n / 2 : n);
  }
  buffer.state = Buffer::State::kDequeued;

  const double t = config_.start_time_s + double(ticks_) / fps_;
  const std::uint32_t type = b->type, mem = b->memory;
  *b = v4l2_buffer{};
  b->index = static_cast<std::uint32_t>(index);
  b->type = type;
  b->memory = mem;
  b->bytesused = bytesused;
  b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_EOF |
             (buffer.mappings > 0 ? V4L2_BUF_FLAG_MAPPED : 0u) | (current_.error_flag ? V4L2_BUF_FLAG_ERROR : 0u);
  b->field = V4L2_FIELD_NONE;
  b->timestamp.tv_sec = static_cast<time_t>(std::floor(t));
  b->timestamp.tv_usec = static_cast<suseconds_t>(std::llround((t - std::floor(t)) * 1e6));
  if (b->timestamp.tv_usec >= 1000000) {
    b->timestamp.tv_sec += 1;
    b->timestamp.tv_usec -= 1000000;
  }
  b->sequence = sequence_;
  b->m.offset = buffer.offset;
  b->length = format_.sizeimage;
  Log("DQBUF " + std::to_string(index) + " seq " + std::to_string(sequence_) + (current_.error_flag ? " ERROR" : ""));

  ++sequence_;
  ++ticks_;
  ++frame_index_;
  LoadNextFrameLocked();
  return 0;
}

int EmulatedV4l2Device::Open(const std::string& path, int flags) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++open_attempts_;
  if (path != config_.path) return Fail(ENOENT, "open " + path);
  if (!present_) {
    if (opens_until_replug_ != 0) {
      if (opens_until_replug_ > 0) --opens_until_replug_;
      return Fail(ENOENT, "open " + path);
    }
    present_ = true;  // the camera has come back: it starts from its defaults
    ResetDeviceLocked();
    Log("REPLUG");
  }
  const int fd = next_fd_++;
  fds_[fd] = Fd{flags, false};
  Log("open " + path);
  return fd;
}

int EmulatedV4l2Device::Close(int fd) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = fds_.find(fd);
  if (it == fds_.end()) return Fail(EBADF, "close");
  if (fd == owner_fd_) {  // the last close of the owner releases the queue
    streaming_ = false;
    FreeBuffersLocked();
    owner_fd_ = -1;
  }
  fds_.erase(it);
  Log("close");
  changed_.notify_all();
  return 0;
}

int EmulatedV4l2Device::Ioctl(int fd, unsigned long request, void* arg) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto it = fds_.find(fd);
  if (it == fds_.end()) return Fail(EBADF, IoctlName(request));
  if (it->second.dead) return Fail(ENODEV, IoctlName(request));
  if (arg == nullptr) return Fail(EINVAL, IoctlName(request));
  if (request == VIDIOC_DQBUF && !(it->second.flags & O_NONBLOCK)) {
    // A blocking DQBUF waits for a frame (or the unplug).
    for (;;) {
      std::chrono::steady_clock::time_point at;
      if (!streaming_ || FrameReadyLocked(&at) != 0) break;
      changed_.wait_until(lock, std::min(at, std::chrono::steady_clock::now() + std::chrono::milliseconds(100)));
    }
    if (fds_.at(fd).dead) return Fail(ENODEV, "DQBUF");
  }
  return DoIoctl(fd, request, arg);
}

int EmulatedV4l2Device::DoIoctl(int fd, unsigned long request, void* arg) {
  const std::string name = IoctlName(request);
  switch (request) {
    case VIDIOC_QUERYCAP: {
      auto* cap = static_cast<v4l2_capability*>(arg);
      *cap = v4l2_capability{};
      CopyName(reinterpret_cast<char*>(cap->driver), sizeof(cap->driver), config_.driver);
      CopyName(reinterpret_cast<char*>(cap->card), sizeof(cap->card), config_.card);
      CopyName(reinterpret_cast<char*>(cap->bus_info), sizeof(cap->bus_info), config_.bus_info);
      cap->version = (6u << 16) | (1u << 8);
      cap->device_caps = config_.device_caps;
      cap->capabilities = config_.device_caps | V4L2_CAP_DEVICE_CAPS;
      Log(name);
      return 0;
    }
    case VIDIOC_ENUM_FMT: {
      auto* d = static_cast<v4l2_fmtdesc*>(arg);
      if (d->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || d->index >= config_.formats.size())
        return Fail(EINVAL, name + " " + std::to_string(d->index));
      const EmulatedFormat& f = config_.formats[d->index];
      const std::uint32_t index = d->index, type = d->type;
      *d = v4l2_fmtdesc{};
      d->index = index;
      d->type = type;
      d->pixelformat = f.fourcc;
      d->flags = BytesPerPixel(f.fourcc) == 0 ? V4L2_FMT_FLAG_COMPRESSED : 0;
      CopyName(reinterpret_cast<char*>(d->description), sizeof(d->description),
               f.description.empty() ? Fourcc(f.fourcc) : f.description);
      Log(name + " " + std::to_string(index));
      return 0;
    }
    case VIDIOC_G_FMT: {
      auto* f = static_cast<v4l2_format*>(arg);
      if (f->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return Fail(EINVAL, name);
      f->fmt.pix = format_;
      Log(name);
      return 0;
    }
    case VIDIOC_S_FMT:
    case VIDIOC_TRY_FMT: {
      auto* f = static_cast<v4l2_format*>(arg);
      if (f->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || config_.formats.empty()) return Fail(EINVAL, name);
      const std::string asked = Fourcc(f->fmt.pix.pixelformat) + " " + std::to_string(f->fmt.pix.width) + "x" +
                                std::to_string(f->fmt.pix.height);
      if (request == VIDIOC_S_FMT && !buffers_.empty()) return Fail(EBUSY, name + " " + asked);
      v4l2_pix_format pix = f->fmt.pix;
      SnapFormat(&pix);
      f->fmt.pix = pix;
      if (request == VIDIOC_S_FMT) format_ = pix;
      Log(name + " " + asked + " -> " + Fourcc(pix.pixelformat) + " " + std::to_string(pix.width) + "x" +
          std::to_string(pix.height));
      return 0;
    }
    case VIDIOC_G_PARM:
    case VIDIOC_S_PARM: {
      if (!config_.supports_parm) return Fail(ENOTTY, name);
      auto* p = static_cast<v4l2_streamparm*>(arg);
      if (p->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return Fail(EINVAL, name);
      std::string entry = name;
      if (request == VIDIOC_S_PARM) {
        const v4l2_fract tpf = p->parm.capture.timeperframe;
        if (tpf.numerator != 0 && tpf.denominator != 0 && !config_.frame_rates.empty()) {
          const double wanted = double(tpf.denominator) / tpf.numerator;
          double best = config_.frame_rates[0];
          for (const double r : config_.frame_rates)
            if (std::abs(r - wanted) < std::abs(best - wanted)) best = r;
          fps_ = best;
          entry += " " + std::to_string(wanted) + " -> " + std::to_string(best);
        }
      }
      const std::uint32_t type = p->type;
      *p = v4l2_streamparm{};
      p->type = type;
      p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
      p->parm.capture.timeperframe = FpsToFract(fps_);
      Log(entry);
      return 0;
    }
    case VIDIOC_QUERY_EXT_CTRL:
    case VIDIOC_QUERYCTRL: {
      if (request == VIDIOC_QUERY_EXT_CTRL && !config_.supports_ext_ctrl) return Fail(ENOTTY, name);
      const std::uint32_t requested = request == VIDIOC_QUERY_EXT_CTRL ? static_cast<v4l2_query_ext_ctrl*>(arg)->id
                                                                       : static_cast<v4l2_queryctrl*>(arg)->id;
      const std::uint32_t id = requested & ~(V4L2_CTRL_FLAG_NEXT_CTRL | V4L2_CTRL_FLAG_NEXT_COMPOUND);
      const Control* c = (requested & V4L2_CTRL_FLAG_NEXT_CTRL) ? NextControl(id) : FindControl(id);
      char hex[16];
      std::snprintf(hex, sizeof(hex), "0x%08x", requested);
      if (!c) return Fail(EINVAL, name + " " + hex);
      if (request == VIDIOC_QUERY_EXT_CTRL) {
        auto* q = static_cast<v4l2_query_ext_ctrl*>(arg);
        *q = v4l2_query_ext_ctrl{};
        q->id = c->info.id;
        q->type = c->info.type;
        CopyName(q->name, sizeof(q->name), c->info.name);
        q->minimum = c->info.minimum;
        q->maximum = c->info.maximum;
        q->step = static_cast<std::uint64_t>(c->info.step);
        q->default_value = c->info.default_value;
        q->flags = c->info.flags;
        q->elem_size = c->info.type == V4L2_CTRL_TYPE_INTEGER64 ? 8 : 4;
        q->elems = 1;
      } else {
        auto* q = static_cast<v4l2_queryctrl*>(arg);
        *q = v4l2_queryctrl{};
        q->id = c->info.id;
        q->type = c->info.type;
        CopyName(reinterpret_cast<char*>(q->name), sizeof(q->name), c->info.name);
        q->minimum = static_cast<std::int32_t>(c->info.minimum);
        q->maximum = static_cast<std::int32_t>(c->info.maximum);
        q->step = static_cast<std::int32_t>(c->info.step);
        q->default_value = static_cast<std::int32_t>(c->info.default_value);
        q->flags = c->info.flags;
      }
      Log(name + " " + hex + " -> " + c->info.name);
      return 0;
    }
    case VIDIOC_G_CTRL:
    case VIDIOC_S_CTRL: {
      auto* ctrl = static_cast<v4l2_control*>(arg);
      char hex[16];
      std::snprintf(hex, sizeof(hex), "0x%08x", ctrl->id);
      Control* c = FindControl(ctrl->id);
      if (!c) return Fail(EINVAL, name + " " + hex);
      if (request == VIDIOC_G_CTRL) {
        if (c->info.flags & V4L2_CTRL_FLAG_WRITE_ONLY) return Fail(EACCES, name + " " + c->info.name);
        ctrl->value = static_cast<std::int32_t>(c->value);
        Log(name + " " + c->info.name + " = " + std::to_string(c->value));
        return 0;
      }
      const std::string entry = name + " " + c->info.name + " " + std::to_string(ctrl->value);
      if (c->info.flags & V4L2_CTRL_FLAG_READ_ONLY) return Fail(EACCES, entry);
      if (ControlLocked(c->info.id)) return Fail(EACCES, entry);
      std::int64_t value = ctrl->value;
      if (c->info.type == V4L2_CTRL_TYPE_MENU || c->info.type == V4L2_CTRL_TYPE_INTEGER_MENU) {
        if (value < c->info.minimum || value > c->info.maximum) return Fail(ERANGE, entry);
        if (value < 64 && (c->info.menu_skip_mask >> value) & 1) return Fail(EINVAL, entry);
      } else {  // v4l2-ctrls clamps integers to the range and rounds to the step
        const std::int64_t step = std::max<std::int64_t>(c->info.step, 1);
        value = std::clamp(value, c->info.minimum, c->info.maximum);
        value = c->info.minimum + (value - c->info.minimum + step / 2) / step * step;
        value = std::min(value, c->info.maximum);
      }
      c->value = value;
      control_writes_.push_back(ControlWrite{c->info.id, c->info.name, value});
      Log(entry + (value != ctrl->value ? " (stored " + std::to_string(value) + ")" : ""));
      return 0;
    }
    case VIDIOC_REQBUFS: {
      auto* rb = static_cast<v4l2_requestbuffers*>(arg);
      const std::string entry = name + " " + std::to_string(rb->count);
      if (rb->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || rb->memory != V4L2_MEMORY_MMAP) return Fail(EINVAL, entry);
      if (owner_fd_ >= 0 && owner_fd_ != fd) return Fail(EBUSY, entry);
      if (streaming_) return Fail(EBUSY, entry);
      for (const Buffer& b : buffers_)
        if (b.mappings > 0) return Fail(EBUSY, entry);  // as kernels before orphaned buffers
      FreeBuffersLocked();
      rb->capabilities = V4L2_BUF_CAP_SUPPORTS_MMAP;
      if (rb->count == 0) {
        owner_fd_ = -1;
        Log(entry + " -> 0");
        return 0;
      }
      const std::uint32_t n = std::clamp(rb->count, config_.min_buffers, config_.max_buffers);
      const std::uint32_t stride = (format_.sizeimage + kPageSize - 1) / kPageSize * kPageSize;
      for (std::uint32_t i = 0; i < n; ++i) {
        Buffer b;
        b.memory = std::make_shared<std::vector<std::uint8_t>>(stride, 0);
        b.offset = i * stride;
        buffers_.push_back(std::move(b));
      }
      owner_fd_ = fd;
      rb->count = n;
      Log(entry + " -> " + std::to_string(n));
      return 0;
    }
    case VIDIOC_QUERYBUF:
    case VIDIOC_QBUF: {
      auto* b = static_cast<v4l2_buffer*>(arg);
      const std::string entry = name + " " + std::to_string(b->index);
      if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->memory != V4L2_MEMORY_MMAP) return Fail(EINVAL, entry);
      if (owner_fd_ >= 0 && owner_fd_ != fd) return Fail(EBUSY, entry);
      if (b->index >= buffers_.size()) return Fail(EINVAL, entry);
      Buffer& buffer = buffers_[b->index];
      if (request == VIDIOC_QBUF) {
        if (buffer.state != Buffer::State::kDequeued) return Fail(EINVAL, entry);
        buffer.state = Buffer::State::kQueued;
        queue_.push_back(static_cast<int>(b->index));
        changed_.notify_all();
      }
      const std::uint32_t index = b->index, type = b->type;
      *b = v4l2_buffer{};
      b->index = index;
      b->type = type;
      b->memory = V4L2_MEMORY_MMAP;
      b->length = format_.sizeimage;
      b->m.offset = buffer.offset;
      b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | (buffer.mappings > 0 ? V4L2_BUF_FLAG_MAPPED : 0u) |
                 (buffer.state == Buffer::State::kQueued ? V4L2_BUF_FLAG_QUEUED : 0u);
      Log(entry);
      return 0;
    }
    case VIDIOC_DQBUF: {
      auto* b = static_cast<v4l2_buffer*>(arg);
      if (b->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || b->memory != V4L2_MEMORY_MMAP) return Fail(EINVAL, name);
      if (owner_fd_ >= 0 && owner_fd_ != fd) return Fail(EBUSY, name);
      if (!streaming_) return Fail(EINVAL, name);
      std::chrono::steady_clock::time_point at;
      const int ready = FrameReadyLocked(&at);
      if (ready < 0) return Fail(ENODEV, name);
      if (ready == 0) return Fail(EAGAIN, name);
      if (current_.dqbuf_errno != 0) {
        const int error = current_.dqbuf_errno;
        current_.dqbuf_errno = 0;
        return Fail(error, name);
      }
      if (current_.eagain_before > 0) {
        --current_.eagain_before;
        return Fail(EAGAIN, name);
      }
      return DeliverLocked(b);
    }
    case VIDIOC_STREAMON:
    case VIDIOC_STREAMOFF: {
      const int type = *static_cast<int*>(arg);
      if (type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return Fail(EINVAL, name);
      if (owner_fd_ >= 0 && owner_fd_ != fd) return Fail(EBUSY, name);
      if (request == VIDIOC_STREAMON) {
        if (buffers_.empty()) return Fail(EINVAL, name);
        if (!streaming_) {
          streaming_ = true;
          sequence_ = 0;
          pending_since_ = std::chrono::steady_clock::now();
        }
      } else {
        // STREAMOFF returns every buffer to the application (dequeued state).
        streaming_ = false;
        for (Buffer& b : buffers_) b.state = Buffer::State::kDequeued;
        queue_.clear();
      }
      changed_.notify_all();
      Log(name);
      return 0;
    }
    default: return Fail(ENOTTY, name);
  }
}

void* EmulatedV4l2Device::Mmap(void* addr, size_t length, int prot, int flags, int fd, off_t offset) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = fds_.find(fd);
  auto fail = [&](int error) {
    Fail(error, "mmap " + std::to_string(offset));
    return MAP_FAILED;
  };
  if (it == fds_.end()) return fail(EBADF);
  if (it->second.dead) return fail(ENODEV);
  if (!(flags & MAP_SHARED) || !(prot & PROT_READ) || length == 0) return fail(EINVAL);  // vb2 needs VM_SHARED
  for (size_t i = 0; i < buffers_.size(); ++i) {
    Buffer& b = buffers_[i];
    if (off_t(b.offset) != offset) continue;
    if (length > b.memory->size()) return fail(EINVAL);
    ++b.mappings;
    void* start = b.memory->data();
    Mapping& m = mappings_[start];
    m.memory = b.memory;
    m.length = std::max(m.length, length);
    m.buffer = static_cast<int>(i);
    ++m.count;
    Log("mmap " + std::to_string(i));
    return start;
  }
  return fail(EINVAL);
}

int EmulatedV4l2Device::Munmap(void* addr, size_t length) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = mappings_.find(addr);
  if (it == mappings_.end()) {
    ++bad_munmaps_;
    return Fail(EINVAL, "munmap");
  }
  if (it->second.buffer >= 0 && static_cast<size_t>(it->second.buffer) < buffers_.size())
    --buffers_[static_cast<size_t>(it->second.buffer)].mappings;
  if (--it->second.count == 0) mappings_.erase(it);
  Log("munmap");
  return 0;
}

int EmulatedV4l2Device::Poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto now = std::chrono::steady_clock::now();
  const auto deadline = timeout_ms < 0 ? kNever : now + std::chrono::milliseconds(timeout_ms);
  for (;;) {
    int ready_count = 0;
    auto wake = deadline;
    for (nfds_t i = 0; i < nfds; ++i) {
      pollfd& p = fds[i];
      p.revents = 0;
      const auto it = fds_.find(p.fd);
      if (it == fds_.end()) {
        p.revents = POLLNVAL;
      } else if (it->second.dead) {
        p.revents = POLLERR | POLLHUP | POLLPRI;  // v4l2_poll on an unregistered device
      } else if (!streaming_ || (owner_fd_ >= 0 && owner_fd_ != p.fd)) {
        p.revents = POLLERR;  // vb2: nothing to wait for
      } else {
        std::chrono::steady_clock::time_point at;
        const int r = FrameReadyLocked(&at);
        if (r < 0)
          p.revents = POLLERR | POLLHUP | POLLPRI;
        else if (r > 0)
          p.revents = static_cast<short>(p.events & (POLLIN | POLLRDNORM));
        wake = std::min(wake, at);
      }
      if (p.revents) ++ready_count;
    }
    if (ready_count > 0 || std::chrono::steady_clock::now() >= deadline) return ready_count;
    if (wake == kNever)
      changed_.wait(lock);
    else
      changed_.wait_until(lock, wake);
  }
}

std::vector<EmulatedV4l2Device::ControlWrite> EmulatedV4l2Device::control_writes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return control_writes_;
}

std::vector<std::string> EmulatedV4l2Device::ioctl_log() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return log_;
}

std::int64_t EmulatedV4l2Device::control_value(std::uint32_t id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  for (const Control& c : controls_)
    if (c.info.id == id) return c.value;
  std::fprintf(stderr, "EmulatedV4l2Device::control_value: no control 0x%08x\n", id);
  std::abort();
}

int EmulatedV4l2Device::open_attempts() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return open_attempts_;
}

int EmulatedV4l2Device::open_fds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(fds_.size());
}

int EmulatedV4l2Device::live_mappings() const {
  std::lock_guard<std::mutex> lock(mutex_);
  int n = 0;
  for (const auto& [addr, m] : mappings_) n += m.count;
  return n;
}

int EmulatedV4l2Device::bad_munmaps() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bad_munmaps_;
}

bool EmulatedV4l2Device::streaming() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return streaming_;
}

std::uint64_t EmulatedV4l2Device::frames_produced() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return frame_index_;
}

std::uint32_t EmulatedV4l2Device::buffers_granted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<std::uint32_t>(buffers_.size());
}

}  // namespace umbra
