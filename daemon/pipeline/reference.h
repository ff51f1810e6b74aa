// Stage 2 of the per-frame walk (daemon/pipeline.h): the reference every
// frame is compared with, and the per-pixel noise model estimated while it is
// collected. The first `frames` usable frames (at least 2) are collected for
// every policy: their luminance gives each pixel its own variance
// (estimator/pixel_noise.h PixelNoise: gain-compensated MAD over the frames,
// shrunk to the global a y + b fit; luminance because the detector thresholds
// the luminance map) and, except for `file`, they average into the reference.
// Every event-free solved frame (no event open, no blob) then updates the
// per-pixel variances with the forgetting factor. Then, per policy:
//   fixed  the mean of the collected frames, for ever (until Reset);
//   file   a frame loaded from a file (only the noise model is collected);
//   ema    the mean, then y_ref <- (1 - alpha) y_ref + alpha y after each
//          quiet frame (no event open, no blob), alpha = 1 - exp(-1 / (fps
//          time_constant_s)); frozen while anything is detected, so that a
//          person standing still does not fade into the reference;
//   lag    the frame `lag_frames` frames back (the mean until that many
//          frames were seen since the reference).
// The policy also says how the reference's own noise enters the texel
// variances (TexelVariances). Units: pixel values in the model image's
// linear unit. Not thread-safe.
#pragma once

#include <cstdint>
#include <deque>
#include <vector>

#include <Eigen/Core>

#include "daemon/config.h"
#include "estimator/detector.h"
#include "estimator/pixel_noise.h"

namespace umbra {

struct ReferenceOptions {
  ReferencePolicy policy = ReferencePolicy::kFixed;
  int frames = 10;             // collected frames (at least 2 are used)
  double time_constant_s = 60;  // ema
  int lag_frames = 30;         // lag, >= 1
  PixelNoiseOptions noise;     // the per-pixel noise estimate (must pass its Check(); the config checks it)
};
ReferenceOptions ReferenceOptionsOf(const CameraConfig& camera);

class ReferenceStage {
 public:
  // kept_pixels: the model's. For policy file, file_reference / file_valid are
  // the file's kept pixels ([kept_pixels x C] and [kept_pixels]); else ignored.
  ReferenceStage(ReferenceOptions options, int kept_pixels, Eigen::MatrixXf file_reference = {},
                 std::vector<std::uint8_t> file_valid = {});

  bool ready() const { return ready_; }
  // Adds a frame while !ready(). Returns true when this frame completed the
  // reference; fps (> 0) sets the ema's alpha then.
  bool Collect(const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid, double fps);
  // The reference for the next frame and its valid pixels (ready() only).
  const Eigen::MatrixXf& reference() const;
  const std::vector<std::uint8_t>& reference_valid() const;
  // The combined valid pixels of the finished reference (file's or the collected frames'); what may be folded out.
  const std::vector<std::uint8_t>& base_valid() const { return ref_valid_; }
  // After a solved frame: unless `detecting` (an event open or a blob this
  // frame) its luminance updates the per-pixel noise (every policy) and ema
  // blends y in where valid; lag remembers y. fixed / file: the reference
  // itself stays. Returns true when the noise estimate changed.
  bool Update(const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid, bool detecting);
  // Forgets the reference and the noise model: the next frames collect again.
  void Reset();

  // Var(y_i) of one frame per kept pixel (PixelNoise::Variance; +infinity
  // before ready()). What TexelVariances takes, with folded pixels zeroed.
  Eigen::VectorXd PixelVariance() const { return pixel_noise_.Variance(); }
  // Per-texel variances of a frame's map, from the per-pixel variance:
  // var_frame (independent between frames) and var_common (shared by all
  // frames: the reference's own noise). fixed: var_common of a mean of K
  // frames; file: one frame's (its noise is unknown); ema: alpha / (2 -
  // alpha) of a frame's; lag: none, but var_frame doubles (the reference is
  // one other, independent frame). For fixed, var_frame + var_common is the
  // propagation of PixelNoise::DifferenceVariance (var_common of its
  // ReferenceVariance).
  void TexelVariances(const TexelNoise& noise, const Eigen::VectorXd& pixel_variance, Eigen::VectorXd* var_frame,
                      Eigen::VectorXd* var_common) const;

  // (var_frame + var_common) / var_frame of TexelVariances' pixel terms: the
  // differential map's variance per unit frame variance under the policy
  // (fixed 1 + 1/K, file 2, ema 1 + alpha / (2 - alpha), lag 2). ready() only.
  double DifferenceVarianceFactor() const;
  const PixelNoise& pixel_noise() const { return pixel_noise_; }
  // The collected frames ([kept_pixels x C] each, in order) once ready(): the
  // null maps of the threshold's calibration are formed from them. Emptied by Reset.
  const std::vector<Eigen::MatrixXf>& collected_frames() const { return frames_; }
  // The collected frames' leave-one-out differences (estimator/null_calibration.h,
  // gain-compensated), scaled to this policy's live Var(dy): K frames of
  // [pixels x C]. Empty with fewer than 2 frames or before ready().
  std::vector<Eigen::MatrixXf> LeaveOneOutFrames() const;
  long noise_updates() const { return noise_updates_; }  // event-free frames in the noise estimate since the reference
  int collected() const { return collected_; }
  double ema_alpha() const { return ema_alpha_; }
  const ReferenceOptions& options() const { return options_; }

 private:
  ReferenceOptions options_;
  int kept_pixels_;
  PixelNoise pixel_noise_;
  std::vector<Eigen::MatrixXf> frames_;  // the collected frames
  std::vector<Eigen::VectorXf> luminance_;  // their luminance, NaN where unusable (while collecting)
  long noise_updates_ = 0;
  bool ready_ = false;
  int collected_ = 0;
  Eigen::MatrixXd sum_;  // [kept_pixels x C]
  std::vector<std::uint8_t> collect_valid_;
  Eigen::MatrixXf y_ref_;
  std::vector<std::uint8_t> ref_valid_;
  Eigen::MatrixXf file_ref_;
  std::vector<std::uint8_t> file_valid_;
  std::deque<Eigen::MatrixXf> lag_;  // lag: the last lag_frames frames
  std::deque<std::vector<std::uint8_t>> lag_valid_;
  double ema_alpha_ = 0;
};

// Heavy-tailed noise (Monte Carlo light sampling, hot and flickering
// pixels) has a mean square several times the robust (MAD-based) variance
// the per-pixel model holds. Per kept pixel, the mean of d^2 / dy_variance
// over the reference's leave-one-out differences (luminance, as
// LeaveOneOutFrames scales them) and the pixel's kept 3x3 neighbours (9 x K
// samples) less `significance` times that mean's standard error for
// Gaussian noise (sqrt(2 / samples)), at least 1: the factor by which
// Var(dy_i) understates what reaches the solve. With significance > 0 a
// pixel whose excess is within the sampling scatter keeps factor 1, so that
// Gaussian noise is not inflated by the scatter of its own estimate.
// dy_variance: Var(dy_i) per kept pixel (0 or not finite = unused). The
// result's kurtosis is that of d / sigma over every sample used (3 for
// Gaussian noise, and when nothing was used). An empty `loo` or a size
// mismatch: all ones.
struct TailFactors {
  Eigen::VectorXd factor;  // [kept_pixels], >= 1
  double kurtosis = 3;
  int differences = 0;     // leave-one-out frames used
};
TailFactors MeasureTailFactors(const std::vector<Eigen::MatrixXf>& loo, const std::vector<int>& kept_pixels,
                               int image_width, int image_height, const Eigen::VectorXd& dy_variance,
                               double significance = 0.0);

}  // namespace umbra
