// The camera-moved check of the per-frame walk (daemon/pipeline.h), between
// the reference and the gain: every check_every frames after the reference,
// the native grey image's shift against the reference's (the mean of the
// frames the reference collected) by phase correlation with a Hanning
// window. A shift beyond threshold_px means the model no longer fits the
// camera: the pipeline ends open events and tracks none until the
// reference is rebuilt (re-align, rebuild the model, restart). Units: native
// image pixels. Not thread-safe.
#pragma once

#include <opencv2/core.hpp>

namespace umbra {

struct CameraMovedOptions {
  int check_every = 10;       // frames between checks, >= 1 (0 = never check)
  double threshold_px = 1.0;  // > 0
};

struct ShiftCheck {
  bool checked = false;       // this frame was checked
  double shift_x_px = 0, shift_y_px = 0;
  bool moved_now = false;     // this frame found the move (the first beyond the threshold)
};

// The native frame as one float channel in [0, 1] (no linearisation: the
// shift, not the radiometry, is wanted).
cv::Mat NativeGrey(const cv::Mat& image);

class CameraMovedCheck {
 public:
  explicit CameraMovedCheck(CameraMovedOptions options) : options_(options) {}
  // A frame the reference collects (its native image).
  void Collect(const cv::Mat& image);
  // The reference is complete: its native image is the mean of the collected ones.
  void Finish();
  // A frame after the reference. camera_name, frame: for the log lines.
  ShiftCheck Check(const cv::Mat& image, const char* camera_name, long frame);
  bool moved() const { return moved_; }  // a move was seen since Reset
  void Reset();

 private:
  CameraMovedOptions options_;
  cv::Mat native_sum_, native_ref_, window_;
  int collected_ = 0;
  bool moved_ = false;
  long since_reference_ = 0;  // frames checked or skipped since the reference
};

}  // namespace umbra
