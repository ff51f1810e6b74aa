#include "daemon/pipeline/residual.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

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
  const Transport& t = model_->transport;
  TailFactors tails = MeasureTailFactors(loo, t.kept_pixels, t.image_width, t.image_height, variance_);
  tail_factor_ = std::move(tails.factor);
  scaled_ = variance_.cwiseProduct(tail_factor_);
  kurtosis_ = tails.kurtosis;
  return tails.differences;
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
    y_hat.col(c) = TransportTimes(*model_, t.A.size() == 1 ? 0 : static_cast<int>(c), dx.col(c).cast<float>());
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
