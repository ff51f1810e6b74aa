// Per-pixel camera noise for the detector, for images whose noise is not
// var = a y + b (path-traced frames: several times larger in shadows, heavier
// tails than Gaussian, frame-to-frame flicker). Each model pixel gets its own
// variance, estimated robustly from K >= 2 reference frames of a static scene
// and shrunk towards the global a y + b fit, then tracked with a forgetting
// factor from frames the caller says are event-free.
//
// Model: frame t is y_t = g_t (m + n_t), g_t a global gain (exposure drift,
// mains flicker), m the static scene, n_t independent per-pixel noise with
// variance var_i. Frames are divided by their robust gain before any
// statistic, so a gain that changes between frames never inflates var_i.
//
// Estimator (Initialise): per pixel, MAD_i = median_k |z_ik - median_k z_ik|
// of the gain-compensated values z_ik; raw_i = MAD_i^2 / E[MAD_K^2], the
// constant E[MAD_K^2] of K unit-normal samples measured once per K by a
// seeded Monte Carlo (MadSquaredConstant), so raw_i is unbiased for Gaussian
// noise at every K. A single outlier frame moves a median by at most one
// order statistic. Shrinkage: var_i = (n_i raw_i + p prior_i) / (n_i + p),
// n_i the frames behind raw_i (K at start-up), p = prior_frames and prior_i
// = a m_i + b the global fit (robust bin medians of raw_i against m_i).
// n_i counts frames, not the estimator's efficiency: a MAD carries about
// 37% of the information of a sample variance from the same frames, so the
// prior's pull is, if anything, understated.
//
// One channel: make one PixelNoise per frame channel.
//
// Units: pixel values in the model image's linear unit, variances in its
// square. Thread-safety: an object is not safe for concurrent use; const
// calls do not mutate it. Per-frame calls never throw or return NaN;
// Initialise throws std::invalid_argument on unusable input (setup).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace umbra {

struct PixelNoiseOptions {
  double prior_frames = 4;   // p: pseudo-frames the global a y + b fit counts as in the shrinkage, >= 0
  double forgetting = 0.99;  // lambda: weight of the past per event-free frame, (0, 1]; the effective count saturates at 1 / (1 - lambda)
  double clip_sigma = 3;     // event-free updates winsorise each pixel's squared deviation at clip_sigma^2 var_i, > 0
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// The robust global gain of y relative to ref: median over pixels with ref
// above a tenth of ref's median of y_i / ref_i. 1 if no pixel qualifies or
// the result is not a positive finite number. Non-finite y_i are skipped.
double RobustGain(const Eigen::Ref<const Eigen::VectorXf>& y, const Eigen::Ref<const Eigen::VectorXd>& ref);

// E[MAD^2] for K independent standard normal samples, MAD = median |x - median x|
// (for even K the median is the mean of the two middle values). Exact for
// K = 2 (0.5); otherwise a deterministic Monte Carlo estimate (4e5 samples in
// all, relative error about 0.3%). K >= 2. Thread-safe (pure).
double MadSquaredConstant(int samples);

class PixelNoise {
 public:
  // Throws std::invalid_argument if pixels < 1 or options fail Check().
  explicit PixelNoise(int pixels, PixelNoiseOptions options = {});
  // frames: [pixels x K], K >= 2, the reference frames of a static scene.
  // Sets the reference (the mean of the gain-compensated frames, rescaled to
  // their mean gain), the per-pixel raw estimates and the global prior. Non-finite
  // values count as missing: a pixel with < 2 finite values gets the prior.
  // Throws std::invalid_argument on a wrong row count or K < 2.
  void Initialise(const Eigen::Ref<const Eigen::MatrixXf>& frames);
  // One frame the caller knows to be free of events: its gain-compensated
  // deviation from the reference updates each pixel's estimate with the
  // forgetting factor (winsorised at clip_sigma, divided by E[min(Z^2, c^2)]
  // so it stays unbiased, and by 1 + 1/K for the reference's own noise).
  // Returns false (nothing changes) before Initialise or on a wrong size;
  // non-finite values leave that pixel unchanged.
  bool UpdateEventFree(const Eigen::Ref<const Eigen::VectorXf>& y);

  bool initialised() const { return initialised_; }
  int pixels() const { return pixels_; }
  int reference_frames() const { return reference_frames_; }  // K
  // Var(y_i) of one gain-compensated frame, shrunk: [pixels], each >= 1e-30
  // and >= 1e-3 times the prior at the median reference value. Before
  // Initialise: +infinity (nothing is detectable until the noise is known).
  Eigen::VectorXd Variance() const;
  // Var(y_i / g_t - y_ref_i) for y_ref the K-frame mean: Variance() (1 + 1/K),
  // the reference's own noise included. +infinity before Initialise.
  Eigen::VectorXd DifferenceVariance() const;
  // Variance() / K: the reference's own part of DifferenceVariance(), shared
  // by every frame (TexelNoise::Variance of it is TemporalFilter's
  // var_common; of Variance() its var_frame). +infinity before Initialise.
  Eigen::VectorXd ReferenceVariance() const;
  // The unshrunk per-pixel estimate (raw_i, then its forgetting-factor
  // updates) and the frames behind it (n_i): for diagnostics and tests.
  const Eigen::VectorXd& raw_variance() const { return raw_; }
  const Eigen::VectorXd& effective_frames() const { return count_; }
  const Eigen::VectorXd& reference() const { return reference_; }  // [pixels] K-frame mean, 0 before Initialise
  Eigen::VectorXd Prior() const;   // a m_i + b per pixel (0 before Initialise)
  double slope() const { return slope_; }    // a, variance per unit value
  double offset() const { return offset_; }  // b, variance at value 0
  const std::vector<double>& reference_gains() const { return gains_; }  // g_k of the K reference frames, relative to their mean
  const PixelNoiseOptions& options() const { return options_; }

 private:
  void FitPrior(double mad_mean_over_median);

  int pixels_;
  PixelNoiseOptions options_;
  bool initialised_ = false;
  int reference_frames_ = 0;
  double clip_expectation_ = 1;  // E[min(Z^2, c^2)], Z standard normal
  Eigen::VectorXd reference_, raw_, count_;
  std::vector<double> gains_;
  double slope_ = 0, offset_ = 0, floor_ = 1e-30;
};

}  // namespace umbra
