// The camera-moved check of the per-frame walk (daemon/pipeline.h), between
// the reference and the gain: every check_every frames after the reference,
// the native grey image's shift against the reference's (the mean of the
// frames the reference collected) by phase correlation with a Hanning
// window. A shift beyond threshold_px means the model no longer fits the
// camera: the pipeline ends open events and tracks none until the
// reference is rebuilt (re-align, rebuild the model, restart).
//
// The estimator's own null: phase correlation on noisy frames returns a
// shift even when nothing moved (on Monte Carlo noise or a flickering,
// low-texture image, tens of pixels with a weak peak). At Finish, each
// collected frame is correlated against the mean of the others (leave one
// out); the robust spread of those shifts is the null. A check counts as a
// move only if its shift exceeds max(threshold_px, kNullSigmas x the null's
// RMS shift), its peak response is at least kMinResponseFraction of the
// reference frames' median, and it is found again at half the resolution
// (twice the half-size shift within max(1 px, kHalfResolutionTolerance of
// it)): a real move of the scene passes both, a peak found in noise fails. Units: native image pixels. Not
// thread-safe.
#pragma once

#include <vector>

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

// How far (relative to the shift) the half-resolution estimate may disagree.
inline constexpr double kHalfResolutionTolerance = 0.25;

// Is `shift` (native pixels, phase correlation of frame against reference,
// both NativeGrey images of one size) found again on both images at half the
// resolution? See the class comment.
bool ShiftSeenAtHalfResolution(const cv::Mat& reference, const cv::Mat& frame, const cv::Point2d& shift);

// The native frame as one float channel in [0, 1] (no linearisation: the
// shift, not the radiometry, is wanted).
cv::Mat NativeGrey(const cv::Mat& image);

// What the leave-one-out correlations of the reference frames measured.
struct ShiftNull {
  int frames = 0;                  // reference frames correlated (0: fewer than 2 collected)
  double rms_shift_px = 0;         // RMS magnitude of their shifts, estimated robustly (1.201 x the median)
  double median_response = 0;      // median phase-correlation peak response
  double threshold_px = 0;         // the shift threshold in use: max(threshold_px, kNullSigmas rms_shift_px)
};

class CameraMovedCheck {
 public:
  static constexpr double kNullSigmas = 5;
  static constexpr double kMinResponseFraction = 0.5;
  static constexpr int kMaxNullFrames = 16;  // reference frames kept for the null (native grey copies)

  explicit CameraMovedCheck(CameraMovedOptions options) : options_(options) {}
  // A frame the reference collects (its native image).
  void Collect(const cv::Mat& image);
  // The reference is complete: its native image is the mean of the collected ones.
  void Finish();
  // A frame after the reference. camera_name, frame: for the log lines.
  ShiftCheck Check(const cv::Mat& image, const char* camera_name, long frame);
  bool moved() const { return moved_; }  // a move was seen since Reset
  const ShiftNull& null() const { return null_; }
  void Reset();

 private:
  CameraMovedOptions options_;
  cv::Mat native_sum_, native_ref_, window_;
  std::vector<cv::Mat> collected_frames_;  // the first kMaxNullFrames reference frames, for the null
  ShiftNull null_;
  int collected_ = 0;
  bool moved_ = false;
  long since_reference_ = 0;  // frames checked or skipped since the reference
};

}  // namespace umbra
