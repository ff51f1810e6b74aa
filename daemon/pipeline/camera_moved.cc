#include "daemon/pipeline/camera_moved.h"

#include <cmath>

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

void CameraMovedCheck::Collect(const cv::Mat& image) {
  ++collected_;
  if (options_.check_every <= 0) return;
  const cv::Mat grey = NativeGrey(image);
  if (native_sum_.empty() || native_sum_.size() != grey.size())
    native_sum_ = grey.clone();
  else
    native_sum_ += grey;
}

void CameraMovedCheck::Finish() {
  if (native_sum_.empty()) return;
  native_ref_ = native_sum_ / collected_;
  cv::createHanningWindow(window_, native_ref_.size(), CV_32F);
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
  if (magnitude > options_.threshold_px && !moved_) {
    moved_ = true;
    r.moved_now = true;
    DaemonLogger()->error(
        "camera '{}': frame {}: the image moved by ({:.2f}, {:.2f}) px against the reference (threshold {} px): "
        "occluder events stop, since their directions would be wrong. Re-align the camera (umbra calibrate / umbra "
        "align) and rebuild the model (umbra build), then restart umbrad",
        camera_name, frame, shift.x, shift.y, options_.threshold_px);
  } else if (magnitude > 0.3 * options_.threshold_px && !moved_) {
    DaemonLogger()->info("camera '{}': frame {}: small image shift ({:.2f}, {:.2f}) px against the reference (below "
                         "the {} px threshold)",
                         camera_name, frame, shift.x, shift.y, options_.threshold_px);
  }
  return r;
}

void CameraMovedCheck::Reset() {
  native_sum_.release();
  native_ref_.release();
  collected_ = 0;
  moved_ = false;
  since_reference_ = 0;
}

}  // namespace umbra
