// Per-pixel albedo from the camera's own frames (docs/ALBEDO.md).
//
// A model built with white albedo (1 on every surface) has rows a_i; a
// Lambertian pixel of albedo rho_i under env map x_k shows
//   y_ik = rho_i a_i . x_k.
// From K >= 2 frames under different lightings EstimateAlbedo alternates
//   (a) x_k = the absolute non-negative estimate (EstimateNonNegative) with
//       the transport diag(rho) A: A's rows scaled and B = A^T A + the
//       regulariser formed and factored anew each time (the refactor costs
//       one A^T A product, seconds at the demo size; folding rho into the
//       data instead would weight the fit by 1/rho^2 and change the solve),
//   (b) rho_i = (sum_k y_ik . s_ik + mu m) / (sum_k |s_ik|^2 + mu),
//       s_ik = a_i . x_k (the white row, over every frame channel), a ridge
//       of weight mu towards the current mean m, then the scale convention
//       and the clamp to [min_albedo, max_albedo],
// for at most a number of albedo updates (default 30) or until the relative
// change ||rho_t - rho_{t-1}|| / ||rho_{t-1}|| drops below the tolerance,
// and ends with one more (a) so the env maps belong to the final albedo.
//
// Scale: (c rho, x / c) explain the frames equally well; the convention
// fixes c so that the mean albedo of the fitted pixels (or of a reference
// patch) is the given value. Env maps are then in the units of that albedo.
//
// Grey albedo only: one factor per pixel shared by the frame's channels, on a
// one-channel (grey or mono) transport. Pure compute; thread-compatible.
#pragma once

#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"

namespace umbra {

// How the (rho c, x / c) ambiguity is fixed.
struct AlbedoScale {
  // Kept-pixel indices (into transport.kept_pixels) of a reference patch of
  // known albedo; empty = the mean over every fitted pixel is used.
  std::vector<int> patch;
  // The mean albedo the fitted pixels (or the patch) are scaled to, in (0, 1].
  double albedo = 0.5;
};

struct AlbedoOptions {
  // Albedo updates (b), >= 1; each follows an env solve (a). The alternation
  // converges linearly (each change about 0.9 of the last on the evaluation
  // scene), and both the albedo and the env maps kept improving until the
  // tolerance stopped it (docs/ALBEDO.md): so the count is a cap.
  int iterations = 30;
  double tolerance = 1e-3;   // stop earlier when the relative change of rho is below this
  // mu = prior_weight * mean over fitted pixels of sum_k |s_ik|^2: the ridge
  // towards the mean, which keeps weakly lit pixels near it. >= 0.
  double prior_weight = 1e-3;
  double min_albedo = 0.02, max_albedo = 1.0;  // clamp after scaling
  // Updates after the first move rho by this multiple of the closed-form
  // step (1 = plain alternation; in [1, 3]).
  double relaxation = 1.0;
  // A pixel is fitted when lit (sum_k |s_ik|^2 above this fraction of the
  // largest) and valid in at least two frames; the others get the mean and
  // are left out of the env solves after the first (their factor is a guess).
  double min_relative_shading = 1e-6;
  // Below this LightingDiversity the result is flagged similar_lightings.
  double min_lighting_diversity = 0.02;
  AlbedoScale scale;
  NonNegativeOptions solver;
  // Where the alternation starts: a previous estimate [kept_pixels] (a
  // refresh from a good start needs one or two updates); empty = uniform at
  // scale.albedo. Finite, >= 0; put through the convention and the clamp.
  Eigen::VectorXd initial;
  // Polled before every refactor and env solve; true ends the estimate
  // with AlbedoCancelled (a daemon stopping; the longest wait is one
  // refactor). Empty = never.
  std::function<bool()> should_stop;
  // Every violation (empty = fine); `kept_pixels` bounds the patch indices.
  std::vector<std::string> Check(int kept_pixels) const;
};

// One frame at the model's kept pixels: y [kept_pixels x C] (as
// GatherKeptPixels returns), valid [kept_pixels] (0 = excluded) or empty.
struct AlbedoFrame {
  Eigen::MatrixXf y;
  std::vector<std::uint8_t> valid;
};

struct AlbedoResult {
  Eigen::VectorXd albedo;              // [kept_pixels], in [min_albedo, max_albedo]
  std::vector<std::uint8_t> fitted;    // [kept_pixels]: 1 = fitted from the frames, 0 = set to the mean
  std::vector<Eigen::MatrixXd> env;    // per frame [kept_texels x C], from the final albedo
  std::vector<NonNegativeReport> env_reports;  // per frame, the final solve
  Model model;                         // the white model with rows scaled by `albedo`, factored
  int iterations = 0;                  // albedo updates done
  bool converged = false;              // stopped by the tolerance, not the count
  std::vector<double> changes;         // relative change of rho at each update (the first from the uniform start)
  double scale = 1;                    // factor the last update's raw albedo was multiplied by (the convention)
  // sum_k ||x_k|| / sum_k ||x_white_k||, x_white_k the white model's own
  // estimate: the env maps' scale against the white model's (1 / a for a
  // uniform albedo a).
  double env_gain = 1;
  double mean_albedo = 0;              // mean over fitted pixels after the clamp
  int clamped_low = 0, clamped_high = 0;  // fitted pixels at the clamp bounds
  double lighting_diversity = 0;       // LightingDiversity of the first solve's shadings
  bool similar_lightings = false;      // lighting_diversity < options.min_lighting_diversity
};

// EstimateAlbedo stopped by AlbedoOptions::should_stop.
struct AlbedoCancelled : std::runtime_error {
  AlbedoCancelled() : std::runtime_error("albedo estimate cancelled") {}
};

// The measure of how different the frames' lightings are, applied to the
// model's shading s_k = A x_k of the first env solve (the white rows, any
// uniform albedo): sqrt(lambda_2 / lambda_1) of the K x K Gram matrix of the
// shadings as unit-norm columns (channel mean per kept pixel). 0 when all
// lightings are proportional (identical or differing only in exposure): then
// no frame says anything about the albedo the others do not, and the
// alternation only redistributes the one frame's shading between rho and x.
// The shading rather than the frames themselves, because the regularised
// solve filters most pixel noise (on the frames, the path tracer's noise at
// 64 spp alone gave 0.1, as much as different skies). Returns 0 for fewer
// than two columns.
double LightingDiversity(const std::vector<Eigen::VectorXd>& shadings);

// The alternation above. `white` must be a one-channel model (built with
// albedo 1); frames as AlbedoFrame. Throws std::invalid_argument for fewer
// than two frames, frames of the wrong shape or differing channel counts, a
// multi-channel transport, or options.Check() errors; NumericalError when a
// system cannot be factored or an env solve fails (naming the frame).
AlbedoResult EstimateAlbedo(const Model& white, const std::vector<AlbedoFrame>& frames,
                            const AlbedoOptions& options = {});

// How well `model` explains the frames with their env maps `env` (per
// frame [kept_texels x C]): sum over frames and valid pixels of
// |y_ik - A_i x_k|^2 over the sum of |y_ik|^2 (0 when the frames are 0). An
// albedo refresh is kept only if it lowers this on the frames it was fitted
// to. Throws std::invalid_argument on shapes that do not fit.
double RelativeResidual(const Model& model, const std::vector<AlbedoFrame>& frames,
                        const std::vector<Eigen::MatrixXd>& env);

// `model` with row i of A scaled by albedo[i] (kept pixels) and every
// channel system formed and factored anew at the model's lambdas, exactly as
// BuildModel would for that transport; pruning, index maps and camera are
// unchanged. Throws std::invalid_argument (size, negative or non-finite
// albedo) or NumericalError.
Model WithPixelAlbedo(const Model& model, const Eigen::VectorXd& albedo);

// Evaluation against a model built from the true scene with the same
// geometry and seed: the per-pixel albedo factor its rows imply,
// (A_true 1)_i / (A_white 1)_i (the response to a uniform sky: for a direct
// transport the irradiance-weighted footprint albedo). Pixels where the
// white row sum is 0 get 0. Throws std::invalid_argument when the two models
// keep different pixels or texels.
Eigen::VectorXd RowAlbedoRatio(const Model& white, const Model& truth);

// ||c e - t|| / ||t|| with the least-squares c = <e, t> / <e, e> over the
// entries where mask is nonzero (mask empty = all); c returned in `scale`
// if given. 0 when t is 0 there.
double RelativeRmsAfterScale(const Eigen::VectorXd& estimate, const Eigen::VectorXd& truth,
                             const std::vector<std::uint8_t>& mask, double* scale = nullptr);

}  // namespace umbra
