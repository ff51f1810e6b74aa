// Stage 4b of the per-frame walk (daemon/pipeline.h), after the solve: is
// the frame's change one the environment map explains? A distant occluder or
// a light changes dy within the span of A, and the solve reproduces it; an
// object near the scene or inside the view, a leaf on the lens, a camera bump
// leave a residual r = dy - A dx that the pixel noise does not explain
// (estimator/residual_test.h). Such a frame raises one `unexplained_change`
// event instead of a spray of environment blobs.
//
// The test looks for compact image regions the map leaves unexplained,
// which needs no calibration of the chi2's location (the per-pixel variances
// estimated from a few reference frames make a live frame's mean dy^2 / var
// 10-30 % above 1, and the leave-one-out differences cannot measure that:
// they are the samples the variances came from):
//   1. dy's regions (estimator/residual_test.h, on dy alone, O(pixels)):
//      3x3 means of dy^2 / var at region_level or more. None: the frame is
//      explained (nothing local changed), and A dx is not formed.
//   2. Else r = dy - A dx and its regions; a region is unexplained when it
//      holds at least min_region_pixels pixels with r^2 / var >= region_level
//      of their own (one firefly or hot pixel the robust clip let through is
//      not a region), its excess (below) is at least min_score, and the map
//      explains less than max_explained of dy
//      there: explained = 1 - sum r^2 / var / sum dy^2 / var over the used
//      pixels of its box. A distant occluder's shadow is explained; a box in
//      view, a leaf on the lens, a camera bump are not.
// var is Var(dy_i) times the pixel's tail factor: the 3x3 mean of the
// reference's leave-one-out d^2 / Var(dy_i), at least 1. The per-pixel
// variance is a robust (MAD) scale, and heavy-tailed noise has a mean square
// several times it (4.6 times on 512-spp path-traced frames with a 5-frame
// reference, where the object's pixels were noisiest).
// Reported: the frame's mean r^2 / var (q_r), the strongest unexplained
// region, its explained fraction and its excess in standard deviations,
// (chi2 - n) / sqrt(n (kurtosis - 1)), with the kurtosis of the normalised
// noise measured on the reference's leave-one-out differences.
//
// Cost: O(pixels) per frame; one A dx (about a solve's A^T dy) on frames
// whose dy has a region (docs/DETECTOR.md has the figure).
// Not thread-safe.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "daemon/config.h"
#include "estimator/model.h"
#include "estimator/residual_test.h"

namespace umbra {

class ReferenceStage;

struct ResidualCheck {
  bool tested = false;        // dy had a region: r = dy - A dx was formed
  bool unexplained = false;   // a region of r passed (regions.front() is the strongest)
  double q_dy = 0, q_r = 0;   // mean dy^2 / var and (tested) r^2 / var over the pixels used
  double region_ratio = 0;    // the strongest unexplained region's mean r^2 / var
  double explained = 1;       // the fraction of dy the map explains in that region
  double score = 0;           // its excess in standard deviations
  int pixels_used = 0;
  std::vector<ResidualRegion> regions;  // unexplained regions by chi2, descending (model image pixels)
};

class ResidualStage {
 public:
  // The model must outlive the stage (A is read per tested frame).
  ResidualStage(const Model& model, UnexplainedOptions options);
  const UnexplainedOptions& options() const { return options_; }
  // Var(dy_i) per kept pixel (0 = not used: folded or unknown).
  void SetPixelVariance(const Eigen::VectorXd& dy_variance);
  // From the reference's leave-one-out differences (scaled as calibrate.cc
  // scales them): the noise's kurtosis and each pixel's tail factor (the
  // 3x3 mean of d^2 / var, at least 1), by which the test scales Var(dy_i).
  // Returns the differences used (0: factors stay 1).
  int MeasureNoise(const ReferenceStage& reference);
  // dy: [kept_pixels x C] the solve's cleaned differential frame (SolveOutcome::dy),
  // dx: [kept_texels x C]; valid: this frame's usable pixels.
  ResidualCheck Test(const Eigen::MatrixXf& dy, const Eigen::MatrixXd& dx,
                     const std::vector<std::uint8_t>& valid) const;
  double kurtosis() const { return kurtosis_; }

 private:
  const Model* model_;
  UnexplainedOptions options_;
  ResidualTestOptions test_options_;
  Eigen::VectorXd variance_;     // Var(dy_i), 0 = unused
  Eigen::VectorXd tail_factor_;  // per pixel, >= 1 (empty until MeasureNoise)
  Eigen::VectorXd scaled_;       // variance_ times tail_factor_: what the test divides by
  double kurtosis_ = 3;       // of dy_i / sigma_i, measured on the reference (3 until then)
};

}  // namespace umbra
