// A small Lambertian model for the robust-solve and residual tests: pixel p
// is an unoccluded surface point with a random upward-leaning normal,
// A(p, t) = rho/pi max(0, n.d_t) Omega_t on the kept texels (the upper rows);
// smooth and ill-conditioned like a real transport. Pixels form an image of
// `width` columns (row-major). Header-only, test use only.
#pragma once

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <utility>

#include <Eigen/Core>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/model.h"
#include "estimator/random.h"
#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra::testing {

inline Model SmallLambertianModel(const EnvGrid& grid, int kept_rows, int width, int height, std::uint64_t seed) {
  Random rng(seed, 0);
  Transport t;
  t.grid = grid;
  t.channels = 1;
  t.image_width = width;
  t.image_height = height;
  for (int r = 0; r < kept_rows; ++r)
    for (int c = 0; c < grid.width; ++c) t.kept_texels.push_back(grid.Index(r, c));
  const int pixels = width * height;
  t.kept_pixels.resize(static_cast<size_t>(pixels));
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  Eigen::MatrixXf a(pixels, static_cast<Eigen::Index>(t.kept_texels.size()));
  for (int p = 0; p < pixels; ++p) {
    Eigen::Vector3d n(rng.Gaussian(), rng.Gaussian(), rng.Gaussian() + 1.0);
    n.normalize();
    for (size_t k = 0; k < t.kept_texels.size(); ++k) {
      const int r = t.kept_texels[k] / grid.width, c = t.kept_texels[k] % grid.width;
      a(p, static_cast<Eigen::Index>(k)) =
          static_cast<float>(0.5 / kPi * std::max(0.0, n.dot(grid.CenterDirection(r, c))) * grid.SolidAngle(r));
    }
  }
  t.A.push_back(a);
  Scene scene;
  scene.regularization.lambda_s = 0.05;
  scene.regularization.lambda_r = 0.01;
  return BuildModel(std::move(t), scene);
}

// dx = G dy through the model's real per-frame solve (channel 0).
inline Eigen::VectorXd SolveWith(const Model& model, const Eigen::VectorXd& dy) {
  Eigen::MatrixXd dx;
  const Eigen::MatrixXf rhs = dy.cast<float>();
  SolveDifferential(model, rhs, {}, &dx);
  return dx.col(0);
}

inline Eigen::VectorXd Forward(const Model& model, const Eigen::VectorXd& dx) {
  return model.transport.A[0].cast<double>() * dx;
}

// A smooth negative lobe (a person blocking light) of the given peak around kept texel `centre`.
inline Eigen::VectorXd Lobe(const Model& model, int centre, double peak, double width_deg) {
  const EnvGrid& grid = model.transport.grid;
  const auto& kept = model.transport.kept_texels;
  const Eigen::Vector3d c = grid.CenterDirection(kept[centre] / grid.width, kept[centre] % grid.width);
  Eigen::VectorXd x(static_cast<Eigen::Index>(kept.size()));
  for (size_t k = 0; k < kept.size(); ++k) {
    const Eigen::Vector3d d = grid.CenterDirection(kept[k] / grid.width, kept[k] % grid.width);
    const double angle = std::acos(std::clamp(c.dot(d), -1.0, 1.0)) * 180.0 / kPi;
    x[static_cast<Eigen::Index>(k)] = -peak * std::exp(-0.5 * angle * angle / (width_deg * width_deg));
  }
  return x;
}

}  // namespace umbra::testing
