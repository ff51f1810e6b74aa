#include "estimator/null_calibration.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <stdexcept>

#include "estimator/detector.h"

namespace umbra {
namespace {

constexpr double kEulerGamma = 0.5772156649015329;

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

std::vector<std::string> NullCalibrationOptions::Check() const {
  std::vector<std::string> errors;
  if (!(false_alarm > 0 && false_alarm < 1)) errors.push_back("false_alarm must be in (0, 1), got " + Num(false_alarm));
  if (min_fit_samples < 2) errors.push_back("min_fit_samples must be >= 2, got " + std::to_string(min_fit_samples));
  if (!(empirical_exceedances >= 1)) errors.push_back("empirical_exceedances must be >= 1, got " + Num(empirical_exceedances));
  if (!(max_below_bonferroni >= 0) || !std::isfinite(max_below_bonferroni))
    errors.push_back("max_below_bonferroni must be finite and >= 0, got " + Num(max_below_bonferroni));
  if (capacity < min_fit_samples)
    errors.push_back("capacity must be >= min_fit_samples, got " + std::to_string(capacity));
  return errors;
}

double LeaveOneOutScale(int k) { return k >= 2 ? std::sqrt((k - 1.0) * (k + 1.0)) / k : 0.0; }

Eigen::MatrixXf LeaveOneOutDifferences(const Eigen::Ref<const Eigen::MatrixXf>& frames, const std::vector<double>& gains) {
  const Eigen::Index k = frames.cols();
  if (k < 2 || (!gains.empty() && gains.size() != static_cast<size_t>(k))) return {};
  Eigen::MatrixXd compensated = frames.cast<double>();
  for (Eigen::Index f = 0; f < k && !gains.empty(); ++f) compensated.col(f) /= gains[static_cast<size_t>(f)];
  const Eigen::VectorXd sum = compensated.rowwise().sum();
  const double scale = LeaveOneOutScale(static_cast<int>(k));
  Eigen::MatrixXf out(frames.rows(), k);
  for (Eigen::Index f = 0; f < k; ++f) {
    const Eigen::VectorXd own = compensated.col(f);
    const Eigen::VectorXd others = (sum - own) / static_cast<double>(k - 1);
    out.col(f) = ((own - others) * scale).cast<float>();
  }
  return out;
}

const char* NullCalibrationMethodName(NullCalibrator::Method method) {
  switch (method) {
    case NullCalibrator::Method::kBonferroni: return "bonferroni";
    case NullCalibrator::Method::kGumbel: return "gumbel";
    case NullCalibrator::Method::kEmpirical: return "empirical";
  }
  return "unknown";
}

std::vector<std::string> EmpiricalNullOptions::Check() const {
  std::vector<std::string> errors;
  if (min_maps < 2) errors.push_back("min_maps must be >= 2, got " + std::to_string(min_maps));
  if (window < min_maps)
    errors.push_back("window must be >= min_maps (" + std::to_string(min_maps) + "), got " + std::to_string(window));
  if (!(prior_maps >= 0) || !std::isfinite(prior_maps))
    errors.push_back("prior_maps must be finite and >= 0, got " + Num(prior_maps));
  return errors;
}

NullCalibrator::NullCalibrator(int kept_texels, NullCalibrationOptions options) : options_(options) {
  if (const auto errors = options.Check(); !errors.empty()) {
    std::string s;
    for (const std::string& e : errors) s += (s.empty() ? "" : "; ") + e;
    throw std::invalid_argument("null calibration options: " + s);
  }
  bonferroni_ = DetectionThreshold(kept_texels, options_.false_alarm);
}

void NullCalibrator::Reset() {
  maxima_.clear();
  sorted_.clear();
  next_ = 0;
  ignored_ = 0;
  valid_ = false;
}

void NullCalibrator::AddMaximum(double max_abs_z) {
  if (!std::isfinite(max_abs_z) || max_abs_z < 0) {
    ++ignored_;
    return;
  }
  if (maxima_.size() < static_cast<size_t>(options_.capacity)) {
    maxima_.push_back(max_abs_z);
  } else {
    sorted_.erase(std::lower_bound(sorted_.begin(), sorted_.end(), maxima_[next_]));
    maxima_[next_] = max_abs_z;
    next_ = (next_ + 1) % maxima_.size();
  }
  // Kept sorted by insertion (a memmove, O(n)) so that a refit needs no sort.
  sorted_.insert(std::upper_bound(sorted_.begin(), sorted_.end(), max_abs_z), max_abs_z);
  valid_ = false;
}

void NullCalibrator::AddScores(const Eigen::VectorXd& z) {
  double peak = -1;  // stays negative without a finite entry: AddMaximum ignores it
  for (Eigen::Index i = 0; i < z.size(); ++i)
    if (std::isfinite(z[i])) peak = std::max(peak, std::abs(z[i]));
  AddMaximum(peak);
}

void NullCalibrator::Update() const {
  if (valid_) return;
  valid_ = true;
  const double alpha = options_.false_alarm;
  const size_t n = maxima_.size();
  double t = bonferroni_;
  method_ = Method::kBonferroni;
  location_ = scale_ = shape_ = 0;
  if (n >= static_cast<size_t>(options_.min_fit_samples)) {
    const std::vector<double>& sorted = sorted_;
    // L-moments from the unbiased probability-weighted moments b0, b1, b2.
    double b0 = 0, b1 = 0, b2 = 0;
    const double nd = static_cast<double>(n);
    for (size_t i = 0; i < n; ++i) {
      const double r = static_cast<double>(i);
      b0 += sorted[i];
      b1 += sorted[i] * r / (nd - 1);
      if (n > 2) b2 += sorted[i] * r * (r - 1) / ((nd - 1) * (nd - 2));
    }
    b0 /= nd;
    b1 /= nd;
    b2 /= nd;
    const double l1 = b0, l2 = std::max(0.0, 2 * b1 - b0), l3 = 6 * b2 - 6 * b1 + b0;
    // GEV shape from the L-skewness (Hosking, Wallis, Wood 1985), never on
    // the light side of Gumbel (shape <= 0): a bounded fitted tail would
    // understate the rare maxima that heavy-tailed noise produces.
    const double tau3 = l2 > 0 ? l3 / l2 : 0.0;
    const double c = 2.0 / (3.0 + tau3) - std::log(2.0) / std::log(3.0);
    shape_ = std::min(0.0, 7.8590 * c + 2.9554 * c * c);
    if (shape_ > -1e-6) {
      shape_ = 0;
      scale_ = l2 / std::log(2.0);
      location_ = l1 - kEulerGamma * scale_;
    } else {
      const double g = std::tgamma(1.0 + shape_);
      scale_ = l2 * shape_ / ((1.0 - std::pow(2.0, -shape_)) * g);
      location_ = l1 + scale_ * (g - 1.0) / shape_;
    }
    if (static_cast<double>(n) * alpha >= options_.empirical_exceedances) {
      // Rank from the top: the threshold lies between the j-th and (j+1)-th largest, j = floor(alpha n).
      const auto j = std::max<size_t>(1, static_cast<size_t>(std::floor(alpha * static_cast<double>(n))));
      const double above = sorted[n - j], below = sorted[n - 1 - j];
      t = 0.5 * (above + below);
      method_ = Method::kEmpirical;
    } else {
      const double y = -std::log1p(-alpha);  // -ln F at F = 1 - alpha
      t = shape_ == 0 ? location_ - scale_ * std::log(y) : location_ + scale_ * (1.0 - std::pow(y, shape_)) / shape_;
      method_ = Method::kGumbel;
    }
  }
  threshold_ = std::isfinite(t) ? std::max(t, bonferroni_ - options_.max_below_bonferroni) : bonferroni_;
}

double NullCalibrator::Threshold() const {
  Update();
  return threshold_;
}

NullCalibrator::Method NullCalibrator::method() const {
  Update();
  return method_;
}

double NullCalibrator::gumbel_location() const {
  Update();
  return location_;
}

double NullCalibrator::gumbel_scale() const {
  Update();
  return scale_;
}

double NullCalibrator::gev_shape() const {
  Update();
  return shape_;
}

double NullCalibrator::MeasuredRate() const {
  if (maxima_.empty()) return 0;
  const double t = Threshold();
  size_t above = 0;
  for (double v : maxima_) above += v >= t ? 1 : 0;
  return static_cast<double>(above) / static_cast<double>(maxima_.size());
}

}  // namespace umbra
