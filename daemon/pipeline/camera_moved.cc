#include "daemon/pipeline/camera_moved.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "daemon/logging.h"

namespace umbra {

cv::Mat NativeGrey(const cv::Mat& image) {
  cv::Mat grey;
  if (image.channels() == 3)
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else if (image.channels() == 4)
    cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  else
    grey = image;
  const double scale = grey.depth() == CV_8U ? 1.0 / 255 : grey.depth() == CV_16U ? 1.0 / 65535 : 1.0;
  cv::Mat f;
  grey.convertTo(f, CV_32F, scale);
  cv::patchNaNs(f, 0);
  return f;
}

bool ShiftSeenAtHalfResolution(const cv::Mat& reference, const cv::Mat& frame, const cv::Point2d& shift) {
  if (reference.size() != frame.size() || reference.cols < 16 || reference.rows < 16) return false;
  cv::Mat reference_half, frame_half, window_half;
  cv::pyrDown(reference, reference_half);
  cv::pyrDown(frame, frame_half);
  cv::createHanningWindow(window_half, reference_half.size(), CV_32F);
  const cv::Point2d half = cv::phaseCorrelate(reference_half, frame_half, window_half);
  const double disagreement = std::hypot(2 * half.x - shift.x, 2 * half.y - shift.y);
  return std::isfinite(disagreement) && disagreement <= std::max(1.0, kHalfResolutionTolerance * std::hypot(shift.x, shift.y));
}

void CameraMovedCheck::Collect(const cv::Mat& image) {
  ++collected_;
  if (options_.check_every <= 0) return;
  const cv::Mat grey = NativeGrey(image);
  if (native_sum_.empty() || native_sum_.size() != grey.size()) {
    native_sum_ = grey.clone();
    collected_frames_.clear();
  } else {
    native_sum_ += grey;
  }
  if (static_cast<int>(collected_frames_.size()) < kMaxNullFrames) collected_frames_.push_back(grey.clone());
}

void CameraMovedCheck::Finish() {
  if (native_sum_.empty()) return;
  native_ref_ = native_sum_ / collected_;
  cv::createHanningWindow(window_, native_ref_.size(), CV_32F);
  // Leave one out: each kept frame against the mean of all the others.
  null_ = ShiftNull{};
  const int kept = static_cast<int>(collected_frames_.size());
  if (kept >= 2 && collected_ >= 2) {
    std::vector<double> magnitudes, responses;
    for (const cv::Mat& frame : collected_frames_) {
      const cv::Mat others = (native_sum_ - frame) / (collected_ - 1);
      double response = 0;
      const cv::Point2d shift = cv::phaseCorrelate(others, frame, window_, &response);
      magnitudes.push_back(std::isfinite(shift.x) && std::isfinite(shift.y) ? std::hypot(shift.x, shift.y) : 0.0);
      responses.push_back(std::isfinite(response) ? response : 0.0);
    }
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    null_.frames = kept;
    // Robust: for a 2-D Gaussian shift error the RMS magnitude is sqrt(2 / (2 ln 2)) = 1.201 times the median
    // one, and one odd reference frame (a person passing) does not move a median.
    null_.rms_shift_px = 1.201 * median(magnitudes);
    null_.median_response = median(responses);
  }
  null_.threshold_px = std::max(options_.threshold_px, kNullSigmas * null_.rms_shift_px);
  collected_frames_.clear();
  collected_frames_.shrink_to_fit();
}

ShiftCheck CameraMovedCheck::Check(const cv::Mat& image, const char* camera_name, long frame) {
  ShiftCheck r;
  if (native_ref_.empty() || options_.check_every <= 0 || since_reference_++ % options_.check_every != 0) return r;
  const cv::Mat grey = NativeGrey(image);
  if (grey.size() != native_ref_.size()) return r;
  double response = 0;
  const cv::Point2d shift = cv::phaseCorrelate(native_ref_, grey, window_, &response);
  r.checked = true;
  r.shift_x_px = shift.x;
  r.shift_y_px = shift.y;
  const double magnitude = std::hypot(shift.x, shift.y);
  const double threshold = null_.threshold_px > 0 ? null_.threshold_px : options_.threshold_px;
  // A shift the estimator found in noise has a weak peak and is not found
  // again at half the resolution; a real move of the scene has neither flaw.
  const bool sharp = null_.frames == 0 || response >= kMinResponseFraction * null_.median_response;
  const bool confirmed =
      magnitude > threshold && !moved_ && sharp && ShiftSeenAtHalfResolution(native_ref_, grey, shift);
  if (magnitude > threshold && !confirmed && !moved_) {
    DaemonLogger()->info("camera '{}': frame {}: shift ({:.2f}, {:.2f}) px (peak response {:.3g}, the reference "
                         "frames' {:.3g}) {}: the estimator's noise, not a move",
                         camera_name, frame, shift.x, shift.y, response, null_.median_response,
                         sharp ? "not seen at half resolution" : "a weak peak");
  } else if (magnitude > threshold && !moved_) {
    moved_ = true;
    r.moved_now = true;
    DaemonLogger()->error(
        "camera '{}': frame {}: the image moved by ({:.2f}, {:.2f}) px against the reference (threshold {} px): "
        "occluder events stop, since their directions would be wrong. Re-align the camera (umbra calibrate / umbra "
        "align) and rebuild the model (umbra build), then restart umbrad",
        camera_name, frame, shift.x, shift.y, threshold);
  } else if (magnitude > 0.3 * threshold && magnitude <= threshold && !moved_) {
    DaemonLogger()->info("camera '{}': frame {}: small image shift ({:.2f}, {:.2f}) px against the reference (below "
                         "the {} px threshold)",
                         camera_name, frame, shift.x, shift.y, threshold);
  }
  return r;
}

void CameraMovedCheck::Reset() {
  native_sum_.release();
  native_ref_.release();
  collected_frames_.clear();
  null_ = ShiftNull{};
  collected_ = 0;
  moved_ = false;
  since_reference_ = 0;
}

}  // namespace umbra
