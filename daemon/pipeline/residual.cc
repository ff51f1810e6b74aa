#include "daemon/pipeline/residual.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "daemon/pipeline/preprocess.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/solve.h"
#include "estimator/conventions.h"
#include "estimator/detector.h"
#include "estimator/pixel_noise.h"

namespace umbra {
namespace {

// One column of luminance from [rows x C] (C = 1 or 3).
Eigen::VectorXd LuminanceOf(const Eigen::MatrixXf& m) {
  if (m.cols() == 3) return (m * Rec709Weights()).cast<double>();
  return m.col(0).cast<double>();
}

}  // namespace

ResidualStage::ResidualStage(const Model& model, UnexplainedOptions options) : model_(&model), options_(options) {
  test_options_.region_level = options_.region_level;
  test_options_.min_region_pixels = options_.min_region_pixels;
  test_options_.max_regions = 8;
}

void ResidualStage::SetPixelVariance(const Eigen::VectorXd& dy_variance) {
  variance_ = dy_variance.size() == model_->kept_pixels() ? dy_variance : Eigen::VectorXd();
  scaled_ = tail_factor_.size() == variance_.size() ? Eigen::VectorXd(variance_.cwiseProduct(tail_factor_)) : variance_;
}

int ResidualStage::MeasureNoise(const ReferenceStage& reference) {
  if (!options_.enabled || variance_.size() == 0) return 0;
  const std::vector<Eigen::MatrixXf> loo = reference.LeaveOneOutFrames();
  if (loo.empty()) return 0;
  const int k_frames = static_cast<int>(loo.size());
  const Eigen::Index pixels = loo.front().rows();
  // Per pixel, the mean square of its differences over its variance: the
  // variance is a robust (MAD-based) scale, and heavy-tailed noise (Monte
  // Carlo light sampling on the object) has a mean square several times it.
  const Transport& t = model_->transport;
  const int w = t.image_width, h = t.image_height;
  std::vector<double> square(static_cast<size_t>(w * h), 0.0);
  std::vector<int> used(static_cast<size_t>(w * h), 0);
  double m2 = 0, m4 = 0;
  long count = 0;
  for (const Eigen::MatrixXf& dy : loo) {
    const Eigen::VectorXd lum = LuminanceOf(dy);
    for (Eigen::Index i = 0; i < pixels; ++i) {
      const int p = t.kept_pixels[static_cast<size_t>(i)];
      if (!(variance_[i] > 0) || !std::isfinite(lum[i]) || p < 0 || p >= w * h) continue;
      const double s = lum[i] * lum[i] / variance_[i];
      m2 += s;
      m4 += s * s;
      ++count;
      square[static_cast<size_t>(p)] += s;
      ++used[static_cast<size_t>(p)];
    }
  }
  // Its 3x3 mean (9 pixels x K differences), at least 1, scales each
  // pixel's variance for this test: where the noise is heavy the region level
  // rises with it.
  tail_factor_ = Eigen::VectorXd::Ones(pixels);
  for (Eigen::Index i = 0; i < pixels; ++i) {
    const int p = t.kept_pixels[static_cast<size_t>(i)];
    if (p < 0 || p >= w * h) continue;
    const int u = p % w, v = p / w;
    double sum = 0;
    int n = 0;
    for (int dv = -1; dv <= 1; ++dv)
      for (int du = -1; du <= 1; ++du) {
        const int uu = u + du, vv = v + dv;
        if (uu < 0 || vv < 0 || uu >= w || vv >= h) continue;
        sum += square[static_cast<size_t>(vv * w + uu)];
        n += used[static_cast<size_t>(vv * w + uu)];
      }
    if (n > 0) tail_factor_[i] = std::max(1.0, sum / n);
  }
  scaled_ = variance_.cwiseProduct(tail_factor_);
  if (count > 0 && m2 > 0) kurtosis_ = std::max(1.0, (m4 / count) / ((m2 / count) * (m2 / count)));
  return k_frames;
}

ResidualCheck ResidualStage::Test(const Eigen::MatrixXf& dy, const Eigen::MatrixXd& dx,
                                  const std::vector<std::uint8_t>& valid) const {
  ResidualCheck check;
  const Eigen::Index m = model_->kept_pixels();
  const Transport& t = model_->transport;
  if (!options_.enabled || scaled_.size() != m || dy.rows() != m || static_cast<Eigen::Index>(valid.size()) != m ||
      dx.rows() != model_->kept_texels() || dx.cols() != dy.cols())
    return check;
  // Unused pixels as NaN: TestResidual leaves them out.
  Eigen::VectorXd lum = LuminanceOf(dy);
  double chi2_dy = 0;
  for (Eigen::Index i = 0; i < m; ++i) {
    if (!valid[static_cast<size_t>(i)] || !(scaled_[i] > 0) || !std::isfinite(lum[i])) {
      lum[i] = std::numeric_limits<double>::quiet_NaN();
      continue;
    }
    chi2_dy += lum[i] * lum[i] / scaled_[i];
    ++check.pixels_used;
  }
  if (check.pixels_used == 0) return check;
  check.q_dy = chi2_dy / check.pixels_used;
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(m);
  const ResidualResult dy_regions =
      TestResidual(lum, zero, scaled_, static_cast<double>(m), t.kept_pixels, t.image_width, t.image_height,
                   test_options_);
  if (dy_regions.regions.empty()) return check;  // nothing local changed

  // r = dy - A dx, as luminance.
  const Eigen::Index channels = dx.cols();
  if (t.A.empty() || (t.A.size() != 1 && static_cast<Eigen::Index>(t.A.size()) != channels)) return check;
  Eigen::MatrixXf y_hat(m, channels);
  for (Eigen::Index c = 0; c < channels; ++c)
    y_hat.col(c).noalias() = t.A[t.A.size() == 1 ? 0 : static_cast<size_t>(c)] * dx.col(c).cast<float>();
  const Eigen::VectorXd lum_hat = LuminanceOf(y_hat);
  const ResidualResult r = TestResidual(lum, lum_hat, scaled_, static_cast<double>(m), t.kept_pixels,
                                        t.image_width, t.image_height, test_options_);
  check.tested = true;
  check.q_r = r.pixels_used > 0 ? r.chi2 / r.pixels_used : 0;
  // Each region: its strong pixels and how much of dy the map explains in its box.
  std::vector<int> index_of(static_cast<size_t>(t.image_width * t.image_height), -1);
  for (Eigen::Index i = 0; i < m; ++i) {
    const int p = t.kept_pixels[static_cast<size_t>(i)];
    if (p >= 0 && p < t.image_width * t.image_height && std::isfinite(lum[i])) index_of[static_cast<size_t>(p)] = static_cast<int>(i);
  }
  double best_chi2 = -1;
  for (const ResidualRegion& g : r.regions) {
    double chi2_r = 0, chi2_d = 0;
    int strong = 0, n = 0;
    for (int v = g.v_min; v <= g.v_max; ++v)
      for (int u = g.u_min; u <= g.u_max; ++u) {
        const int i = index_of[static_cast<size_t>(v * t.image_width + u)];
        if (i < 0) continue;
        const double rr = (lum[i] - lum_hat[i]) * (lum[i] - lum_hat[i]) / scaled_[i];
        chi2_r += rr;
        chi2_d += lum[i] * lum[i] / scaled_[i];
        strong += rr >= options_.region_level;
        ++n;
      }
    if (strong < options_.min_region_pixels || !(chi2_d > 0)) continue;
    const double explained = std::clamp(1.0 - chi2_r / chi2_d, 0.0, 1.0);
    const double score = (chi2_r - n) / std::sqrt(n * std::max(kurtosis_ - 1.0, 1e-6));
    if (explained >= options_.max_explained || score < options_.min_score) continue;
    check.regions.push_back(g);
    if (chi2_r > best_chi2) {
      best_chi2 = chi2_r;
      check.region_ratio = chi2_r / n;
      check.explained = explained;
      check.score = score;
    }
  }
  check.unexplained = !check.regions.empty();
  return check;
}

}  // namespace umbra
