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
// it)): a real move of the scene passes both, a peak found in noise fails.
//
// Sub-pixel shifts (compensate): a camera that creeps by a fraction of a
// pixel (thermal drift, a mount settling, wind) moves every edge of the
// object in the image, and the map explains that with light: on
// recordings/demo/static shifted by 0.3 px, 27-36 false events, all below
// any move threshold. Phase correlation reads such a shift short (0.3 px as
// 0.22-0.24: its peak interpolation is biased), so a check whose phase shift
// exceeds kRegisterGatePx (or while a compensation is held) registers the
// frame by ECC (cv::findTransformECC, translation, on a Gaussian-smoothed
// image: 0.30-0.33 for that shift, within 0.06 px of 0 on the walk, whose
// moving shadow pulls it). A registered shift of at least kCompensateMinPx
// becomes the compensation, which the pipeline undoes on every frame
// (Undo: the native image resampled by it) until the next check; below
// it the compensation ends. Units: native image pixels. Not thread-safe.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace umbra {

struct CameraMovedOptions {
  int check_every = 10;       // frames between checks, >= 1 (0 = never check)
  double threshold_px = 1.0;  // > 0
  bool compensate = true;     // register and undo sub-pixel shifts (below threshold_px)
};

struct ShiftCheck {
  bool checked = false;       // this frame was checked
  double shift_x_px = 0, shift_y_px = 0;
  bool moved_now = false;     // this frame found the move (the first beyond the threshold)
  bool registered = false;    // the ECC registration ran on this frame
  double register_x_px = 0, register_y_px = 0;  // its shift (registered)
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
  double register_rms_px = 0;      // the same for the ECC registration (compensate; 0: not measured)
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
  // The shift being undone (0, 0: none): frame content sits at
  // reference + compensation. Undo resamples a native frame (any depth and
  // channel count) so that it lines up with the reference again.
  cv::Point2d compensation() const { return compensation_; }
  cv::Mat Undo(const cv::Mat& image) const;
  // A registration runs when the phase shift exceeds the larger of
  // kRegisterGatePx and kGateSigmas times the phase null's RMS; its shift is
  // undone when it exceeds the larger of kCompensateMinPx and
  // kCompensateSigmas times the registration's own null RMS (leave-one-out
  // over the reference frames, as for the phase correlation): on noisy
  // frames (path-traced, 0.18 px phase RMS) a registration is noise too.
  static constexpr double kRegisterGatePx = 0.08;
  static constexpr double kGateSigmas = 3;
  static constexpr double kCompensateMinPx = 0.05;
  static constexpr double kCompensateSigmas = 4;
  static constexpr int kMaxRegisterNullFrames = 8;
  const ShiftNull& null() const { return null_; }
  void Reset();

 private:
  void Register(const cv::Mat& grey, const char* camera_name, long frame, ShiftCheck* r);
  // ECC translation of frame against reference from `start`; false: no convergence.
  static bool Ecc(const cv::Mat& reference, const cv::Mat& frame, cv::Point2d start, cv::Point2d* shift);

  CameraMovedOptions options_;
  cv::Mat native_sum_, native_ref_, window_;
  std::vector<cv::Mat> collected_frames_;  // the first kMaxNullFrames reference frames, for the null
  ShiftNull null_;
  int collected_ = 0;
  bool moved_ = false;
  long since_reference_ = 0;  // frames checked or skipped since the reference
  cv::Point2d compensation_{0, 0};
};

}  // namespace umbra
