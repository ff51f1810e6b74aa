#include "daemon/pipeline/camera_moved.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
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

namespace {

// cv::phaseCorrelate with a window multiplies its inputs by it in place when
// their size needs no padding (OpenCV 4.6: the padded images share the
// inputs' data; 256 x 256 is such a size). The check's reference was thus
// windowed once more at every check: after a few, only its centre was left
// (its mean 0.04 where the frames' is 0.22 on the demo), every later shift
// was measured against that, and the ECC registration diverged on it
// (-2.3, 3.3 px for a 0.3 px shift). Copies go in instead.
cv::Point2d PhaseCorrelate(const cv::Mat& a, const cv::Mat& b, const cv::Mat& window, double* response = nullptr) {
  return cv::phaseCorrelate(a.clone(), b.clone(), window, response);
}

}  // namespace

bool ShiftSeenAtHalfResolution(const cv::Mat& reference, const cv::Mat& frame, const cv::Point2d& shift) {
  if (reference.size() != frame.size() || reference.cols < 16 || reference.rows < 16) return false;
  cv::Mat reference_half, frame_half, window_half;
  cv::pyrDown(reference, reference_half);
  cv::pyrDown(frame, frame_half);
  cv::createHanningWindow(window_half, reference_half.size(), CV_32F);
  const cv::Point2d half = PhaseCorrelate(reference_half, frame_half, window_half);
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
      const cv::Point2d shift = PhaseCorrelate(others, frame, window_, &response);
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
    if (options_.compensate) {
      std::vector<double> registered;
      for (const cv::Mat& frame : collected_frames_) {
        if (static_cast<int>(registered.size()) >= kMaxRegisterNullFrames) break;
        cv::Point2d s;
        const cv::Mat others = (native_sum_ - frame) / (collected_ - 1);
        // (a frame that does not converge counts as a large error: the registration is not to be trusted)
        registered.push_back(Ecc(others, frame, {0, 0}, &s) ? std::hypot(s.x, s.y) : options_.threshold_px);
      }
      if (registered.size() >= 2) null_.register_rms_px = 1.201 * median(registered);
    }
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
  const cv::Point2d shift = PhaseCorrelate(native_ref_, grey, window_, &response);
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
  if (options_.compensate && !moved_ && magnitude <= threshold &&
      (magnitude > std::max(kRegisterGatePx, kGateSigmas * null_.rms_shift_px) || compensation_ != cv::Point2d(0, 0)))
    Register(grey, camera_name, frame, &r);
  return r;
}

bool CameraMovedCheck::Ecc(const cv::Mat& reference, const cv::Mat& frame, cv::Point2d start, cv::Point2d* shift) {
  cv::Mat warp = (cv::Mat_<float>(2, 3) << 1, 0, static_cast<float>(start.x), 0, 1, static_cast<float>(start.y));
  try {
    // On a Gaussian-smoothed image (5 px): without it 0.3 px read as 0.04 in 50 iterations.
    cv::findTransformECC(reference, frame, warp, cv::MOTION_TRANSLATION,
                         cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 1e-5), cv::noArray(),
                         /*gaussFiltSize=*/5);
  } catch (const cv::Exception&) {  // (no convergence: a frame of noise, a large change)
    return false;
  }
  *shift = cv::Point2d(warp.at<float>(0, 2), warp.at<float>(1, 2));
  return std::isfinite(shift->x) && std::isfinite(shift->y);
}

void CameraMovedCheck::Register(const cv::Mat& grey, const char* camera_name, long frame, ShiftCheck* r) {
  // From the shift held now (or none): a few iterations when it still holds.
  cv::Point2d found;
  if (!Ecc(native_ref_, grey, compensation_, &found)) {
    DaemonLogger()->debug("camera '{}': frame {}: sub-pixel registration did not converge; the compensation stays",
                          camera_name, frame);
    return;
  }
  r->registered = true;
  r->register_x_px = found.x;
  r->register_y_px = found.y;
  const double magnitude = std::hypot(found.x, found.y);
  const cv::Point2d before = compensation_;
  // Beyond the move threshold it is the move check's (its own estimate); below kCompensateMinPx nothing to undo.
  const double least = std::max(kCompensateMinPx, kCompensateSigmas * null_.register_rms_px);
  compensation_ = magnitude >= least && magnitude <= options_.threshold_px ? found : cv::Point2d(0, 0);
  const bool was = before != cv::Point2d(0, 0), is = compensation_ != cv::Point2d(0, 0);
  if (is && (!was || std::hypot(compensation_.x - before.x, compensation_.y - before.y) >= kCompensateMinPx))
    DaemonLogger()->info("camera '{}': frame {}: sub-pixel shift ({:.3f}, {:.3f}) px against the reference: frames "
                         "are resampled to undo it",
                         camera_name, frame, compensation_.x, compensation_.y);
  else if (was && !is)
    DaemonLogger()->info("camera '{}': frame {}: the view is back on the reference (registered shift {:.3f} px): "
                         "frames are no longer resampled",
                         camera_name, frame, magnitude);
}

cv::Mat CameraMovedCheck::Undo(const cv::Mat& image) const {
  if (compensation_ == cv::Point2d(0, 0) || image.empty()) return image;
  // Frame content sits at reference + compensation: sample it there.
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, compensation_.x, 0, 1, compensation_.y);
  cv::Mat out;
  // Cubic: a linear resampling blurs the edges it moves (weights 0.7 / 0.3
  // for 0.3 px), and the blur alone started 5 events on recordings/demo/static
  // shifted by 0.3 px with a Lanczos resampling; cubic (and Lanczos) 0.
  cv::warpAffine(image, out, m, image.size(), cv::INTER_CUBIC | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
  return out;
}

void CameraMovedCheck::Reset() {
  native_sum_.release();
  native_ref_.release();
  collected_frames_.clear();
  null_ = ShiftNull{};
  collected_ = 0;
  moved_ = false;
  since_reference_ = 0;
  compensation_ = cv::Point2d(0, 0);
}

}  // namespace umbra
