// The capture side of a running camera (daemon/pipeline.h RunCamera): a
// thread reads the FrameSource and feeds a bounded queue of SourceMessage
// (daemon/source.h) that the pipeline's thread drains, so that a camera's
// loss and return travel in order with its frames. Live sources skip frames
// when the queue is full (counted); recordings replayed as fast as possible
// wait for room. FrameQueue is thread-safe; CaptureCounters are atomics.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <mutex>
#include <string>

#include "daemon/source.h"

namespace umbra {

class FrameQueue {
 public:
  explicit FrameQueue(std::size_t capacity);  // frames held at most (>= 1); state messages always fit
  // A frame. drop_when_full (live): refused (false) when full. Otherwise
  // waits for room until `stop` or Abandon (then false).
  bool PushFrame(SourceFrame&& frame, bool drop_when_full, const std::atomic<bool>& stop);
  // CameraLost, CameraFound, SourceEnded: queued at once, in order with the frames.
  void PushState(SourceMessage&& message);
  // The oldest message; false if none came within timeout_ms.
  bool Pop(SourceMessage* message, int timeout_ms);
  // The consumer is gone: a waiting PushFrame returns false.
  void Abandon();
  std::size_t size() const;

 private:
  std::size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable ready_, room_;
  std::deque<SourceMessage> q_;
  bool abandoned_ = false;
};

struct CaptureCounters {
  std::atomic<long> frames_skipped{0};  // live frames refused by a full queue
  std::atomic<long> frames_dropped{0};  // frames the source lost (SourceFrame::dropped_before)
  std::atomic<long> reconnects{0};      // successful reopenings after a loss
};

// Reads `source` until it ends, stops or cannot be reopened: frames go to
// `queue`, a kLost becomes CameraLost, then (after Reconnect) CameraFound;
// SourceEnded comes last, always. camera_name: for log lines. Returns when done.
void RunCapture(FrameSource* source, FrameQueue* queue, CaptureCounters* counters, const std::atomic<bool>& stop,
                const std::string& camera_name);

}  // namespace umbra
