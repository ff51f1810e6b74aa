#include "daemon/pipeline/capture.h"

#include <algorithm>
#include <chrono>
#include <utility>

#include <spdlog/spdlog.h>

#include "daemon/outputs.h"
#include "daemon/logging.h"

namespace umbra {
namespace {
}  // namespace

FrameQueue::FrameQueue(std::size_t capacity) : capacity_(std::max<std::size_t>(1, capacity)) {}

bool FrameQueue::PushFrame(SourceFrame&& frame, bool drop_when_full, const std::atomic<bool>& stop) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (drop_when_full) {
    if (q_.size() >= capacity_) return false;
  } else {
    while (q_.size() >= capacity_ && !stop.load() && !abandoned_) room_.wait_for(lock, std::chrono::milliseconds(50));
    if (abandoned_) return false;
  }
  q_.push_back(std::move(frame));
  ready_.notify_one();
  return true;
}

void FrameQueue::PushState(SourceMessage&& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  q_.push_back(std::move(message));
  ready_.notify_one();
}

bool FrameQueue::Pop(SourceMessage* message, int timeout_ms) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!ready_.wait_for(lock, std::chrono::milliseconds(timeout_ms), [&] { return !q_.empty(); })) return false;
  *message = std::move(q_.front());
  q_.pop_front();
  room_.notify_one();
  return true;
}

void FrameQueue::Abandon() {
  std::lock_guard<std::mutex> lock(mutex_);
  abandoned_ = true;
  room_.notify_all();
}

std::size_t FrameQueue::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return q_.size();
}

void RunCapture(FrameSource* source, FrameQueue* queue, CaptureCounters* counters, const std::atomic<bool>& stop,
                const std::string& camera_name) {
  const bool live = source->live();
  long skipped_logged = 0;
  while (!stop.load()) {
    SourceFrame f;
    const SourceStatus st = source->Next(&f, stop);
    if (st == SourceStatus::kFrame) {
      if (f.dropped_before) counters->frames_dropped += f.dropped_before;
      if (!queue->PushFrame(std::move(f), live, stop)) {
        const long n = ++counters->frames_skipped;
        if (n - skipped_logged >= 100 || skipped_logged == 0) {
          DaemonLogger()->warn("camera '{}': the solve is behind the camera: {} frames skipped so far", camera_name, n);
          skipped_logged = n;
        }
      }
    } else if (st == SourceStatus::kRetry) {
      continue;
    } else if (st == SourceStatus::kLost) {
      queue->PushState(CameraLost{NowUnix()});
      if (!source->Reconnect(stop)) break;
      ++counters->reconnects;
      queue->PushState(CameraFound{NowUnix()});
    } else {  // kEnd or kStopped
      break;
    }
  }
  queue->PushState(SourceEnded{});
}

}  // namespace umbra
