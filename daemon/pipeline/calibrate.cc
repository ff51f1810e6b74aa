#include "daemon/pipeline/calibrate.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "daemon/pipeline/filter.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/solve.h"
#include "estimator/detector.h"

namespace umbra {

CalibrationStage::CalibrationStage(int kept_texels, NullCalibrationOptions options, bool enabled, int guard_frames,
                                   EmpiricalNullOptions empirical)
    : calibrator_(kept_texels, std::move(options)),
      enabled_(enabled),
      guard_frames_(std::max(0, guard_frames)),
      empirical_(empirical) {
  if (const std::vector<std::string> errors = empirical_.Check(); !errors.empty())
    throw std::invalid_argument(fmt::format("empirical null options: {}", fmt::join(errors, "; ")));
}

void CalibrationStage::Reset() {
  calibrator_.Reset();
  cached_at_maps_ = -1;
  pending_.clear();
  quiet_frames_ = 0;
  // The texels' offsets include the reference's own noise: a new reference, a new null.
  null_sum_.resize(0);
  null_sum2_.resize(0);
  null_count_.resize(0);
  null_weight_ = 0;
  null_mean_.resize(0);
  null_sd_ = 1;
  recent_nulls_.clear();
  standardised_ = false;
}

bool CalibrationStage::standardising() const { return enabled_ && empirical_.enabled && standardised_; }

bool CalibrationStage::TexelNull(const Eigen::VectorXd& sum, const Eigen::VectorXd& sum2, const Eigen::VectorXd& count,
                                 double weight, double min_weight, Eigen::VectorXd* mean, double* sd) const {
  if (weight < min_weight || sum.size() == 0) return false;
  const Eigen::Index n = sum.size();
  std::vector<double> var;
  var.reserve(static_cast<size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const double c = count[i];
    if (!(c > 1)) continue;
    const double m = sum[i] / c;
    // (the weighted count's n / (n - 1): an unbiased variance about the texel's mean)
    var.push_back(std::max(0.0, sum2[i] / c - m * m) * c / (c - 1));
  }
  if (var.empty()) return false;
  std::nth_element(var.begin(), var.begin() + static_cast<std::ptrdiff_t>(var.size() / 2), var.end());
  if (!(var[var.size() / 2] > 0) || !std::isfinite(var[var.size() / 2])) return false;
  *sd = std::sqrt(var[var.size() / 2]);
  // Each texel's offset, shrunk towards none by prior_maps pseudo-maps.
  mean->setZero(n);
  for (Eigen::Index i = 0; i < n; ++i)
    if (count[i] > 1) (*mean)[i] = sum[i] / (count[i] + empirical_.prior_maps);
  return true;
}

void CalibrationStage::AddNull(const Eigen::VectorXd& z) {
  if (!empirical_.enabled || z.size() == 0) return;
  if (null_sum_.size() != z.size()) {
    null_sum_.setZero(z.size());
    null_sum2_.setZero(z.size());
    null_count_.setZero(z.size());
    null_weight_ = 0;
  }
  const double keep = 1.0 - 1.0 / empirical_.window;
  null_sum_ *= keep;
  null_sum2_ *= keep;
  null_count_ *= keep;
  null_weight_ = keep * null_weight_ + 1;
  for (Eigen::Index i = 0; i < z.size(); ++i) {
    if (!std::isfinite(z[i])) continue;
    null_sum_[i] += z[i];
    null_sum2_[i] += z[i] * z[i];
    null_count_[i] += 1;
  }
  if (standardised_) {
    TexelNull(null_sum_, null_sum2_, null_count_, null_weight_, empirical_.min_maps, &null_mean_, &null_sd_);
    return;
  }
  recent_nulls_.push_back(z.cast<float>());
  // Bounded: maps that never make a usable null (every texel constant, say)
  // must not pile up on a camera that runs for months.
  while (recent_nulls_.size() > static_cast<size_t>(2 * empirical_.min_maps)) recent_nulls_.pop_front();
  if (!TexelNull(null_sum_, null_sum2_, null_count_, null_weight_, empirical_.min_maps, &null_mean_, &null_sd_)) return;
  // From now on maps are thresholded in the standardised units: the maxima
  // collected in the model's units (the leave-one-out maps, the first live
  // ones) no longer describe them. The live null maps seen so far are
  // re-scored, each against the null of the others (scored against a null
  // that contains it, a map's own extremes would widen its texels' sd and
  // hide them: the threshold would come out low), and the frames still
  // held against the whole null.
  standardised_ = true;
  calibrator_.Reset();
  cached_at_maps_ = -1;
  const Eigen::VectorXd kept_mean = null_mean_;
  const double kept_sd = null_sd_;
  const int n = static_cast<int>(recent_nulls_.size());
  for (int j = 0; j < n; ++j) {
    const Eigen::VectorXd zj = recent_nulls_[static_cast<size_t>(j)].cast<double>();
    const double w = std::pow(keep, n - 1 - j);  // its weight after the forgetting since
    Eigen::VectorXd sum = null_sum_, sum2 = null_sum2_, count = null_count_;
    for (Eigen::Index i = 0; i < zj.size(); ++i)
      if (std::isfinite(zj[i])) {
        sum[i] -= w * zj[i];
        sum2[i] -= w * zj[i] * zj[i];
        count[i] -= w;
      }
    // (against the others even though there are fewer than min_maps of them)
    if (TexelNull(sum, sum2, count, null_weight_ - w, 0, &null_mean_, &null_sd_))
      calibrator_.AddMaximum(MaxStandardised(zj));
  }
  null_mean_ = kept_mean;
  null_sd_ = kept_sd;
  recent_nulls_.clear();
  for (Pending& held : pending_) held.max_abs = MaxStandardised(held.z);
}

double CalibrationStage::MaxStandardised(const Eigen::VectorXd& z) const {
  const bool standardise = standardised_ && null_mean_.size() == z.size();
  double max_abs = -1;
  for (Eigen::Index i = 0; i < z.size(); ++i) {
    const double v = standardise ? (z[i] - null_mean_[i]) / null_sd_ : z[i];
    if (std::isfinite(v)) max_abs = std::max(max_abs, std::abs(v));
  }
  return max_abs;
}

void CalibrationStage::Standardise(Eigen::VectorXd* value, Eigen::VectorXd* variance) const {
  if (!standardising() || null_mean_.size() != value->size() || variance->size() != value->size()) return;
  for (Eigen::Index i = 0; i < value->size(); ++i) {
    const double v = (*variance)[i];
    if (!(v > 0) || !std::isfinite(v)) continue;
    (*value)[i] -= null_mean_[i] * std::sqrt(v);
    (*variance)[i] = v * null_sd_ * null_sd_;
  }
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
  Pending held;
  held.z = ZScores(value, variance);
  held.max_abs = MaxStandardised(held.z);
  if (held.max_abs < 0) return;  // no finite score: nothing to learn
  if (!empirical_.enabled) held.z.resize(0);
  pending_.push_back(std::move(held));
  while (static_cast<int>(pending_.size()) > guard_frames_) {
    Pending oldest = std::move(pending_.front());
    pending_.pop_front();
    calibrator_.AddMaximum(oldest.max_abs);
    AddNull(oldest.z);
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
  s.standardised = standardising();
  s.null_weight = null_weight_;
  s.null_sd = standardising() ? null_sd_ : 1.0;
  s.null_mean_max = null_mean_.size() > 0 ? null_mean_.cwiseAbs().maxCoeff() : 0.0;
  return s;
}

}  // namespace umbra
