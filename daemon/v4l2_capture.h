// Frames from a V4L2 camera (memory-mapped streaming I/O), with the camera's
// automatic exposure, gain and white balance switched off so that pixel values
// stay proportional to scene radiance, and with reconnection after an unplug.
//
// Every system call goes through V4l2Device (daemon/v4l2_device.h):
// MakeSystemV4l2Device() in production, an emulated device in tests.
//
// Errors: setup failures in Open() throw std::runtime_error naming the device;
// per-frame events (no frame yet, a corrupt or dropped frame, an unplug) are
// CaptureResult values and never throw. Not thread-safe: one thread opens and
// reads; `stop` may be set from any thread and is honoured within ~100 ms.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/v4l2_device.h"

namespace spdlog {
class logger;
}

namespace umbra {

// A control to set after the automatic ones are switched off.
struct V4l2Control {
  std::string name;        // e.g. "exposure_absolute" (see V4l2ControlId) or the device's name in
                           // v4l2-ctl spelling (lower case, '_' for other characters)
  std::uint32_t id = 0;    // V4L2_CID_*; 0 = look up by name
  std::int64_t value = 0;  // in the control's own unit (exposure_absolute: 100 us steps)
};

struct V4l2Options {
  std::string device;                 // /dev/videoN or /dev/v4l/by-id/..., required
  int width = 640, height = 480;      // requested size in pixels, > 0; the driver may pick another (see width())
  std::string format = "auto";        // GREY | Y16 | YUYV | MJPG | auto (the first of those, in that order of
                                      // preference, that the driver lists)
  double fps = 0;                     // frames per second, >= 0; 0 = driver default (else VIDIOC_S_PARM, read back)
  int buffers = 4;                    // mmap buffers requested, [1, 32]; the driver may grant another count
  int timeout_ms = 2000;              // no frame for this long = camera lost, > 0
  std::vector<V4l2Control> controls;  // applied in order, after the automatic ones are switched off
  bool manual_exposure = true;        // switch auto exposure, autogain and auto white balance off first
  double reconnect_initial_s = 0.5, reconnect_max_s = 30;  // back-off between reopen attempts (doubling),
                                                           // 0 < initial <= max
  // Lists every violation (empty = fine).
  std::vector<std::string> Check() const;
};

struct CapturedFrame {
  cv::Mat image;                     // CV_8UC1 (GREY), CV_16UC1 (Y16), CV_8UC3 BGR (YUYV converted, MJPG decoded);
                                     // owns its pixels (copied out of the driver's buffer)
  double timestamp_s = 0;            // v4l2_buffer.timestamp, seconds (CLOCK_MONOTONIC on every current driver)
  std::uint32_t sequence = 0;        // the driver's frame counter (restarts at each Open)
  std::uint32_t dropped_before = 0;  // frames missing since the previously delivered one (sequence gap;
                                     // includes frames the driver dropped and corrupt frames we discarded)
};

struct CaptureStats {
  std::uint64_t frames = 0;           // delivered
  std::uint64_t dropped = 0;          // never dequeued: gaps in the driver's sequence numbers
  std::uint64_t error_buffers = 0;    // dequeued with V4L2_BUF_FLAG_ERROR or a short payload, discarded
  std::uint64_t timeouts = 0;         // Read waited timeout_ms without a frame
  std::uint64_t reconnects = 0;       // successful Reconnect() calls
  std::uint64_t decode_failures = 0;  // MJPG frames that did not decode to the negotiated size
};

enum class CaptureResult {
  kFrame,    // *frame holds a new frame
  kRetry,    // nothing this time (error-flagged buffer, short payload, decode failure); call Read again
  kLost,     // ENODEV / EIO / POLLERR / timeout (or not open): the device is released; call Reconnect
  kStopped,  // `stop` was set
};

// The V4L2_CID_* of a common control name, 0 if unknown. Accepts both the
// classic and the current kernel spellings, e.g. exposure_absolute and
// exposure_time_absolute, exposure_auto and auto_exposure, gain, white_balance_temperature,
// power_line_frequency, brightness, contrast, saturation, gamma, sharpness, focus_absolute.
std::uint32_t V4l2ControlId(const std::string& name);

// "GREY" for V4L2_PIX_FMT_GREY etc.; non-printable bytes as '.'.
std::string FourccToString(std::uint32_t fourcc);

class V4l2Capture {
 public:
  // Throws std::invalid_argument if options.Check() fails or device is null.
  V4l2Capture(V4l2Options options, std::unique_ptr<V4l2Device> device);
  ~V4l2Capture();  // streams off, unmaps, closes
  V4l2Capture(const V4l2Capture&) = delete;
  V4l2Capture& operator=(const V4l2Capture&) = delete;

  // Opens options.device (O_RDWR | O_NONBLOCK) and starts streaming:
  // VIDIOC_QUERYCAP (needs V4L2_CAP_VIDEO_CAPTURE and V4L2_CAP_STREAMING), ENUM_FMT and
  // the control list (logged), S_FMT (the driver's adjusted size is used and logged;
  // a pixel format we do not decode is an error), S_PARM when fps > 0 (rate read back),
  // then controls in order: auto exposure -> manual, autogain -> 0, auto white balance -> 0
  // (each only if present; manual_exposure), then options.controls, each S_CTRL + G_CTRL
  // read back. A control the device lacks or refuses is logged, not fatal.
  // Then REQBUFS (MMAP), QUERYBUF + mmap each, QBUF all, STREAMON.
  // Closes first if already open. Throws std::runtime_error naming the device on
  // failure, with everything released.
  void Open();
  // Streams off, unmaps, frees the buffers, closes. Safe to call when closed.
  void Close();
  bool is_open() const { return fd_ >= 0; }

  // Waits for one frame (poll in slices of <= 100 ms so `stop` is honoured; up to
  // timeout_ms in total), dequeues it, copies/converts it into *frame, requeues the buffer.
  // EINTR / EAGAIN keep waiting. A sequence gap sets frame->dropped_before and adds to
  // stats().dropped. On kLost everything has been released (call Reconnect).
  CaptureResult Read(CapturedFrame* frame, const std::atomic<bool>& stop);

  // After kLost: tries Open() again until it succeeds, sleeping initial, 2*initial, ...
  // (at most reconnect_max_s) between attempts in slices that honour `stop`. Every
  // failure (device missing, or present but failing setup) is logged and retried.
  // Returns true once reopened (format renegotiated, controls re-applied), false if stopped.
  bool Reconnect(const std::atomic<bool>& stop);

  const CaptureStats& stats() const { return stats_; }
  // What was negotiated, e.g. "/dev/video0: GREY 320x240 @ 30 fps, 4 buffers; controls:
  // exposure_auto (0x009a0901) = 1, ...".
  std::string Describe() const;
  int width() const { return width_; }  // negotiated, pixels (0 before Open)
  int height() const { return height_; }
  std::string fourcc() const;          // negotiated pixel format, e.g. "YUYV"
  double fps() const { return fps_; }  // read back from the driver, 0 if it does not say
  int buffer_count() const { return static_cast<int>(buffers_.size()); }  // granted by REQBUFS
  // The controls set by the last Open, with the values read back (G_CTRL), in the order set.
  std::vector<V4l2Control> applied_controls() const { return applied_; }

 private:
  struct Buffer {
    void* start = nullptr;
    size_t length = 0;
  };
  struct ControlInfo {
    std::uint32_t id = 0;
    std::string name;  // as the driver reports it
    std::uint32_t type = 0, flags = 0;
    std::int64_t minimum = 0, maximum = 0, step = 0, default_value = 0;
  };
  // Logs the first occurrence, then at most once per interval with the count suppressed.
  struct RateLimit {
    double last_s = -1e300;
    std::uint64_t suppressed = 0;
  };

  void OpenOrThrow();
  int Xioctl(unsigned long request, void* arg);  // EINTR retried; 0 or -errno
  [[noreturn]] void Fail(const std::string& what, int negative_errno = 0);
  void EnumerateFormats(std::vector<std::uint32_t>* formats);
  void EnumerateControls();
  void NegotiateFormat(const std::vector<std::uint32_t>& formats);
  void NegotiateFrameRate();
  void ApplyControls();
  // Sets one control and reads it back. Returns false (logged) if the device lacks or refuses it.
  bool SetControl(std::uint32_t id, const std::string& name, std::int64_t value);
  const ControlInfo* FindControl(std::uint32_t id) const;
  void StartStreaming();
  CaptureResult Lost(const std::string& why);
  // Converts the dequeued buffer into *frame. Returns false (counted and logged) for a bad payload.
  bool Convert(const Buffer& buffer, std::uint32_t bytesused, CapturedFrame* frame);
  bool ShouldLog(RateLimit* limit, std::uint64_t* suppressed, double interval_s);

  V4l2Options options_;
  std::unique_ptr<V4l2Device> device_;
  std::shared_ptr<spdlog::logger> log_;
  int fd_ = -1;
  bool streaming_ = false;
  std::vector<Buffer> buffers_;
  int width_ = 0, height_ = 0;
  std::uint32_t pixelformat_ = 0, bytesperline_ = 0, sizeimage_ = 0;
  double fps_ = 0;
  std::vector<ControlInfo> controls_;
  std::vector<V4l2Control> applied_;
  CaptureStats stats_;
  bool have_sequence_ = false;  // a buffer was dequeued since Open
  std::uint32_t last_dequeued_sequence_ = 0, last_delivered_sequence_ = 0;
  bool have_delivered_ = false;
  bool warned_timestamp_ = false;
  RateLimit error_limit_, decode_limit_, drop_limit_, reconnect_limit_;
};

}  // namespace umbra
