// Is a change explained by the environment? A change of the environment
// makes dy = A dx + noise, which the solve reproduces up to its
// regularisation; a change in the image itself (something moving in view,
// a light switched on in the scene, a camera bump) leaves a residual
// r = dy - A dx that the noise does not explain. This tests the weighted
// residual chi2 = sum_i r_i^2 / var_i against its expectation under noise
// and reports where in the image the residual is large.
//
// Decision: with nu = the expected chi2 (for the pixels used), the
// Wilson-Hilferty quantile q = nu (1 - 2/(9 nu) + z sqrt(2/(9 nu)))^3 of a
// chi-square with nu degrees of freedom at one-sided level false_alarm (z
// its normal quantile), widened for non-Gaussian noise: threshold = nu +
// (q - nu) sqrt((kurtosis - 1) / 2) (the variance of r^2 / var is kurtosis - 1
// per pixel, 2 for Gaussian). "unexplained" when chi2 exceeds it. Score:
// (chi2 - nu) / sqrt(nu (kurtosis - 1)), the excess in standard deviations.
//
// Regions: the 3x3-window mean of r_i^2 / var_i over used pixels, marked
// where it reaches region_level; 8-connected components of marked pixels
// with at least min_region_pixels are the regions (image coordinates), by
// chi2 descending.
//
// Units: dy, y_hat in the model image's linear unit, variances in its
// square. Thread-safety: pure functions. They never throw and never return
// NaN (ResidualDegreesOfFreedom throws std::invalid_argument on mismatched
// sizes: setup).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"

namespace umbra {

struct ResidualTestOptions {
  double false_alarm = 1e-3;  // per-frame probability that a change in A's span (or none) is called unexplained, (0, 1)
  double kurtosis = 3;        // of the normalised pixel noise (3 = Gaussian; 5.5 measured on path-traced frames), >= 1
  double region_level = 5;    // 3x3 mean of r^2 / var that marks a pixel, > 0 (noise: mean 1, and >= 5 about 1e-6 of pixels)
  int min_region_pixels = 4;  // smaller components are not reported, >= 1
  int max_regions = 8;        // at most this many regions reported, >= 0
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

struct ResidualRegion {
  int u_min = 0, v_min = 0, u_max = 0, v_max = 0;  // bounding box, image pixels, inclusive
  int pixels = 0;                                   // marked pixels
  double chi2 = 0;                                  // sum of r^2 / var over them
  double centroid_u = 0, centroid_v = 0;            // chi2-weighted
};

struct ResidualResult {
  double chi2 = 0;             // sum over used pixels of r^2 / var
  double expected_chi2 = 0;    // nu: the caller's expectation, scaled to the pixels used
  double ratio = 0;            // chi2 / nu (0 if nu is 0)
  double threshold_ratio = 0;  // the decision threshold / nu
  double score = 0;            // (chi2 - nu) / sqrt(nu (kurtosis - 1))
  bool unexplained = false;
  int pixels_used = 0;         // finite dy and y_hat, positive finite variance
  std::vector<ResidualRegion> regions;
};

// Expected chi2 of the residual of a noise-only frame with uniform pixel
// variance: tr((I - H)^2) = M - 2 tr(S) + tr(S^2), H = A B^-1 A^T the
// solve's hat matrix, S = B^-1 A^T A (so tr(H^k) = tr(S^k)); the effective
// degrees of freedom of the solve are 2 tr(S) - tr(S^2). With per-pixel
// variances this is an approximation (exact for any V if H were a
// projection); measuring the mean chi2 of the leave-one-out reference
// differences is the alternative. Cost: A^T A (M N^2) plus one solve with N
// right-hand sides; seconds at the demo size. For setup, not per frame.
struct ResidualDof {
  double expected_chi2 = 0;
  double effective_dof = 0;
};
ResidualDof ResidualDegreesOfFreedom(const Eigen::MatrixXf& A, const Factor& factor);

// dy: [kept_pixels] the differential frame; y_hat: [kept_pixels] A dx for the
// solved dx; pixel_variance: [kept_pixels] Var(dy_i) (e.g.
// PixelNoise::DifferenceVariance); expected_chi2: nu for all kept pixels
// (scaled by pixels_used / kept_pixels here); kept_pixels: image index
// (v * image_width + u) per kept pixel. Sizes that disagree or bad options:
// a result with pixels_used = 0, unexplained = false.
ResidualResult TestResidual(const Eigen::VectorXd& dy, const Eigen::VectorXd& y_hat,
                            const Eigen::VectorXd& pixel_variance, double expected_chi2,
                            const std::vector<int>& kept_pixels, int image_width, int image_height,
                            const ResidualTestOptions& options = {});

}  // namespace umbra
