// The emulated V4L2 device; the rules it follows are listed in emulated_v4l2.h.
#include "tests/daemon/emulated_v4l2.h"
#include "tests/daemon/emulated_v4l2_internal.h"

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

using namespace emulated_v4l2_internal;  // the device's own helpers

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

void EmulatedV4l2Device::Log(const std::string& entry) {
  if (config_.max_log_entries == 0) return;
  if (log_.size() >= config_.max_log_entries) log_.erase(log_.begin(), log_.begin() + static_cast<long>(log_.size() / 2));
  log_.push_back(entry);
}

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
