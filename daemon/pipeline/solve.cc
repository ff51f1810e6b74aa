#include "daemon/pipeline/solve.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/pipeline/preprocess.h"
#include "estimator/neighbourhood.h"
#include "estimator/robust.h"

namespace umbra {
namespace {
double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}
}  // namespace

SolveStage::SolveStage(Model* model, std::string camera_name, RobustMode robust, double robust_sigma)
    : model_(model), camera_name_(std::move(camera_name)), robust_(robust), robust_sigma_(robust_sigma) {
  if (robust_ != RobustMode::kClip) return;
  // Each kept pixel's kept 3x3 neighbours, once: the clip's per-frame cost is then a compare per pixel.
  const Transport& t = model_->transport;
  const int m = model_->kept_pixels(), w = t.image_width, h = t.image_height;
  std::vector<int> index_of(static_cast<size_t>(std::max(0, w * h)), -1);
  for (int i = 0; i < m; ++i)
    if (t.kept_pixels[i] >= 0 && t.kept_pixels[i] < w * h) index_of[t.kept_pixels[i]] = i;
  neighbours_.assign(static_cast<size_t>(m) * 8, -1);
  for (int i = 0; i < m; ++i) {
    const int u = t.kept_pixels[i] % std::max(1, w), v = t.kept_pixels[i] / std::max(1, w);
    int k = 0;
    for (int dv = -1; dv <= 1; ++dv)
      for (int du = -1; du <= 1; ++du) {
        if (du == 0 && dv == 0) continue;
        const int uu = u + du, vv = v + dv;
        if (uu >= 0 && uu < w && vv >= 0 && vv < h) neighbours_[static_cast<size_t>(i) * 8 + k] = index_of[vv * w + uu];
        ++k;
      }
  }
}

void SolveStage::SetPixelVariance(const Eigen::VectorXd& dy_variance) {
  // (no new version: the clip it changes shows in the right-hand side's bits)
  if (dy_variance.size() != model_->kept_pixels()) {
    sigma_.resize(0);
    return;
  }
  sigma_ = dy_variance.cwiseMax(0.0).cwiseSqrt().cast<float>();
}

void SolveStage::Clip(Eigen::MatrixXf* dy, const std::vector<std::uint8_t>& valid, int* clipped) const {
  const Eigen::Index m = dy->rows();
  if (sigma_.size() != m || static_cast<Eigen::Index>(neighbours_.size()) != 8 * m) return;
  const float c = static_cast<float>(robust_sigma_);
  const Eigen::MatrixXf original = *dy;  // the medians see the unclipped neighbours
  float window[9];
  for (Eigen::Index i = 0; i < m; ++i) {
    const float limit = c * sigma_[i];
    if (!(limit > 0) || !valid[i]) continue;
    for (Eigen::Index ch = 0; ch < dy->cols(); ++ch) {
      const float value = original(i, ch);
      if (std::abs(value) <= limit) continue;  // the common case: within the noise
      int n = 0;
      window[n++] = value;
      for (int k = 0; k < 8; ++k) {
        const int j = neighbours_[static_cast<size_t>(i) * 8 + k];
        if (j >= 0 && valid[j] && std::isfinite(original(j, ch))) window[n++] = original(j, ch);
      }
      std::nth_element(window, window + n / 2, window + n);
      const float centre = window[n / 2];
      const float kept = std::clamp(value, centre - limit, centre + limit);
      if (kept != value) {
        (*dy)(i, ch) = kept;
        ++*clipped;
      }
    }
  }
}

bool SolveStage::SolveIrls(const Eigen::MatrixXf& dy, const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* dx,
                           int* downweighted, std::string* failure) const {
  const Eigen::Index m = dy.rows(), channels = dy.cols();
  const int transport_channels = model_->transport.channels;
  RobustOptions options;
  options.huber_k = robust_sigma_;
  const Eigen::VectorXd variance = sigma_.cast<double>().cwiseAbs2();
  dx->resize(model_->kept_texels(), channels);
  for (Eigen::Index ch = 0; ch < channels; ++ch) {
    // One channel's solve: alone with a grey transport (its factor serves every
    // frame channel); with an RGB one, the other channels zero.
    const PixelSolve solve = [&](const Eigen::VectorXd& d) {
      Eigen::MatrixXf rhs = Eigen::MatrixXf::Zero(m, transport_channels == 1 ? 1 : channels);
      rhs.col(transport_channels == 1 ? 0 : ch) = d.cast<float>();
      Eigen::MatrixXd out;
      const SolveStatus status = SolveDifferential(*model_, rhs, valid, &out);
      if (!status.ok()) {
        *failure = status.message;
        return Eigen::VectorXd(Eigen::VectorXd::Zero(model_->kept_texels()));
      }
      return Eigen::VectorXd(out.col(transport_channels == 1 ? 0 : ch));
    };
    const int system = transport_channels == 1 ? 0 : static_cast<int>(ch);
    const ForwardModel forward = [&](const Eigen::VectorXd& x) {
      Eigen::VectorXd y = model_->float_transport_released
                              ? Eigen::VectorXd(TransportTimes(*model_, system, x.cast<float>()).cast<double>())
                              : Eigen::VectorXd(model_->transport.A[static_cast<size_t>(system)].cast<double>() * x);
      for (Eigen::Index i = 0; i < m; ++i)
        if (!valid[i]) y[i] = 0;  // an excluded pixel has no residual
      return y;
    };
    Eigen::VectorXd d = dy.col(ch).cast<double>(), x;
    const RobustReport report = RobustSolve(d, variance.size() == m ? variance : Eigen::VectorXd::Zero(m), solve,
                                            forward, options, &x);
    if (!failure->empty()) return false;
    *downweighted += report.downweighted_pixels;
    dx->col(ch) = x;
  }
  return true;
}

// The systems are changed in place, B -= A_bad^T A_bad and back, each
// refactored: the model holds one B and one factor per channel at any time
// (no copy of the unreduced ones: 19 MB for the demo), and a Restore costs a
// refactor (about 0.1 s at N = 1088) at a reference rebuild. B after a Fold and
// its Restore equals the original to rounding (about 1e-16 relative).
void SolveStage::Refold(const std::vector<int>& rows, double sign, const std::string& what) {
  auto apply = [&](size_t c, double to_add) {
    ChannelSystem& sys = model_->systems[c];
    const Eigen::MatrixXd a = TransportRows(*model_, static_cast<int>(c), rows);
    sys.B.noalias() += to_add * (a.transpose() * a);
    sys.b_norm = sys.B.norm();
    sys.factor = Factor();  // (the old factor is not kept beside the new one)
    sys.factor = FactorSpd(sys.B, what);
  };
  for (size_t c = 0; c < model_->systems.size(); ++c) {
    try {
      apply(c, sign);
    } catch (const std::exception&) {
      // Channels 0..c back as they were (each was factored so before), then the error.
      for (size_t k = 0; k <= c; ++k) apply(k, -sign);
      throw;
    }
  }
}

void SolveStage::Restore() {
  ++version_;
  if (folded_rows_.empty()) return;
  const std::vector<int> rows = std::move(folded_rows_);
  folded_rows_.clear();
  folded_.clear();
  // B with its pixels back is the model's as loaded (to rounding), SPD as it was.
  Refold(rows, +1.0, fmt::format("camera '{}' with its {} reference-excluded pixels back", camera_name_, rows.size()));
}

void SolveStage::Fold(const std::vector<std::uint8_t>& ref_valid) {
  Restore();  // (a new version)
  std::vector<int> bad;
  for (size_t i = 0; i < ref_valid.size(); ++i)
    if (!ref_valid[i]) bad.push_back(static_cast<int>(i));
  if (bad.empty()) return;
  const auto start = std::chrono::steady_clock::now();
  try {
    Refold(bad, -1.0, fmt::format("camera '{}' without {} reference-excluded pixels", camera_name_, bad.size()));
  } catch (const std::exception& e) {
    // Keep the full model: those pixels then go through the per-frame update.
    DaemonLogger()->warn("camera '{}': cannot remove the reference's {} unusable pixels from the model ({}); they are "
                         "excluded frame by frame instead",
                         camera_name_, bad.size(), e.what());
    return;
  }
  folded_rows_ = bad;
  folded_.assign(ref_valid.size(), 0);
  for (int i : bad) folded_[i] = 1;
  DaemonLogger()->info("camera '{}': {} model pixels unusable in the reference (saturated or invalid) removed from "
                       "the model in {:.0f} ms",
                       camera_name_, bad.size(), Ms(start));
}

std::vector<Eigen::MatrixXf> SolveStage::CalibrateClip(std::vector<Eigen::MatrixXf> differences,
                                                       const std::vector<std::uint8_t>& valid) {
  clip_bias_.resize(0);
  const Eigen::Index m = model_->kept_pixels();
  Eigen::VectorXd removed = Eigen::VectorXd::Zero(m);
  std::vector<int> count(static_cast<size_t>(m), 0);
  for (Eigen::MatrixXf& dy : differences) {
    if (dy.rows() != m || valid.size() != static_cast<size_t>(m)) continue;
    std::vector<std::uint8_t> usable = valid;
    int clipped = 0;
    const Eigen::MatrixXf raw = dy;
    dy = RightHandSide(raw, Eigen::MatrixXf::Zero(raw.rows(), raw.cols()), 0.0f, &usable, &clipped);
    for (Eigen::Index i = 0; i < m; ++i) {
      if (!usable[static_cast<size_t>(i)]) {
        dy.row(i).setConstant(std::numeric_limits<float>::quiet_NaN());
      } else if (!folded_.empty() && folded_[static_cast<size_t>(i)]) {
        continue;
      } else if (raw.row(i).allFinite()) {
        removed[i] += static_cast<double>((raw.row(i) - dy.row(i)).mean());
        ++count[static_cast<size_t>(i)];
      }
    }
  }
  if (robust_ != RobustMode::kClip || differences.empty()) return differences;
  const Transport& t = model_->transport;
  const int w = t.image_width, h = t.image_height;
  std::vector<double> sum(static_cast<size_t>(std::max(0, w * h)), 0.0), n(sum.size(), 0.0);
  for (Eigen::Index i = 0; i < m; ++i) {
    const int p = t.kept_pixels[static_cast<size_t>(i)];
    if (p < 0 || p >= w * h) continue;
    sum[static_cast<size_t>(p)] = removed[i];
    n[static_cast<size_t>(p)] = count[static_cast<size_t>(i)];
  }
  std::vector<double> sum3, n3;
  BoxSum3x3(sum, n, w, h, &sum3, &n3);
  Eigen::VectorXf bias = Eigen::VectorXf::Zero(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    const int p = t.kept_pixels[static_cast<size_t>(i)];
    if (p < 0 || p >= w * h || (!folded_.empty() && folded_[static_cast<size_t>(i)])) continue;
    const double c = n3[static_cast<size_t>(p)];
    // What the clip removed is > 0 for bright outliers: the offset is its negative.
    bias[i] = c > 0 ? static_cast<float>(-sum3[static_cast<size_t>(p)] / c) : 0.0f;
  }
  for (Eigen::MatrixXf& dy : differences)
    if (dy.rows() == m) dy.colwise() -= bias;
  clip_bias_ = std::move(bias);
  return differences;
}

Eigen::MatrixXf SolveStage::RightHandSide(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                                          std::vector<std::uint8_t>* valid, int* clipped) const {
  Eigen::MatrixXf dy = y - gain * reference;
  for (size_t i = 0; i < folded_.size(); ++i)
    if (folded_[i]) {  // out of the model: contributes nothing, needs no per-frame exclusion
      dy.row(static_cast<Eigen::Index>(i)).setZero();
      (*valid)[i] = 1;
    }
  if (robust_ == RobustMode::kClip) {
    Clip(&dy, *valid, clipped);
    if (clip_bias_.size() == dy.rows()) dy.colwise() -= clip_bias_;  // (0 at folded pixels: they stay 0)
  }
  return dy;
}

bool SolveStage::SolveLinear(const Eigen::MatrixXf& y, std::vector<std::uint8_t> valid, Eigen::MatrixXd* dx) const {
  Eigen::MatrixXf rhs = y;
  for (size_t i = 0; i < folded_.size(); ++i)
    if (folded_[i]) {
      rhs.row(static_cast<Eigen::Index>(i)).setZero();
      valid[i] = 1;
    }
  return SolveDifferential(*model_, rhs, valid, dx).ok() && dx->allFinite();
}

SolveOutcome SolveStage::Solve(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                               std::vector<std::uint8_t>* valid, const BatchedSolve* batched) const {
  SolveOutcome out;
  const auto start = std::chrono::steady_clock::now();
  Eigen::MatrixXf dy = RightHandSide(y, reference, gain, valid, &out.clipped_pixels);
  Eigen::MatrixXd dx;
  SolveStatus status;
  // The batch's map, if it was solved for exactly this right-hand side with
  // the model as it is now (irls reweights from the residual: never batched).
  const bool use_batch = batched && robust_ != RobustMode::kIrls && batched->version == version_ && dy.cols() == 1 &&
                         batched->dy.size() == dy.rows() && batched->dx.size() == model_->kept_texels() &&
                         std::all_of(valid->begin(), valid->end(), [](std::uint8_t v) { return v != 0; }) &&
                         std::memcmp(batched->dy.data(), dy.data(), sizeof(float) * static_cast<size_t>(dy.rows())) == 0;
  if (use_batch) {
    dx = batched->dx;
  } else {
    status = SolveDifferential(*model_, dy, *valid, &dx);
    if (status.ok() && robust_ == RobustMode::kIrls && sigma_.size() == dy.rows()) {
      std::string failure;
      if (!SolveIrls(dy, *valid, &dx, &out.clipped_pixels, &failure)) {
        out.failure = failure;
        return out;
      }
    }
  }
  out.solve_ms = Ms(start);
  out.batched = use_batch;
  out.excluded_pixels = status.excluded_pixels;
  if (!status.ok() || !dx.allFinite()) {
    out.failure = status.ok() ? "non-finite map" : status.message;
    return out;
  }
  out.ok = true;
  out.luminance = dx.cols() == 3 ? Eigen::VectorXd(dx * Rec709Weights().cast<double>()) : Eigen::VectorXd(dx.col(0));
  out.dx = std::move(dx);
  out.dy = std::move(dy);
  return out;
}

}  // namespace umbra
