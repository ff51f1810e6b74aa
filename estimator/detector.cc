#include "estimator/detector.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <tuple>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"
#include "estimator/options_check.h"

namespace umbra {
using internal::ThrowIfBad;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kDeg = 180.0 / kPi;

bool PositiveFinite(double v) { return std::isfinite(v) && v > 0; }

// median(chi2_k) / k: the median of a sample variance with k degrees of
// freedom relative to the true variance. Exact for k <= 4, Wilson-Hilferty
// ((1 - 2/(9k))^3, within 0.3%) above.
double ChiSquareMedianRatio(int k) {
  static constexpr double kExact[] = {0, 0.4549364231, 0.6931471806, 0.7886579, 0.8391735};
  if (k <= 0) return 1;
  if (k <= 4) return kExact[k];
  const double t = 1.0 - 2.0 / (9.0 * k);
  return t * t * t;
}

double Median(std::vector<double>* v) {
  if (v->empty()) return 0;
  const auto mid = v->begin() + static_cast<std::ptrdiff_t>(v->size() / 2);
  std::nth_element(v->begin(), mid, v->end());
  double m = *mid;
  if (v->size() % 2 == 0) m = 0.5 * (m + *std::max_element(v->begin(), mid));
  return m;
}

Eigen::Vector3d DirectionOf(double azimuth_deg, double elevation_deg) {
  const double az = azimuth_deg / kDeg, el = elevation_deg / kDeg;
  return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
}

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  // atan2 keeps precision for small and near-antipodal angles, where acos does not.
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

}  // namespace

// ----------------------------------------------------------------------------
// PixelNoiseModel

PixelNoiseModel::PixelNoiseModel(int pixels) : pixels_(pixels) {
  if (pixels < 0) throw std::invalid_argument(fmt::format("PixelNoiseModel: negative pixel count {}", pixels));
  Reset();
}

void PixelNoiseModel::Reset() {
  frames_ = 0;
  rejected_ = 0;
  count_.setZero(pixels_);
  mean_.setZero(pixels_);
  m2_.setZero(pixels_);
  fit_valid_ = false;
}

void PixelNoiseModel::Add(const Eigen::Ref<const Eigen::VectorXf>& y, const std::vector<std::uint8_t>& valid) {
  if (y.size() != pixels_ || (!valid.empty() && static_cast<int>(valid.size()) != pixels_)) {
    ++rejected_;
    return;
  }
  for (int i = 0; i < pixels_; ++i) {
    if (!valid.empty() && valid[i] == 0) continue;
    const double v = y[i];
    if (!std::isfinite(v)) continue;
    // Welford (1962): numerically stable running mean and M2.
    const int n = ++count_[i];
    const double delta = v - mean_[i];
    mean_[i] += delta / n;
    m2_[i] += delta * (v - mean_[i]);
  }
  ++frames_;
  fit_valid_ = false;
}

int PixelNoiseModel::frames() const { return frames_; }
int PixelNoiseModel::rejected_frames() const { return rejected_; }
int PixelNoiseModel::pixels() const { return pixels_; }
const Eigen::VectorXd& PixelNoiseModel::mean() const { return mean_; }
const Eigen::VectorXi& PixelNoiseModel::counts() const { return count_; }

void PixelNoiseModel::FitIfNeeded() const {
  if (fit_valid_) return;
  fit_valid_ = true;
  fitted_ = false;
  slope_ = offset_ = 0;
  if (frames_ < 2) return;

  struct Sample {
    double mean, variance;  // variance already divided by its median bias
  };
  std::vector<Sample> samples;
  samples.reserve(pixels_);
  for (int i = 0; i < pixels_; ++i) {
    if (count_[i] < 2) continue;
    const double var = m2_[i] / (count_[i] - 1);
    if (!std::isfinite(mean_[i]) || !std::isfinite(var) || var < 0) continue;
    samples.push_back({mean_[i], var / ChiSquareMedianRatio(count_[i] - 1)});
  }
  if (samples.empty()) return;
  fitted_ = true;
  std::sort(samples.begin(), samples.end(), [](const Sample& a, const Sample& b) { return a.mean < b.mean; });

  // Equal-count bins in mean; per bin, medians (robust to hot or flickering
  // pixels and to the long right tail of sample variances).
  const int n = static_cast<int>(samples.size());
  const int bins = std::clamp(n / 16, 1, 32);
  std::vector<double> bin_mean, bin_var, bin_count;
  std::vector<double> means, vars;
  for (int b = 0; b < bins; ++b) {
    const int lo = static_cast<int>(static_cast<long long>(n) * b / bins);
    const int hi = static_cast<int>(static_cast<long long>(n) * (b + 1) / bins);
    if (hi <= lo) continue;
    means.clear();
    vars.clear();
    for (int k = lo; k < hi; ++k) {
      means.push_back(samples[k].mean);
      vars.push_back(samples[k].variance);
    }
    bin_mean.push_back(Median(&means));
    bin_var.push_back(Median(&vars));
    bin_count.push_back(hi - lo);
  }
  std::vector<double> all_vars;
  all_vars.reserve(n);
  for (const Sample& s : samples) all_vars.push_back(s.variance);
  const double median_var = Median(&all_vars);

  // Weighted least squares of var = a m + b: the standard error of a median
  // of sample variances is proportional to var / sqrt(count).
  const double spread = bin_mean.back() - bin_mean.front();
  const double scale = std::max(std::abs(bin_mean.back()), std::abs(bin_mean.front()));
  if (bin_mean.size() < 2 || !(spread > 1e-6 * scale) || !(spread > 0)) {
    offset_ = std::max(0.0, median_var);
    return;
  }
  double s_w = 0, s_wm = 0, s_wmm = 0, s_wv = 0, s_wmv = 0;
  for (size_t j = 0; j < bin_mean.size(); ++j) {
    const double v = std::max(bin_var[j], 1e-12 * std::max(median_var, 1e-300));
    const double w = bin_count[j] / (v * v);
    const double m = bin_mean[j];
    s_w += w;
    s_wm += w * m;
    s_wmm += w * m * m;
    s_wv += w * bin_var[j];
    s_wmv += w * m * bin_var[j];
  }
  const double det = s_w * s_wmm - s_wm * s_wm;
  double a = det > 0 ? (s_w * s_wmv - s_wm * s_wv) / det : -1;
  double b = det > 0 ? (s_wmm * s_wv - s_wm * s_wmv) / det : -1;
  if (!std::isfinite(a) || !std::isfinite(b) || a < 0 || b < 0) {
    // The constrained optimum lies on an edge: try both, keep the better.
    const double a_only = s_wmm > 0 ? std::max(0.0, s_wmv / s_wmm) : 0;  // b = 0
    const double b_only = s_w > 0 ? std::max(0.0, s_wv / s_w) : 0;        // a = 0
    auto cost = [&](double aa, double bb) {
      double c = 0;
      for (size_t j = 0; j < bin_mean.size(); ++j) {
        const double v = std::max(bin_var[j], 1e-12 * std::max(median_var, 1e-300));
        const double r = aa * bin_mean[j] + bb - bin_var[j];
        c += bin_count[j] / (v * v) * r * r;
      }
      return c;
    };
    if (cost(a_only, 0) <= cost(0, b_only)) {
      a = a_only;
      b = 0;
    } else {
      a = 0;
      b = b_only;
    }
  }
  slope_ = std::isfinite(a) ? a : 0;
  offset_ = std::isfinite(b) ? b : 0;
}

bool PixelNoiseModel::fitted() const {
  FitIfNeeded();
  return fitted_;
}

double PixelNoiseModel::slope() const {
  FitIfNeeded();
  return slope_;
}

double PixelNoiseModel::offset() const {
  FitIfNeeded();
  return offset_;
}

Eigen::VectorXd PixelNoiseModel::Variance() const {
  FitIfNeeded();
  if (!fitted_) return Eigen::VectorXd::Constant(pixels_, kInf);
  std::vector<double> observed;
  for (int i = 0; i < pixels_; ++i)
    if (count_[i] > 0) observed.push_back(mean_[i]);
  const double median_mean = Median(&observed);
  const double floor = std::max(1e-30, 1e-3 * (slope_ * std::max(0.0, median_mean) + offset_));
  Eigen::VectorXd v(pixels_);
  for (int i = 0; i < pixels_; ++i) {
    const double m = count_[i] > 0 && std::isfinite(mean_[i]) ? std::max(0.0, mean_[i]) : 0.0;
    const double var = slope_ * m + offset_;
    v[i] = std::isfinite(var) ? std::max(var, floor) : kInf;
  }
  return v;
}

// ----------------------------------------------------------------------------
// TexelNoise

TexelNoise::TexelNoise(const Model& model, int channel)
    : TexelNoise(model, Eigen::SparseMatrix<double>(), channel) {}

TexelNoise::TexelNoise(const Model& model, const Eigen::SparseMatrix<double>& smoothing, int channel) {
  const Transport& t = model.transport;
  if (channel < 0 || channel >= static_cast<int>(t.A.size()) || channel >= static_cast<int>(model.systems.size()))
    throw std::invalid_argument(fmt::format("TexelNoise: the model has no channel {} ({} transport matrices, {} systems)",
                                            channel, t.A.size(), model.systems.size()));
  const Eigen::MatrixXf& A = t.A[channel];
  const Factor& factor = model.systems[channel].factor;
  const Eigen::Index n = A.cols(), m = A.rows();
  if (n != model.kept_texels() || m != model.kept_pixels() || factor.L.rows() != n || factor.L.cols() != n)
    throw std::invalid_argument(fmt::format(
        "TexelNoise: inconsistent model: A is {} x {}, {} kept pixels, {} kept texels, factor {} x {}", m, n,
        model.kept_pixels(), model.kept_texels(), factor.L.rows(), factor.L.cols()));

  const auto start = std::chrono::steady_clock::now();
  Bf16Matrix gain_squared = Bf16Matrix::Uninitialised(n, m);
  // G = B^-1 A^T, block by block of pixels (columns of G): the block's rows
  // of A, transposed, go through the two triangular solves in double.
  constexpr Eigen::Index kBlock = 256;
  const Eigen::Index blocks = (m + kBlock - 1) / kBlock;
  // S G block by block as row-major sparse times row-major dense: each of S's
  // entries adds a contiguous row of the block (a vectorised axpy), where the
  // column-major product scattered one entry at a time (2.3 s of the coarse
  // scale's 3.8 s at the demo size).
  const bool smooth = smoothing.rows() == n && smoothing.cols() == n;
  const Eigen::SparseMatrix<double, Eigen::RowMajor> smoothing_rows =
      smooth ? Eigen::SparseMatrix<double, Eigen::RowMajor>(smoothing) : Eigen::SparseMatrix<double, Eigen::RowMajor>();
  using RowMajorXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  tbb::parallel_for(tbb::blocked_range<Eigen::Index>(0, blocks), [&](const tbb::blocked_range<Eigen::Index>& range) {
    Eigen::MatrixXd rhs;
    RowMajorXd rhs_rows, smoothed;
    for (Eigen::Index b = range.begin(); b != range.end(); ++b) {
      const Eigen::Index p0 = b * kBlock;
      const Eigen::Index cols = std::min(kBlock, m - p0);
      rhs = A.middleRows(p0, cols).transpose().cast<double>();
      factor.SolveInPlace(&rhs);
      if (smooth) {
        rhs_rows = rhs;
        smoothed.noalias() = smoothing_rows * rhs_rows;
        gain_squared.SetColumns(p0, smoothed.array().square().cast<float>().matrix());
      } else {
        gain_squared.SetColumns(p0, rhs.array().square().cast<float>().matrix());
      }
    }
  });
  gain_squared_ = std::make_shared<const Bf16Matrix>(std::move(gain_squared));
  seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (auto logger = spdlog::get("estimator"))
    logger->info("texel noise: G∘G [{} texels x {} pixels] formed in {:.2f} s, {:.1f} MB", n, m, seconds_,
                 bytes() / 1048576.0);
}

Eigen::SparseMatrix<double> SphereSmoothing(const EnvGrid& grid, const std::vector<int>& kept_texels,
                                            double sigma_deg, double cut_sigmas) {
  return SphereSmoother(grid, kept_texels, sigma_deg, cut_sigmas).Matrix();
}

SphereSmoother::SphereSmoother(const EnvGrid& grid, const std::vector<int>& kept_texels, double sigma_deg,
                               double cut_sigmas)
    : width_(grid.width), height_(grid.height), identity_(!(sigma_deg > 0)), kept_(kept_texels) {
  const int n = static_cast<int>(kept_.size());
  kept_of_texel_.assign(static_cast<size_t>(width_) * height_, -1);
  std::vector<char> row_used(static_cast<size_t>(height_), 0);
  for (int k = 0; k < n; ++k) {
    const int t = kept_[static_cast<size_t>(k)];
    if (t < 0 || t >= width_ * height_) throw std::invalid_argument(fmt::format("SphereSmoother: kept texel {} is not on the {} x {} grid", t, height_, width_));
    kept_of_texel_[static_cast<size_t>(t)] = k;
    row_used[static_cast<size_t>(t / width_)] = 1;
  }
  for (int r = 0; r < height_; ++r)
    if (row_used[static_cast<size_t>(r)]) rows_.push_back(r);
  if (identity_) return;
  // The angle between texel centres (theta_1, phi) and (theta_2, phi + dphi):
  // cos a = sin t1 sin t2 cos(dphi) + cos t1 cos t2, dphi a whole number of
  // columns (the grid's columns are uniform in azimuth).
  const double sigma = sigma_deg * kPi / 180, cos_cut = std::cos(std::min(kPi, std::max(1.0, cut_sigmas) * sigma));
  auto centre_theta = [&](int row) { return 0.5 * (grid.ThetaEdge(row) + grid.ThetaEdge(row + 1)); };
  taps_.assign(static_cast<size_t>(height_), {});
  for (int r1 : rows_) {
    const double t1 = centre_theta(r1);
    for (int r2 : rows_) {
      const double t2 = centre_theta(r2), area = grid.SolidAngle(r2);
      for (int shift = 0; shift < width_; ++shift) {
        const double c = std::sin(t1) * std::sin(t2) * std::cos(2.0 * kPi * shift / width_) + std::cos(t1) * std::cos(t2);
        if (c < cos_cut) continue;
        const double a = std::acos(std::clamp(c, -1.0, 1.0));
        taps_[static_cast<size_t>(r1)].push_back({r2, shift, std::exp(-a * a / (2 * sigma * sigma)) * area});
      }
    }
  }
  // Each kept texel's total over the kept texels its taps reach.
  Eigen::VectorXd mask = Eigen::VectorXd::Ones(n);
  inv_total_ = Eigen::VectorXd::Ones(n);
  const Eigen::VectorXd total = Apply(mask);
  for (int k = 0; k < n; ++k) inv_total_[k] = total[k] > 0 ? 1.0 / total[k] : 0.0;
}

Eigen::VectorXd SphereSmoother::Apply(const Eigen::VectorXd& x) const {
  const int n = static_cast<int>(kept_.size());
  if (x.size() != n) return Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  if (identity_) return x;
  // The map on the grid, each row twice over so that a shifted row is one
  // contiguous segment.
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> full =
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>::Zero(height_, 2 * width_);
  for (int k = 0; k < n; ++k) {
    const int t = kept_[static_cast<size_t>(k)], r = t / width_, c = t % width_;
    full(r, c) = full(r, c + width_) = x[k];
  }
  Eigen::VectorXd out(n);
  Eigen::VectorXd row(width_);
  for (int r1 : rows_) {
    row.setZero();
    for (const Tap& tap : taps_[static_cast<size_t>(r1)]) row += tap.weight * full.row(tap.row).segment(tap.shift, width_).transpose();
    for (int c = 0; c < width_; ++c) {
      const int k = kept_of_texel_[static_cast<size_t>(r1 * width_ + c)];
      if (k >= 0) out[k] = row[c] * inv_total_[k];
    }
  }
  return out;
}

Eigen::SparseMatrix<double> SphereSmoother::Matrix() const {
  const int n = static_cast<int>(kept_.size());
  Eigen::SparseMatrix<double> s(n, n);
  std::vector<Eigen::Triplet<double>> entries;
  if (identity_) {
    for (int i = 0; i < n; ++i) entries.emplace_back(i, i, 1.0);
  } else {
    for (int i = 0; i < n; ++i) {
      const int t = kept_[static_cast<size_t>(i)], r1 = t / width_, c1 = t % width_;
      for (const Tap& tap : taps_[static_cast<size_t>(r1)]) {
        const int j = kept_of_texel_[static_cast<size_t>(tap.row * width_ + (c1 + tap.shift) % width_)];
        if (j >= 0) entries.emplace_back(i, j, tap.weight * inv_total_[i]);
      }
    }
  }
  s.setFromTriplets(entries.begin(), entries.end());
  return s;
}

std::size_t TexelNoise::bytes() const { return gain_squared_->bytes(); }

Eigen::VectorXd TexelNoise::Variance(const Eigen::VectorXd& pixel_variance) const {
  const Eigen::Index n = gain_squared_->rows(), m = gain_squared_->cols();
  if (pixel_variance.size() != m) return Eigen::VectorXd::Constant(n, kInf);
  // Bad pixels (non-finite or negative variance) reach every texel their
  // column of G touches; they are summed separately so that 0 * inf never
  // turns into NaN.
  Eigen::VectorXf clean(m), bad(m);
  double scale = 0;
  for (Eigen::Index i = 0; i < m; ++i)
    if (std::isfinite(pixel_variance[i]) && pixel_variance[i] >= 0) scale = std::max(scale, pixel_variance[i]);
  if (!(scale > 0)) scale = 1;
  bool any_bad = false;
  for (Eigen::Index i = 0; i < m; ++i) {
    const double v = pixel_variance[i];
    const bool ok = std::isfinite(v) && v >= 0;
    // Normalised by the largest variance so the float product neither
    // underflows nor overflows whatever the image unit.
    clean[i] = ok ? static_cast<float>(v / scale) : 0.0f;
    bad[i] = ok ? 0.0f : 1.0f;
    any_bad |= !ok;
  }
  const Eigen::VectorXf sum_f = gain_squared_->Multiply(clean);
  Eigen::VectorXd out = sum_f.cast<double>() * scale;
  Eigen::VectorXf reach;
  if (any_bad) reach = gain_squared_->Multiply(bad);
  for (Eigen::Index k = 0; k < n; ++k) {
    if (any_bad && !(reach[k] == 0)) out[k] = kInf;  // also catches NaN in G
    if (!std::isfinite(out[k]) || out[k] < 0) out[k] = kInf;
  }
  return out;
}

// ----------------------------------------------------------------------------
// TemporalFilter

std::vector<std::string> FilterOptions::Check() const {
  std::vector<std::string> errors;
  if (kind != Kind::kNone && kind != Kind::kMean && kind != Kind::kKalman) errors.push_back("unknown filter kind");
  if (kind == Kind::kMean && window < 1) errors.push_back(fmt::format("window must be >= 1 (is {})", window));
  if (kind == Kind::kMean && window > 100000)
    errors.push_back(fmt::format("window must be <= 100000 (is {})", window));
  if (kind == Kind::kKalman && !(std::isfinite(process_noise) && process_noise > 0))
    errors.push_back(fmt::format("process_noise must be a positive number (is {})", process_noise));
  return errors;
}

TemporalFilter::TemporalFilter(FilterOptions options) : options_(options) {
  ThrowIfBad("TemporalFilter options", options_.Check());
  Reset();
}

void TemporalFilter::Reset() {
  frames_ = 0;
  mean_.resize(0);
  output_variance_.resize(0);
  common_.resize(0);
  posterior_.resize(0);
  last_r_.resize(0);
  ring_value_.clear();
  ring_variance_.clear();
  ring_weight_.clear();
  ring_next_ = ring_size_ = 0;
}

void TemporalFilter::Update(const Eigen::VectorXd& dx, const Eigen::VectorXd& var_frame,
                            const Eigen::VectorXd& var_common) {
  const Eigen::Index n = dx.size();
  if (var_frame.size() != n || (var_common.size() != 0 && var_common.size() != n)) {
    ++dropped_;
    return;
  }
  if (n != mean_.size() || frames_ == 0) {
    Reset();
    mean_.setZero(n);
    output_variance_.setConstant(n, kInf);
    common_.setZero(n);
    posterior_.setConstant(n, kInf);
    last_r_.setZero(n);
  }
  ++frames_;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double c = var_common.size() == 0 ? 0.0 : var_common[k];
    common_[k] = std::isfinite(c) && c >= 0 ? c : kInf;
  }

  switch (options_.kind) {
    case FilterOptions::Kind::kNone:
      for (Eigen::Index k = 0; k < n; ++k) {
        const bool ok = std::isfinite(dx[k]) && PositiveFinite(var_frame[k]);
        mean_[k] = ok ? dx[k] : 0.0;
        output_variance_[k] = ok ? var_frame[k] : kInf;
      }
      break;

    case FilterOptions::Kind::kMean: {
      const int window = options_.window;
      if (static_cast<int>(ring_value_.size()) != window) {
        ring_value_.assign(window, Eigen::VectorXd::Zero(n));
        ring_variance_.assign(window, Eigen::VectorXd::Zero(n));
        ring_weight_.assign(window, Eigen::VectorXd::Zero(n));
      }
      Eigen::VectorXd& value = ring_value_[ring_next_];
      Eigen::VectorXd& variance = ring_variance_[ring_next_];
      Eigen::VectorXd& weight = ring_weight_[ring_next_];
      for (Eigen::Index k = 0; k < n; ++k) {
        const bool ok = std::isfinite(dx[k]) && PositiveFinite(var_frame[k]);
        value[k] = ok ? dx[k] : 0.0;
        variance[k] = ok ? var_frame[k] : 0.0;
        weight[k] = ok ? 1.0 : 0.0;
      }
      ring_next_ = (ring_next_ + 1) % window;
      ring_size_ = std::min(ring_size_ + 1, window);
      // Recomputed from the window each frame (window * texels additions):
      // no running sum drifts.
      Eigen::VectorXd sum = Eigen::VectorXd::Zero(n), sum_var = Eigen::VectorXd::Zero(n),
                      count = Eigen::VectorXd::Zero(n);
      for (int j = 0; j < ring_size_; ++j) {
        sum += ring_value_[j];
        sum_var += ring_variance_[j];
        count += ring_weight_[j];
      }
      for (Eigen::Index k = 0; k < n; ++k) {
        if (count[k] > 0) {
          mean_[k] = sum[k] / count[k];
          output_variance_[k] = sum_var[k] / (count[k] * count[k]);
        } else {
          mean_[k] = 0;
          output_variance_[k] = kInf;
        }
      }
      break;
    }

    case FilterOptions::Kind::kKalman: {
      const double f = options_.process_noise;
      for (Eigen::Index k = 0; k < n; ++k) {
        const double y = dx[k], r = var_frame[k];
        const bool ok = std::isfinite(y) && PositiveFinite(r);
        const bool initialised = std::isfinite(posterior_[k]);
        if (!ok) {
          if (initialised) posterior_[k] += f * last_r_[k];  // predict only
          continue;
        }
        last_r_[k] = r;
        if (!initialised) {
          mean_[k] = y;
          posterior_[k] = r;
          output_variance_[k] = r;
          continue;
        }
        // Random-walk Kalman filter: predict P += q, gain K = P / (P + R).
        const double p = posterior_[k] + f * r;
        const double gain = p / (p + r);
        mean_[k] += gain * (y - mean_[k]);
        posterior_[k] = (1.0 - gain) * p;
        // Actual variance of the (linear) estimate under independent noise.
        output_variance_[k] = (1.0 - gain) * (1.0 - gain) * output_variance_[k] + gain * gain * r;
        if (!std::isfinite(mean_[k])) {  // only through overflow of huge inputs
          mean_[k] = 0;
          output_variance_[k] = kInf;
          posterior_[k] = kInf;
        }
      }
      break;
    }
  }
}

const Eigen::VectorXd& TemporalFilter::mean() const { return mean_; }

Eigen::VectorXd TemporalFilter::variance() const {
  Eigen::VectorXd v = output_variance_ + common_;
  for (Eigen::Index k = 0; k < v.size(); ++k)
    if (!std::isfinite(v[k]) || v[k] < 0) v[k] = kInf;
  return v;
}

double TemporalFilter::steady_state_gain() const {
  switch (options_.kind) {
    case FilterOptions::Kind::kNone: return 1.0;
    case FilterOptions::Kind::kMean: return 1.0 / options_.window;
    case FilterOptions::Kind::kKalman: {
      // Steady state of P- = K R + f R with K = P- / (P- + R): for p = P- / R,
      // p^2 = f p + f.
      const double f = options_.process_noise;
      const double p = 0.5 * (f + std::sqrt(f * f + 4.0 * f));
      return p / (1.0 + p);
    }
  }
  return 1.0;
}

double TemporalFilter::latency_frames() const {
  switch (options_.kind) {
    case FilterOptions::Kind::kNone: return 0.0;
    case FilterOptions::Kind::kMean: return 0.5 * (options_.window - 1);
    case FilterOptions::Kind::kKalman: {
      // Mean delay of the impulse response K (1 - K)^j.
      const double gain = steady_state_gain();
      return (1.0 - gain) / gain;
    }
  }
  return 0.0;
}

// ----------------------------------------------------------------------------
// Detection

std::vector<std::string> DetectionOptions::Check() const {
  std::vector<std::string> errors;
  if (!(false_alarm > 0 && false_alarm < 1))
    errors.push_back(fmt::format("false_alarm must be in (0, 1) (is {})", false_alarm));
  if (min_texels < 1) errors.push_back(fmt::format("min_texels must be >= 1 (is {})", min_texels));
  return errors;
}

double DetectionThreshold(int kept_texels, double false_alarm) {
  if (!(false_alarm > 0)) return kInf;  // also NaN
  if (false_alarm >= 1) return 0.0;
  const double p = false_alarm / std::max(1, kept_texels);  // per texel, two-sided
  // Solve erfc(t / sqrt 2) = p by bisection: erfc is monotonic and accurate
  // far into the tail, and 200 halvings reach double precision on [0, 40].
  double lo = 0, hi = 40;
  if (std::erfc(hi / std::sqrt(2.0)) >= p) return hi;
  for (int i = 0; i < 200 && hi - lo > 1e-15 * hi; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (std::erfc(mid / std::sqrt(2.0)) > p)
      lo = mid;
    else
      hi = mid;
  }
  return 0.5 * (lo + hi);
}

Eigen::VectorXd ZScores(const Eigen::VectorXd& value, const Eigen::VectorXd& variance) {
  Eigen::VectorXd z = Eigen::VectorXd::Zero(value.size());
  if (variance.size() != value.size()) return z;
  for (Eigen::Index k = 0; k < value.size(); ++k) {
    if (!std::isfinite(value[k]) || !PositiveFinite(variance[k])) continue;
    const double zk = value[k] / std::sqrt(variance[k]);
    z[k] = std::isfinite(zk) ? zk : (zk > 0 ? std::numeric_limits<double>::max() : -std::numeric_limits<double>::max());
  }
  return z;
}

std::vector<Blob> DetectBlobs(const EnvGrid& grid, const std::vector<int>& kept_texels,
                              const Eigen::VectorXd& value, const Eigen::VectorXd& variance,
                              const DetectionOptions& options) {
  std::vector<Blob> blobs;
  const auto kept = static_cast<Eigen::Index>(kept_texels.size());
  if (value.size() != kept || variance.size() != kept || grid.height <= 0 || grid.width <= 0) return blobs;
  const double threshold = DetectionThreshold(static_cast<int>(kept), options.false_alarm);
  if (!std::isfinite(threshold)) return blobs;
  const Eigen::VectorXd z = ZScores(value, variance);

  // Per env texel: z and sign of the significant kept texels (0 elsewhere).
  const int size = grid.size();
  std::vector<double> z_texel(size, 0.0);
  std::vector<int> sign(size, 0);
  for (Eigen::Index k = 0; k < kept; ++k) {
    const int t = kept_texels[k];
    if (t < 0 || t >= size) continue;
    if (std::abs(z[k]) >= threshold && z[k] != 0) {
      z_texel[t] = z[k];
      sign[t] = z[k] > 0 ? 1 : -1;
    }
  }

  const int h = grid.height, w = grid.width;
  auto wrap = [w](int c) { return ((c % w) + w) % w; };
  std::vector<int> neighbours;
  auto neighbours_of = [&](int t) {
    neighbours.clear();
    const int r = t / w, c = t % w;
    for (int dr = -1; dr <= 1; ++dr)
      for (int dc = -1; dc <= 1; ++dc) {
        if (dr == 0 && dc == 0) continue;
        if (!options.eight_connected && dr != 0 && dc != 0) continue;
        const int rr = r + dr;
        if (rr < 0 || rr >= h) continue;
        neighbours.push_back(grid.Index(rr, wrap(c + dc)));
      }
    // Across the pole: the first (last) row's texels meet those half a turn
    // away in the same row.
    if (r == 0 || r == h - 1) {
      const int opposite = c + w / 2;
      neighbours.push_back(grid.Index(r, wrap(opposite)));
      if (options.eight_connected) {
        neighbours.push_back(grid.Index(r, wrap(opposite - 1)));
        neighbours.push_back(grid.Index(r, wrap(opposite + 1)));
      }
    }
  };

  const int min_texels = std::max(1, options.min_texels);
  const double texel_size_deg = 180.0 / h;
  std::vector<char> visited(size, 0);
  std::vector<int> stack, members;
  for (int seed = 0; seed < size; ++seed) {
    if (sign[seed] == 0 || visited[seed]) continue;
    const int s = sign[seed];
    members.clear();
    stack.assign(1, seed);
    visited[seed] = 1;
    while (!stack.empty()) {
      const int t = stack.back();
      stack.pop_back();
      members.push_back(t);
      neighbours_of(t);
      for (int u : neighbours)
        if (!visited[u] && sign[u] == s) {
          visited[u] = 1;
          stack.push_back(u);
        }
    }
    if (static_cast<int>(members.size()) < min_texels) continue;

    Blob blob;
    blob.sign = s;
    blob.texels = static_cast<int>(members.size());
    Eigen::Vector3d weighted = Eigen::Vector3d::Zero();
    for (int t : members) {
      const int r = t / w, c = t % w;
      const double a = std::abs(z_texel[t]);
      const double omega = grid.SolidAngle(r);
      blob.sum_z += z_texel[t];
      blob.solid_angle_sr += omega;
      weighted += (a * omega) * grid.CenterDirection(r, c);
      if (a > blob.score) {
        blob.score = a;
        blob.peak_texel = t;
      }
    }
    // A blob spread evenly around a whole ring (or a pole cap) has a
    // centroid of nearly zero length: fall back to its peak's direction.
    const Eigen::Vector3d peak_dir = grid.CenterDirection(blob.peak_texel / w, blob.peak_texel % w);
    Eigen::Vector3d centroid = peak_dir;
    const double norm = weighted.norm();
    if (std::isfinite(norm) && norm > 1e-9 * blob.score * blob.solid_angle_sr) centroid = weighted / norm;
    double theta, phi;
    DirectionToAngles(centroid, &theta, &phi);
    blob.azimuth_deg = phi * kDeg;
    if (blob.azimuth_deg >= 360.0) blob.azimuth_deg = 0.0;
    blob.elevation_deg = 90.0 - theta * kDeg;
    double max_angle = 0;
    for (int t : members) max_angle = std::max(max_angle, AngleBetween(centroid, grid.CenterDirection(t / w, t % w)));
    blob.extent_deg = std::max(2.0 * max_angle * kDeg, texel_size_deg);
    blobs.push_back(blob);
  }
  std::stable_sort(blobs.begin(), blobs.end(), [](const Blob& a, const Blob& b) { return a.score > b.score; });
  return blobs;
}

// ----------------------------------------------------------------------------
// Tracking

double AngularDistanceDeg(double az1, double el1, double az2, double el2) {
  if (!std::isfinite(az1) || !std::isfinite(el1) || !std::isfinite(az2) || !std::isfinite(el2)) return kInf;
  return AngleBetween(DirectionOf(az1, el1), DirectionOf(az2, el2)) * kDeg;
}

}  // namespace umbra
