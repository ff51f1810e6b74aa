// The emulated V4L2 device's ioctls; the rules they follow are listed in emulated_v4l2.h.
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
  // Long: one case per ioctl, as the kernel's own dispatch, so each rule reads next to its ioctl.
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

}  // namespace umbra
