// An emulated V4L2 capture device (a V4l2Device, daemon/v4l2_device.h) that
// follows the kernel's documented rules (docs.kernel.org/userspace-api/media/v4l/)
// so that V4l2Capture can be tested without a camera, including the events a
// real camera produces only occasionally: EAGAIN wake-ups, error-flagged
// buffers, dropped frames, unplug and replug, controls that are missing or
// locked by their automatic counterpart.
//
// What it emulates (single-planar capture, MMAP streaming only):
//  - QUERYCAP: configured device_caps (+ V4L2_CAP_DEVICE_CAPS in capabilities).
//  - ENUM_FMT lists the configured formats; S_FMT/TRY_FMT never fail on an
//    unsupported format or size but pick the first format and the nearest size
//    (v4l2_find_nearest_size: least |dw| + |dh|) and return the adjusted format;
//    S_FMT while buffers are allocated is EBUSY.
//  - G_PARM/S_PARM: the rate snaps to the nearest configured one (ENOTTY if off).
//  - QUERY_EXT_CTRL / QUERYCTRL with V4L2_CTRL_FLAG_NEXT_CTRL enumerate the
//    controls in id order, with a control-class entry per class as v4l2-ctrls does;
//    EINVAL after the last. G_CTRL/S_CTRL: unknown id EINVAL; read-only EACCES;
//    integer values are clamped to [min, max] and rounded to step; a menu value out of
//    range is ERANGE, a skipped menu item EINVAL. With lock_manual_controls, exposure_absolute,
//    gain and white_balance_temperature refuse S_CTRL (EACCES, as uvcvideo does) while
//    their automatic control is on.
//  - REQBUFS grants count clamped to [min_buffers, max_buffers]; 0 frees (EBUSY
//    while still mapped or streaming); QUERYBUF, mmap (MAP_SHARED, offset from
//    QUERYBUF, real memory), QBUF (EINVAL if already queued), STREAMON/OFF (OFF
//    returns all buffers to the application), DQBUF (EAGAIN with no frame ready on an
//    O_NONBLOCK fd; EINVAL when not streaming).
//  - poll: POLLIN when a filled buffer is ready, POLLERR when not streaming, blocks
//    (really, up to the timeout) otherwise.
//  - Unplug: ioctls and mmap on every fd opened before return ENODEV, poll returns
//    POLLERR | POLLHUP | POLLPRI, close works, mappings stay valid until munmap;
//    open fails with ENOENT until the replug. A replugged device starts from its
//    defaults (controls, format) as a re-enumerated USB camera does.
// Frame n (0-based, counted over the device's whole life) may be given a behaviour
// in the script; sequence numbers restart at STREAMON; timestamps advance by
// 1 / (negotiated fps) per frame, CLOCK_MONOTONIC-flagged.
// Thread-safe: the capture thread may block in Poll while the test calls Unplug().
#pragma once

#include <linux/videodev2.h>

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "daemon/v4l2_device.h"

namespace umbra {

struct EmulatedFormat {
  std::uint32_t fourcc = V4L2_PIX_FMT_GREY;
  std::vector<std::pair<int, int>> sizes;  // discrete width x height the device can deliver
  std::string description;                 // ENUM_FMT description (default: the fourcc)
};

struct EmulatedControl {
  std::uint32_t id = 0;
  std::string name;  // as a driver reports it, e.g. "Exposure Time, Absolute"
  std::uint32_t type = V4L2_CTRL_TYPE_INTEGER;
  std::int64_t minimum = 0, maximum = 0, step = 1, default_value = 0;
  std::uint32_t flags = 0;
  std::uint64_t menu_skip_mask = 0;  // menu items (bit = value) the device does not offer
};

// What happens instead of / to frame n.
struct EmulatedFrameBehaviour {
  int eagain_before = 0;            // poll wakes and DQBUF returns EAGAIN this many times before the frame
  int ready_after_ms = 0;           // the frame is ready this long (real time) after the previous dequeue
  bool stall = false;               // the frame never comes (a camera that stops sending)
  bool error_flag = false;          // delivered with V4L2_BUF_FLAG_ERROR (contents garbage)
  bool short_payload = false;       // bytesused is half of the frame
  bool corrupt = false;             // payload replaced by zero bytes (MJPG: does not decode)
  std::uint32_t sequence_jump = 0;  // the driver lost this many frames before this one
  int dqbuf_errno = 0;               // DQBUF fails with this (e.g. EIO, an internal error) instead
  bool unplug = false;              // the device disappears instead of delivering frame n
  int replug_after_opens = 0;       // with unplug: open fails (ENOENT) this many times, then works;
                                    // < 0: only Replug() brings it back
};

struct EmulatedFrameInfo {
  std::uint64_t index = 0;  // frame number over the device's life
  std::uint32_t fourcc = 0;
  int width = 0, height = 0;
  std::uint32_t bytesperline = 0;  // 0 for MJPG
};
// Returns the frame's bytes in the negotiated format (truncated to the buffer size).
using EmulatedFrameGenerator = std::function<std::vector<std::uint8_t>(const EmulatedFrameInfo&)>;

// Default content. GREY: (x + 2y + n) mod 256; Y16: (x + 256 y + n) mod 65536
// little-endian; YUYV: Y as GREY, U = V = 128; MJPG: the GREY pattern JPEG-encoded as BGR.
std::vector<std::uint8_t> DefaultEmulatedFrame(const EmulatedFrameInfo& info);

// A typical UVC webcam's controls: brightness, contrast, gain, white_balance_automatic
// (on), white_balance_temperature, power_line_frequency, auto_exposure (menu
// {manual, aperture priority}, default aperture priority), exposure_time_absolute.
std::vector<EmulatedControl> TypicalUvcControls();

struct EmulatedV4l2Config {
  std::string path = "/dev/video0";  // Open of any other path: ENOENT
  std::string driver = "emulated", card = "Emulated camera", bus_info = "platform:emulated-v4l2";
  std::uint32_t device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
  std::vector<EmulatedFormat> formats = {{V4L2_PIX_FMT_GREY, {{640, 480}}, ""}};
  int row_padding = 0;                     // extra bytes per row for uncompressed formats (bytesperline > width * bpp)
  bool supports_parm = true;               // G_PARM/S_PARM (else ENOTTY)
  std::vector<double> frame_rates = {30};  // S_PARM snaps to the nearest; the first is the default
  bool supports_ext_ctrl = true;           // VIDIOC_QUERY_EXT_CTRL (else ENOTTY)
  std::uint32_t min_buffers = 2, max_buffers = 8;
  std::vector<EmulatedControl> controls;
  bool lock_manual_controls = true;
  EmulatedFrameGenerator generator = DefaultEmulatedFrame;
  std::map<std::uint64_t, EmulatedFrameBehaviour> script;
  double start_time_s = 1000.0;  // timestamp of frame 0
  size_t max_log_entries = SIZE_MAX;  // ioctl_log() keeps the newest this many (a soak's millions of DQBUFs otherwise fill memory)
};

class EmulatedV4l2Device final : public V4l2Device {
 public:
  explicit EmulatedV4l2Device(EmulatedV4l2Config config);
  ~EmulatedV4l2Device() override;

  int Open(const std::string& path, int flags) override;
  int Close(int fd) override;
  int Ioctl(int fd, unsigned long request, void* arg) override;
  void* Mmap(void* addr, size_t length, int prot, int flags, int fd, off_t offset) override;
  int Munmap(void* addr, size_t length) override;
  int Poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) override;

  // Test controls (any thread).
  void Unplug(int replug_after_opens = -1);
  void Replug();

  // Inspection (any thread).
  struct ControlWrite {
    std::uint32_t id = 0;
    std::string name;        // the emulated control's name
    std::int64_t value = 0;  // as stored (after clamping)
  };
  std::vector<ControlWrite> control_writes() const;  // successful S_CTRLs, in order
  std::vector<std::string> ioctl_log() const;  // e.g. "S_FMT GREY 640x480 -> 320x240", "S_CTRL 0x00980913 -> EINVAL"
  std::int64_t control_value(std::uint32_t id) const;  // current value; aborts the test if unknown
  int open_attempts() const;                           // Open calls, failed ones included
  int open_fds() const;                                // currently open
  int live_mappings() const;                           // mmaps not yet munmapped
  int bad_munmaps() const;                             // munmap of something not mapped here
  bool streaming() const;
  std::uint64_t frames_produced() const;
  std::uint32_t buffers_granted() const;

 private:
  struct Buffer {
    std::shared_ptr<std::vector<std::uint8_t>> memory;
    std::uint32_t offset = 0;  // the mmap cookie QUERYBUF reports
    enum class State { kDequeued, kQueued, kDone } state = State::kDequeued;
    int mappings = 0;
  };
  struct Fd {
    int flags = 0;
    bool dead = false;  // opened before an unplug
  };
  struct Mapping {
    std::shared_ptr<std::vector<std::uint8_t>> memory;
    size_t length = 0;
    int count = 0;    // mmaps of this buffer not yet unmapped
    int buffer = -1;  // index while the buffer set it came from is alive, else -1
  };
  struct Control {
    EmulatedControl info;
    std::int64_t value = 0;
  };

  void ResetDeviceLocked();  // power-on state
  void UnplugLocked(int replug_after_opens);
  int Fail(int error, const std::string& entry);  // logs "entry -> EXXX", sets errno, returns -1
  void Log(const std::string& entry);
  void SnapFormat(v4l2_pix_format* pix) const;
  void FillBytesPerLine(v4l2_pix_format* pix) const;
  Control* FindControl(std::uint32_t id);
  const Control* NextControl(std::uint32_t after) const;
  bool ControlLocked(std::uint32_t id) const;
  void LoadNextFrameLocked();              // current_ = the script's entry for frame_index_ (or none)
  int DeliverLocked(v4l2_buffer* buffer);  // DQBUF of a ready frame
  // With the lock held: 1 = a frame can be dequeued now, 0 = not yet, -1 = the device unplugged.
  int FrameReadyLocked(std::chrono::steady_clock::time_point* ready_at);
  void FreeBuffersLocked();
  int DoIoctl(int fd, unsigned long request, void* arg);

  EmulatedV4l2Config config_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  bool present_ = true;
  int opens_until_replug_ = 0;
  int open_attempts_ = 0;
  int next_fd_ = 1000;  // not real descriptors; distinct from any the process has
  std::map<int, Fd> fds_;
  int owner_fd_ = -1;  // the fd that allocated the buffers
  v4l2_pix_format format_{};
  double fps_ = 30;
  std::vector<Control> controls_;
  std::vector<Buffer> buffers_;
  std::vector<int> queue_;  // queued buffer indices, FIFO
  std::map<void*, Mapping> mappings_;
  int bad_munmaps_ = 0;
  bool streaming_ = false;
  std::uint32_t sequence_ = 0;      // next sequence number (restarts at STREAMON)
  std::uint64_t frame_index_ = 0;   // next frame's number over the device's life
  std::uint64_t ticks_ = 0;         // frame periods elapsed (timestamps)
  EmulatedFrameBehaviour current_;  // behaviour of frame frame_index_ (counters consumed as it goes)
  std::chrono::steady_clock::time_point pending_since_{};
  std::vector<ControlWrite> control_writes_;
  std::vector<std::string> log_;
};

}  // namespace umbra
