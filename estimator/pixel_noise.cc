#include "estimator/pixel_noise.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "estimator/random.h"

namespace umbra {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::uint64_t kMadDomain = 0x4D4144ull;  // "MAD": the consistency constants' own stream

// Median of v (reordered in place); the mean of the two middle values for an
// even size. v must not be empty.
double MedianInPlace(std::vector<double>* v) {
  const size_t n = v->size(), mid = n / 2;
  std::nth_element(v->begin(), v->begin() + static_cast<std::ptrdiff_t>(mid), v->end());
  const double upper = (*v)[mid];
  if (n % 2 == 1) return upper;
  const double lower = *std::max_element(v->begin(), v->begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

// MAD^2 of the values in v (reordered; v is overwritten with |v - median|).
double MadSquaredInPlace(std::vector<double>* v) {
  const double med = MedianInPlace(v);
  for (double& x : *v) x = std::abs(x - med);
  const double mad = MedianInPlace(v);
  return mad * mad;
}

struct MadConstants {
  double mean = 0.5;    // E[MAD^2] of unit normals
  double median = 0.5;  // median of MAD^2 (the bin medians of the prior fit are corrected by mean / median)
};

MadConstants ComputeMadConstants(int samples) {
  MadConstants c;
  const int trials = std::max(2000, 400000 / samples);
  Random rng(static_cast<std::uint64_t>(samples), 0, kMadDomain);
  std::vector<double> draw(static_cast<size_t>(samples)), values(static_cast<size_t>(trials));
  double sum = 0;
  for (int t = 0; t < trials; ++t) {
    for (double& x : draw) x = rng.Gaussian();
    values[static_cast<size_t>(t)] = MadSquaredInPlace(&draw);
    sum += values[static_cast<size_t>(t)];
  }
  c.mean = samples == 2 ? 0.5 : sum / trials;  // K = 2: MAD = |x1 - x2| / 2, E = Var(x1 - x2) / 4 exactly
  c.median = MedianInPlace(&values);
  return c;
}

// E[min(Z^2, c^2)] for a standard normal Z: P(|Z| < c) - 2 c phi(c) + c^2 P(|Z| >= c).
double ClippedSquareExpectation(double c) {
  const double tail = std::erfc(c / std::sqrt(2.0));  // P(|Z| >= c)
  const double phi = std::exp(-0.5 * c * c) / std::sqrt(2.0 * 3.141592653589793);
  return (1.0 - tail) - 2.0 * c * phi + c * c * tail;
}

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

std::vector<std::string> PixelNoiseOptions::Check() const {
  std::vector<std::string> errors;
  if (!(prior_frames >= 0) || !std::isfinite(prior_frames))
    errors.push_back("prior_frames must be finite and >= 0, got " + Num(prior_frames));
  if (!(forgetting > 0 && forgetting <= 1)) errors.push_back("forgetting must be in (0, 1], got " + Num(forgetting));
  if (!(clip_sigma > 0) || !std::isfinite(clip_sigma))
    errors.push_back("clip_sigma must be finite and > 0, got " + Num(clip_sigma));
  return errors;
}

double MadSquaredConstant(int samples) {
  if (samples < 2) return kInf;
  return ComputeMadConstants(samples).mean;
}

double RobustGain(const Eigen::Ref<const Eigen::VectorXf>& y, const Eigen::Ref<const Eigen::VectorXd>& ref) {
  if (y.size() != ref.size() || y.size() == 0) return 1.0;
  std::vector<double> positive;
  positive.reserve(static_cast<size_t>(ref.size()));
  for (Eigen::Index i = 0; i < ref.size(); ++i)
    if (ref[i] > 0 && std::isfinite(ref[i])) positive.push_back(ref[i]);
  if (positive.empty()) return 1.0;
  // Dark pixels are left out: their ratio is mostly noise.
  const double floor = 0.1 * MedianInPlace(&positive);
  std::vector<double> ratios;
  ratios.reserve(positive.size());
  for (Eigen::Index i = 0; i < ref.size(); ++i)
    if (ref[i] > floor && std::isfinite(ref[i]) && std::isfinite(y[i])) ratios.push_back(y[i] / ref[i]);
  if (ratios.empty()) return 1.0;
  const double gain = MedianInPlace(&ratios);
  return gain > 0 && std::isfinite(gain) ? gain : 1.0;
}

PixelNoise::PixelNoise(int pixels, PixelNoiseOptions options) : pixels_(pixels), options_(options) {
  if (pixels < 1) throw std::invalid_argument("PixelNoise: pixels must be >= 1, got " + std::to_string(pixels));
  if (const auto errors = options.Check(); !errors.empty()) {
    std::string s;
    for (const std::string& e : errors) s += (s.empty() ? "" : "; ") + e;
    throw std::invalid_argument("pixel noise options: " + s);
  }
  reference_ = Eigen::VectorXd::Zero(pixels);
  raw_ = Eigen::VectorXd::Zero(pixels);
  count_ = Eigen::VectorXd::Zero(pixels);
  clip_expectation_ = ClippedSquareExpectation(options_.clip_sigma);
}

void PixelNoise::Initialise(const Eigen::Ref<const Eigen::MatrixXf>& frames) {
  const Eigen::Index k_frames = frames.cols();
  if (frames.rows() != pixels_ || k_frames < 2)
    throw std::invalid_argument("PixelNoise::Initialise: frames are " + std::to_string(frames.rows()) + " x " +
                                std::to_string(k_frames) + ", expected " + std::to_string(pixels_) +
                                " pixels x at least 2 frames");
  const auto k = static_cast<size_t>(k_frames);
  // A first, gain-blind centre per pixel (the median over frames) to measure each frame's gain against.
  Eigen::VectorXd centre(pixels_);
  std::vector<double> values;
  values.reserve(k);
  for (int i = 0; i < pixels_; ++i) {
    values.clear();
    for (Eigen::Index f = 0; f < k_frames; ++f)
      if (std::isfinite(frames(i, f))) values.push_back(frames(i, f));
    centre[i] = values.empty() ? 0.0 : MedianInPlace(&values);
  }
  gains_.assign(k, 1.0);
  // Two passes: the per-pixel median picks one noisy frame per pixel; the
  // mean of the gain-compensated frames is a steadier centre for the second.
  for (int pass = 0; pass < 2; ++pass) {
    double gain_sum = 0;
    for (size_t f = 0; f < k; ++f) gain_sum += gains_[f] = RobustGain(frames.col(static_cast<Eigen::Index>(f)), centre);
    for (double& g : gains_) g /= gain_sum / static_cast<double>(k);
    if (pass == 1) break;
    for (int i = 0; i < pixels_; ++i) {
      double sum = 0;
      int n = 0;
      for (size_t f = 0; f < k; ++f) {
        const float v = frames(i, static_cast<Eigen::Index>(f));
        if (std::isfinite(v)) sum += v / gains_[f], ++n;
      }
      centre[i] = n > 0 ? sum / n : 0.0;
    }
  }

  std::map<int, MadConstants> constants;  // per count of finite values (usually only K)
  const MadConstants& full = constants[static_cast<int>(k)] = ComputeMadConstants(static_cast<int>(k));
  for (int i = 0; i < pixels_; ++i) {
    values.clear();
    for (size_t f = 0; f < k; ++f) {
      const float v = frames(i, static_cast<Eigen::Index>(f));
      if (std::isfinite(v)) values.push_back(v / gains_[f]);
    }
    const int n = static_cast<int>(values.size());
    double sum = 0;
    for (double v : values) sum += v;
    reference_[i] = n > 0 ? sum / n : 0.0;
    count_[i] = n >= 2 ? n : 0;
    if (n < 2) {
      raw_[i] = 0;
      continue;
    }
    auto it = constants.find(n);
    if (it == constants.end()) it = constants.emplace(n, ComputeMadConstants(n)).first;
    raw_[i] = MadSquaredInPlace(&values) / it->second.mean;
  }
  reference_frames_ = static_cast<int>(k);
  FitPrior(full.mean / full.median);
  initialised_ = true;
}

void PixelNoise::FitPrior(double mad_mean_over_median) {
  std::vector<int> order;
  for (int i = 0; i < pixels_; ++i)
    if (count_[i] >= 2) order.push_back(i);
  slope_ = offset_ = 0;
  if (order.empty()) {
    floor_ = 1e-30;
    return;
  }
  std::sort(order.begin(), order.end(), [&](int l, int r) { return reference_[l] < reference_[r]; });
  const int bins = std::min<int>(32, static_cast<int>(order.size()));
  std::vector<double> bin_mean, bin_var, bin_count, scratch;
  for (int b = 0; b < bins; ++b) {
    const size_t lo = order.size() * static_cast<size_t>(b) / static_cast<size_t>(bins);
    const size_t hi = order.size() * static_cast<size_t>(b + 1) / static_cast<size_t>(bins);
    if (hi <= lo) continue;
    scratch.clear();
    for (size_t j = lo; j < hi; ++j) scratch.push_back(reference_[order[j]]);
    bin_mean.push_back(MedianInPlace(&scratch));
    scratch.clear();
    for (size_t j = lo; j < hi; ++j) scratch.push_back(raw_[order[j]]);
    // The median of raw_i sits below its mean (MAD^2 is skewed): rescaled so that the prior is a variance.
    bin_var.push_back(MedianInPlace(&scratch) * mad_mean_over_median);
    bin_count.push_back(static_cast<double>(hi - lo));
  }
  std::vector<double> sorted_var = bin_var;
  const double median_var = MedianInPlace(&sorted_var);
  const double spread = bin_mean.back() - bin_mean.front();
  if (!(spread > 1e-9 * std::max(1.0, std::abs(bin_mean.back())))) {
    offset_ = median_var;  // a flat scene: the slope is not identifiable
  } else {
    // Least squares of var = a m + b, each bin weighted by count / var^2 (equal relative errors).
    double sw = 0, sm = 0, sv = 0, smm = 0, smv = 0;
    for (size_t b = 0; b < bin_mean.size(); ++b) {
      const double w = bin_count[b] / std::max(bin_var[b] * bin_var[b], 1e-300);
      sw += w;
      sm += w * bin_mean[b];
      sv += w * bin_var[b];
      smm += w * bin_mean[b] * bin_mean[b];
      smv += w * bin_mean[b] * bin_var[b];
    }
    const double det = sw * smm - sm * sm;
    slope_ = det > 0 ? (sw * smv - sm * sv) / det : 0.0;
    offset_ = det > 0 ? (sv - slope_ * sm) / sw : sv / sw;
    if (slope_ < 0) {
      slope_ = 0;
      offset_ = sv / sw;
    } else if (offset_ < 0) {
      offset_ = 0;
      slope_ = smm > 0 ? smv / smm : 0.0;
    }
  }
  std::vector<double> refs;
  for (int i : order) refs.push_back(reference_[i]);
  const double at_median = slope_ * MedianInPlace(&refs) + offset_;
  floor_ = std::max(1e-30, 1e-3 * at_median);
}

Eigen::VectorXd PixelNoise::Prior() const {
  if (!initialised_) return Eigen::VectorXd::Zero(pixels_);
  return (slope_ * reference_.array() + offset_).matrix();
}

Eigen::VectorXd PixelNoise::Variance() const {
  if (!initialised_) return Eigen::VectorXd::Constant(pixels_, kInf);
  const double p = options_.prior_frames;
  Eigen::VectorXd var(pixels_);
  for (int i = 0; i < pixels_; ++i) {
    const double prior = slope_ * reference_[i] + offset_;
    const double n = count_[i];
    const double v = n + p > 0 ? (n * raw_[i] + p * prior) / (n + p) : prior;
    var[i] = std::isfinite(v) ? std::max(v, floor_) : kInf;
  }
  return var;
}

Eigen::VectorXd PixelNoise::DifferenceVariance() const {
  if (!initialised_) return Eigen::VectorXd::Constant(pixels_, kInf);
  return Variance() * (1.0 + 1.0 / reference_frames_);
}

Eigen::VectorXd PixelNoise::ReferenceVariance() const {
  if (!initialised_) return Eigen::VectorXd::Constant(pixels_, kInf);
  return Variance() / reference_frames_;
}

bool PixelNoise::UpdateEventFree(const Eigen::Ref<const Eigen::VectorXf>& y) {
  if (!initialised_ || y.size() != pixels_) return false;
  const double gain = RobustGain(y, reference_);
  const Eigen::VectorXd current = Variance();
  const double lambda = options_.forgetting, c2 = options_.clip_sigma * options_.clip_sigma;
  const double reference_share = 1.0 + 1.0 / reference_frames_;
  for (int i = 0; i < pixels_; ++i) {
    if (!std::isfinite(y[i]) || !std::isfinite(current[i])) continue;
    const double d = y[i] / gain - reference_[i];
    // Winsorised so that one event pixel the caller missed moves the estimate by a bounded amount.
    const double u = std::min(d * d / reference_share, c2 * current[i]) / clip_expectation_;
    const double n = lambda * count_[i];
    raw_[i] = (n * raw_[i] + u) / (n + 1.0);
    count_[i] = n + 1.0;
  }
  return true;
}

}  // namespace umbra
