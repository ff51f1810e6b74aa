#include "estimator/albedo.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include <Eigen/Eigenvalues>
#include <spdlog/fmt/fmt.h>

namespace umbra {
namespace {

bool Valid(const AlbedoFrame& f, int pixel) {
  if (!f.valid.empty() && !f.valid[static_cast<size_t>(pixel)]) return false;
  return f.y.row(pixel).allFinite();
}

void CheckFrames(const Model& white, const std::vector<AlbedoFrame>& frames) {
  if (frames.size() < 2)
    throw std::invalid_argument(fmt::format(
        "albedo needs at least 2 frames under different lightings, got {}: one frame cannot tell the albedo "
        "from the shading",
        frames.size()));
  if (white.transport.channels != 1 || white.systems.size() != 1)
    throw std::invalid_argument(fmt::format(
        "albedo needs a one-channel (grey or mono) model built with white albedo; this one has {} transport "
        "channels",
        white.transport.channels));
  const Eigen::Index pixels = white.kept_pixels();
  for (size_t k = 0; k < frames.size(); ++k) {
    const AlbedoFrame& f = frames[k];
    if (f.y.rows() != pixels || f.y.cols() < 1)
      throw std::invalid_argument(fmt::format("frame {}: expected {} kept pixels x >= 1 channels, got {} x {}", k,
                                              pixels, f.y.rows(), f.y.cols()));
    if (f.y.cols() != frames[0].y.cols())
      throw std::invalid_argument(
          fmt::format("frame {} has {} channels but frame 0 has {}", k, f.y.cols(), frames[0].y.cols()));
    if (!f.valid.empty() && static_cast<Eigen::Index>(f.valid.size()) != pixels)
      throw std::invalid_argument(fmt::format("frame {}: valid has {} entries for {} kept pixels", k, f.valid.size(),
                                              pixels));
  }
}

// Per-frame absolute estimates with `model` (the current diag(rho) A).
// Pixels not `fitted` (if given) are excluded too: their albedo is only the
// mean, and a row with a wrong factor would bias the env map.
void SolveEnvs(const Model& model, const std::vector<AlbedoFrame>& frames, const std::vector<std::uint8_t>& fitted,
               const NonNegativeOptions& solver, std::vector<Eigen::MatrixXd>* env,
               std::vector<NonNegativeReport>* reports, const std::function<bool()>& should_stop) {
  env->assign(frames.size(), Eigen::MatrixXd());
  reports->assign(frames.size(), NonNegativeReport());
  for (size_t k = 0; k < frames.size(); ++k) {
    std::vector<std::uint8_t> valid = frames[k].valid;
    if (!fitted.empty()) {
      if (valid.empty()) valid.assign(fitted.size(), 1);
      for (size_t i = 0; i < valid.size(); ++i) valid[i] = valid[i] && fitted[i];
    }
    if (should_stop && should_stop()) throw AlbedoCancelled();
    const SolveStatus status = EstimateNonNegative(model, frames[k].y, valid, solver, &(*env)[k], &(*reports)[k]);
    if (!status.ok()) throw NumericalError(fmt::format("albedo: env solve of frame {} failed: {}", k, status.message));
  }
}

struct Scaled {
  Eigen::VectorXd albedo;
  double scale = 1;
  double mean = 0;
};

// Scales the fitted raw albedo so that its mean over the reference pixels
// (the patch, else every fitted pixel) is the target after the clamp. The
// clamp moves the mean, so the factor is refined a few times (the clamped
// mean is monotone in the factor).
Scaled ApplyScaleConvention(const Eigen::VectorXd& raw, const std::vector<std::uint8_t>& fitted,
                            const AlbedoOptions& o) {
  std::vector<int> reference;
  if (o.scale.patch.empty()) {
    for (int i = 0; i < raw.size(); ++i)
      if (fitted[static_cast<size_t>(i)]) reference.push_back(i);
  } else {
    for (int i : o.scale.patch)
      if (fitted[static_cast<size_t>(i)]) reference.push_back(i);
  }
  if (reference.empty())
    throw std::invalid_argument(o.scale.patch.empty()
                                    ? "albedo: no pixel is lit in the frames: nothing to fit"
                                    : "albedo: no pixel of the reference patch is lit and valid in two frames");
  auto mean_over = [&](const Eigen::VectorXd& v) {
    double sum = 0;
    for (int i : reference) sum += v[i];
    return sum / static_cast<double>(reference.size());
  };
  const double raw_mean = mean_over(raw);
  if (!(raw_mean > 0)) throw NumericalError("albedo: the fitted albedo of the reference pixels is not positive");
  Scaled s;
  s.scale = o.scale.albedo / raw_mean;
  for (int pass = 0; pass < 60; ++pass) {
    s.albedo = (raw * s.scale).cwiseMax(o.min_albedo).cwiseMin(o.max_albedo);
    s.mean = mean_over(s.albedo);
    if (std::abs(s.mean - o.scale.albedo) <= 1e-9 * o.scale.albedo) break;
    s.scale *= o.scale.albedo / s.mean;
  }
  return s;
}

}  // namespace

std::vector<std::string> AlbedoOptions::Check(int kept_pixels) const {
  std::vector<std::string> errors;
  if (iterations < 1) errors.push_back(fmt::format("iterations must be >= 1, got {}", iterations));
  if (!(tolerance >= 0)) errors.push_back(fmt::format("tolerance must be >= 0, got {}", tolerance));
  if (!(prior_weight >= 0) || !std::isfinite(prior_weight))
    errors.push_back(fmt::format("prior_weight must be finite and >= 0, got {}", prior_weight));
  if (!(min_albedo > 0 && min_albedo < max_albedo && max_albedo <= 1))
    errors.push_back(fmt::format("need 0 < min_albedo < max_albedo <= 1, got {} and {}", min_albedo, max_albedo));
  if (!(scale.albedo > 0 && scale.albedo <= 1))
    errors.push_back(fmt::format("the reference albedo must be in (0, 1], got {}", scale.albedo));
  if (!(relaxation >= 1 && relaxation <= 3))
    errors.push_back(fmt::format("relaxation must be in [1, 3], got {}", relaxation));
  if (!(min_relative_shading >= 0 && min_relative_shading < 1))
    errors.push_back(fmt::format("min_relative_shading must be in [0, 1), got {}", min_relative_shading));
  if (initial.size() != 0 && initial.size() != kept_pixels)
    errors.push_back(fmt::format("initial albedo has {} entries for {} kept pixels", initial.size(), kept_pixels));
  else if (initial.size() != 0 && (!initial.allFinite() || initial.minCoeff() < 0))
    errors.push_back("initial albedo must be finite and >= 0");
  for (int i : scale.patch)
    if (i < 0 || i >= kept_pixels) {
      errors.push_back(fmt::format("reference patch pixel {} is not a kept pixel index (0..{})", i, kept_pixels - 1));
      break;
    }
  return errors;
}

double LightingDiversity(const std::vector<Eigen::VectorXd>& shadings) {
  if (shadings.size() < 2) return 0;
  const Eigen::Index k_frames = static_cast<Eigen::Index>(shadings.size());
  Eigen::MatrixXd y(shadings[0].size(), k_frames);
  for (Eigen::Index k = 0; k < k_frames; ++k) {
    if (shadings[static_cast<size_t>(k)].size() != y.rows())
      throw std::invalid_argument("LightingDiversity: shadings of different lengths");
    y.col(k) = shadings[static_cast<size_t>(k)];
    const double norm = y.col(k).norm();
    if (norm > 0) y.col(k) /= norm;
  }
  const Eigen::MatrixXd gram = y.transpose() * y;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gram);
  const Eigen::VectorXd lambda = eig.eigenvalues();  // ascending
  const double l1 = lambda[k_frames - 1], l2 = std::max(0.0, lambda[k_frames - 2]);
  return l1 > 0 ? std::sqrt(l2 / l1) : 0;
}

Model WithPixelAlbedo(const Model& model, const Eigen::VectorXd& albedo) {
  if (albedo.size() != model.kept_pixels())
    throw std::invalid_argument(
        fmt::format("albedo has {} entries for {} kept pixels", albedo.size(), model.kept_pixels()));
  if (!albedo.allFinite() || albedo.minCoeff() < 0)
    throw std::invalid_argument("albedo must be finite and non-negative");
  Model out;
  out.transport = model.transport;
  out.regularization = model.regularization;
  out.input = model.input;
  out.camera = model.camera;
  out.scene_hash = model.scene_hash;
  out.scene_source = model.scene_source;
  out.transport_version = model.transport_version;
  const Eigen::VectorXf factor = albedo.cast<float>();
  for (size_t c = 0; c < out.transport.A.size(); ++c) {
    out.transport.A.Mutable()[c] = factor.asDiagonal() * out.transport.A[c];
    const std::string what = out.transport.A.size() == 1 ? std::string("albedo-scaled model")
                                                         : fmt::format("albedo-scaled model channel {}", "RGB"[c]);
    out.systems.push_back(BuildChannelSystem(out.transport.A[c], out.transport.grid, out.transport.kept_texels,
                                             out.regularization, what));
    if (!out.factor_note.empty()) out.factor_note += "; ";
    out.factor_note += (out.systems.back().factor.kind == FactorKind::kLlt ? "LLT" : "LDLT fallback");
    out.factor_note += fmt::format(" rcond {:.3g}", out.systems.back().factor.rcond);
  }
  out.DeriveCompactTransport();
  return out;
}

// One function for the whole alternation: its steps share the frames'
// per-pixel sums and read best in order.
AlbedoResult EstimateAlbedo(const Model& white, const std::vector<AlbedoFrame>& frames, const AlbedoOptions& o) {
  CheckFrames(white, frames);
  const std::vector<std::string> errors = o.Check(white.kept_pixels());
  if (!errors.empty()) throw std::invalid_argument("albedo options: " + errors.front());
  const Eigen::Index pixels = white.kept_pixels();
  const Eigen::MatrixXf& a = white.transport.A[0];
  AlbedoResult result;

  // Frames valid per pixel (fixed).
  std::vector<int> valid_frames(static_cast<size_t>(pixels), 0);
  for (const AlbedoFrame& f : frames)
    for (Eigen::Index i = 0; i < pixels; ++i) valid_frames[static_cast<size_t>(i)] += Valid(f, static_cast<int>(i));

  // Start from a uniform albedo at the convention's value: (a) then gives
  // the white model's estimate divided by it (the problem is homogeneous).
  // A given start goes through the convention (over every pixel: which
  // ones are fitted is known after the first shading) and the clamp.
  Eigen::VectorXd rho = Eigen::VectorXd::Constant(pixels, o.scale.albedo);
  if (o.initial.size() != 0 && o.initial.maxCoeff() > 0)
    rho = ApplyScaleConvention(o.initial, std::vector<std::uint8_t>(static_cast<size_t>(pixels), 1), o).albedo;
  result.fitted.assign(static_cast<size_t>(pixels), 0);  // known after the first shading
  double white_norm = 0;
  for (int t = 0; t < o.iterations; ++t) {
    // (a) env maps for the current albedo.
    if (o.should_stop && o.should_stop()) throw AlbedoCancelled();
    const Model scaled = WithPixelAlbedo(white, rho);
    SolveEnvs(scaled, frames, t == 0 ? std::vector<std::uint8_t>() : result.fitted, o.solver, &result.env,
              &result.env_reports, o.should_stop);
    if (t == 0)
      for (const Eigen::MatrixXd& x : result.env) white_norm += o.scale.albedo * x.norm();
    // (b) closed-form albedo per pixel with the white rows' shading.
    Eigen::VectorXd num = Eigen::VectorXd::Zero(pixels), den = Eigen::VectorXd::Zero(pixels);
    std::vector<Eigen::VectorXd> shadings;
    for (size_t k = 0; k < frames.size(); ++k) {
      const Eigen::MatrixXd s = (a * result.env[k].cast<float>()).cast<double>();
      if (t == 0) shadings.push_back(s.rowwise().mean());
      const AlbedoFrame& f = frames[k];
      for (Eigen::Index i = 0; i < pixels; ++i) {
        if (!Valid(f, static_cast<int>(i))) continue;
        num[i] += f.y.row(i).cast<double>().dot(s.row(i));
        den[i] += s.row(i).squaredNorm();
      }
    }
    if (t == 0) {
      result.lighting_diversity = LightingDiversity(shadings);
      result.similar_lightings = result.lighting_diversity < o.min_lighting_diversity;
    }
    const double den_max = den.maxCoeff();
    double den_sum = 0, rho_sum = 0;
    int fitted_count = 0;
    for (Eigen::Index i = 0; i < pixels; ++i) {
      const bool fit = den[i] > o.min_relative_shading * den_max && den_max > 0 && valid_frames[static_cast<size_t>(i)] >= 2;
      result.fitted[static_cast<size_t>(i)] = fit;
      if (!fit) continue;
      ++fitted_count;
      den_sum += den[i];
      rho_sum += rho[i];
    }
    if (fitted_count == 0) throw std::invalid_argument("albedo: no pixel is lit and valid in two frames");
    const double current_mean = rho_sum / fitted_count;
    const double mu = o.prior_weight * den_sum / fitted_count;
    Eigen::VectorXd raw = Eigen::VectorXd::Constant(pixels, current_mean);
    for (Eigen::Index i = 0; i < pixels; ++i)
      if (result.fitted[static_cast<size_t>(i)]) raw[i] = (num[i] + mu * current_mean) / (den[i] + mu);
    Scaled s = ApplyScaleConvention(raw, result.fitted, o);
    if (o.relaxation != 1.0 && t > 0) {
      // Over-relaxation: the alternation creeps along the flat directions of
      // the bilinear problem (each update a roughly constant fraction of the
      // last), so the step is extrapolated; the convention and clamp again.
      Eigen::VectorXd extrapolated = rho + o.relaxation * (s.albedo - rho);
      s = ApplyScaleConvention(extrapolated.cwiseMax(0.0), result.fitted, o);
    }
    Eigen::VectorXd next = s.albedo;
    for (Eigen::Index i = 0; i < pixels; ++i)
      if (!result.fitted[static_cast<size_t>(i)]) next[i] = s.mean;
    const double change = (next - rho).norm() / std::max(rho.norm(), 1e-300);
    result.changes.push_back(change);
    result.scale = s.scale;
    result.mean_albedo = s.mean;
    rho = std::move(next);
    result.iterations = t + 1;
    if (change < o.tolerance) {
      result.converged = true;
      break;
    }
  }
  // Final (a): the env maps and the model of the albedo returned.
  if (o.should_stop && o.should_stop()) throw AlbedoCancelled();
  result.model = WithPixelAlbedo(white, rho);
  SolveEnvs(result.model, frames, result.fitted, o.solver, &result.env, &result.env_reports, o.should_stop);
  double final_norm = 0;
  for (const Eigen::MatrixXd& x : result.env) final_norm += x.norm();
  result.env_gain = white_norm > 0 ? final_norm / white_norm : 1;
  for (Eigen::Index i = 0; i < pixels; ++i) {
    if (!result.fitted[static_cast<size_t>(i)]) continue;
    result.clamped_low += rho[i] <= o.min_albedo;
    result.clamped_high += rho[i] >= o.max_albedo;
  }
  result.albedo = std::move(rho);
  return result;
}

double RelativeResidual(const Model& model, const std::vector<AlbedoFrame>& frames,
                        const std::vector<Eigen::MatrixXd>& env) {
  if (env.size() != frames.size() || model.transport.A.empty())
    throw std::invalid_argument(fmt::format("RelativeResidual: {} env maps for {} frames", env.size(), frames.size()));
  CheckFrames(model, frames);
  const Eigen::MatrixXf& a = model.transport.A[0];
  double r = 0, y = 0;
  for (size_t k = 0; k < frames.size(); ++k) {
    if (env[k].rows() != a.cols() || env[k].cols() != frames[k].y.cols())
      throw std::invalid_argument(fmt::format("RelativeResidual: env map {} is {}x{}, the model needs {}x{}", k,
                                              env[k].rows(), env[k].cols(), a.cols(), frames[k].y.cols()));
    const Eigen::MatrixXd shading = (a * env[k].cast<float>()).cast<double>();
    for (Eigen::Index i = 0; i < shading.rows(); ++i) {
      if (!Valid(frames[k], static_cast<int>(i))) continue;
      r += (frames[k].y.row(i).cast<double>() - shading.row(i)).squaredNorm();
      y += frames[k].y.row(i).cast<double>().squaredNorm();
    }
  }
  return y > 0 ? r / y : 0;
}

Eigen::VectorXd RowAlbedoRatio(const Model& white, const Model& truth) {
  if (white.transport.kept_pixels != truth.transport.kept_pixels ||
      white.transport.kept_texels != truth.transport.kept_texels || white.transport.A.empty() ||
      truth.transport.A.empty())
    throw std::invalid_argument(
        fmt::format("the white and the true model keep different pixels or texels ({} / {} pixels, {} / {} texels): "
                    "build both from scenes that differ only in albedo",
                    white.kept_pixels(), truth.kept_pixels(), white.kept_texels(), truth.kept_texels()));
  // Mean over the truth's channels (an RGB truth gives its grey factor).
  Eigen::VectorXd true_sum = Eigen::VectorXd::Zero(truth.kept_pixels());
  for (const Eigen::MatrixXf& A : truth.transport.A) true_sum += A.cast<double>().rowwise().sum();
  true_sum /= static_cast<double>(truth.transport.A.size());
  const Eigen::VectorXd white_sum = white.transport.A[0].cast<double>().rowwise().sum();
  Eigen::VectorXd ratio = Eigen::VectorXd::Zero(white.kept_pixels());
  for (Eigen::Index i = 0; i < ratio.size(); ++i)
    if (white_sum[i] > 0) ratio[i] = true_sum[i] / white_sum[i];
  return ratio;
}

double RelativeRmsAfterScale(const Eigen::VectorXd& estimate, const Eigen::VectorXd& truth,
                             const std::vector<std::uint8_t>& mask, double* scale) {
  if (estimate.size() != truth.size() || (!mask.empty() && static_cast<Eigen::Index>(mask.size()) != truth.size()))
    throw std::invalid_argument("RelativeRmsAfterScale: sizes differ");
  double et = 0, ee = 0, tt = 0;
  for (Eigen::Index i = 0; i < truth.size(); ++i) {
    if (!mask.empty() && !mask[static_cast<size_t>(i)]) continue;
    et += estimate[i] * truth[i];
    ee += estimate[i] * estimate[i];
    tt += truth[i] * truth[i];
  }
  const double c = ee > 0 ? et / ee : 1;
  if (scale) *scale = c;
  if (!(tt > 0)) return 0;
  double err = 0;
  for (Eigen::Index i = 0; i < truth.size(); ++i) {
    if (!mask.empty() && !mask[static_cast<size_t>(i)]) continue;
    const double d = c * estimate[i] - truth[i];
    err += d * d;
  }
  return std::sqrt(err / tt);
}

}  // namespace umbra
