// Error measures for env maps on the equirect grid, restricted to kept
// texels: RMSE, SSIM and angular distance between directions. Used by tests,
// the CLI's summaries and the solver report.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "estimator/equirect.h"

namespace umbra {

// Root mean square of (estimate - truth) over the kept texels (full-grid
// vectors of grid.size(), mask nonzero = kept; empty mask = all).
double MaskedRmse(const Eigen::VectorXd& estimate, const Eigen::VectorXd& truth, const std::vector<std::uint8_t>& mask);

// Structural similarity (Wang et al. 2004) with an 7x7 Gaussian window
// (sigma 1.5) that wraps in azimuth and is clipped at the poles; window
// weights are restricted to kept texels and the mean is taken over kept
// texels. The dynamic range L is max - min of the truth over kept texels,
// C1 = (0.01 L)^2, C2 = (0.03 L)^2.
double MaskedSsim(const EnvGrid& grid, const Eigen::VectorXd& estimate, const Eigen::VectorXd& truth,
                  const std::vector<std::uint8_t>& mask);

// Angle between two directions, degrees.
double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b);

}  // namespace umbra
