#include "daemon/pipeline/calibrate.h"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "daemon/pipeline/filter.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/solve.h"
#include "estimator/detector.h"

namespace umbra {

CalibrationStage::CalibrationStage(int kept_texels, NullCalibrationOptions options, bool enabled, int guard_frames)
    : calibrator_(kept_texels, std::move(options)), enabled_(enabled), guard_frames_(std::max(0, guard_frames)) {}

void CalibrationStage::Reset() {
  calibrator_.Reset();
  cached_at_maps_ = -1;
  pending_.clear();
  quiet_frames_ = 0;
}

int CalibrationStage::Seed(const ReferenceStage& reference, const SolveStage& solve, const FilterStage& filter) {
  if (!enabled_) return 0;
  const std::vector<Eigen::MatrixXf> loo = reference.LeaveOneOutFrames();
  if (loo.empty()) return 0;
  const Eigen::Index pixels = loo.front().rows(), channels = loo.front().cols();
  const Eigen::MatrixXf zero = Eigen::MatrixXf::Zero(pixels, channels);
  const Eigen::VectorXd variance = filter.single_frame_variance();
  int added = 0;
  for (const Eigen::MatrixXf& dy : loo) {
    std::vector<std::uint8_t> valid = reference.base_valid();
    const SolveOutcome solved = solve.Solve(dy, zero, 0.0f, &valid);
    if (!solved.ok) continue;
    calibrator_.AddScores(ZScores(filter.Smooth(solved.luminance), variance));
    ++added;
  }
  return added;
}

void CalibrationStage::AddFrame(const Eigen::VectorXd& value, const Eigen::VectorXd& variance, bool event_near) {
  if (!enabled_) return;
  if (event_near) {  // the held frames were this event's run-up
    pending_.clear();
    quiet_frames_ = 0;
    return;
  }
  if (++quiet_frames_ <= guard_frames_) return;  // the last event's tail
  const Eigen::VectorXd z = ZScores(value, variance);
  double max_abs = -1;
  for (Eigen::Index i = 0; i < z.size(); ++i)
    if (std::isfinite(z[i])) max_abs = std::max(max_abs, std::abs(z[i]));
  if (max_abs < 0) return;  // no finite score: nothing to learn
  pending_.push_back(max_abs);
  while (static_cast<int>(pending_.size()) > guard_frames_) {
    calibrator_.AddMaximum(pending_.front());
    pending_.pop_front();
  }
}

double CalibrationStage::Threshold() const {
  return enabled_ ? calibrator_.Threshold() : calibrator_.BonferroniThreshold();
}

CalibrationStatus CalibrationStage::Status() const {
  const int maps = calibrator_.samples();
  if (cached_at_maps_ >= 0 && maps == cached_at_maps_) return cached_;
  if (cached_at_maps_ >= 0 && maps > 1000 && maps - cached_at_maps_ < 64 && maps > cached_at_maps_) return cached_;
  CalibrationStatus& s = cached_;
  cached_at_maps_ = maps;
  s.configured_false_alarm = calibrator_.options().false_alarm;
  s.threshold_z = Threshold();
  s.bonferroni_z = calibrator_.BonferroniThreshold();
  s.maps = calibrator_.samples();
  s.measured_false_alarm = calibrator_.MeasuredRate();
  s.method = enabled_ ? NullCalibrationMethodName(calibrator_.method()) : "bonferroni";
  return s;
}

}  // namespace umbra
