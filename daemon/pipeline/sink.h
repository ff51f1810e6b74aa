// The interface through which a running camera (daemon/pipeline.h
// RunCamera) reports: event-log lines, one call per frame with a read-only
// view of the pipeline's state, and state changes (camera lost, moved,
// stopped). Sinks are called from the pipeline's thread only.
#pragma once

#include <string>

#include "daemon/outputs.h"
#include "daemon/pipeline/calibrate.h"
#include "daemon/pipeline/frame_result.h"
#include "estimator/model.h"

namespace cv {
class Mat;
}

namespace umbra {

// What a sink may know of the pipeline and the capture side at one moment.
// `model` and `counters` point into the pipeline and are valid during the call only.
struct PipelineView {
  const Model* model = nullptr;               // the model the maps are on (kept texels, grid, attributes)
  const PipelineCounters* counters = nullptr;
  bool events_open = false;                   // an occluder event is open
  bool camera_moved = false;                  // a move was seen: no occluder events until the reference is rebuilt
  double filter_latency_s = 0;
  double noise_sigma = 0;                     // median per-pixel noise sigma (0 before the reference)
  CalibrationStatus calibration;              // configured / measured per-map false-alarm rate, threshold in use
  long frames_skipped = 0, frames_dropped = 0, reconnects = 0;  // the capture side's, since the start
  // OnFrame only: the frame as the source delivered it (SourceFrame::image, 8U/16U grey or BGR, or
  // 32F linear when image_is_linear_float), valid during the call; null elsewhere.
  const cv::Mat* image = nullptr;
  bool image_is_linear_float = false;
};

// The camera's state as the status file names it.
enum class CameraState { kReferencing, kRunning, kCameraLost, kCameraMoved, kStopped };
// "referencing", "running", "camera_lost", "camera_moved", "stopped".
const char* CameraStateName(CameraState state);

class EventSink {
 public:
  virtual ~EventSink() = default;
  virtual void OnEvent(const DaemonEvent& event) = 0;
  // After every processed frame (its events already went to OnEvent).
  virtual void OnFrame(const FrameResult& result, const PipelineView& view) {}
  // The camera's state changed (lost, found, moved, stopped): e.g. a status write now.
  virtual void OnState(CameraState state, const PipelineView& view) {}
};

}  // namespace umbra
