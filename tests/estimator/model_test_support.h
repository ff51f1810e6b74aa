// What the tests of the regularised model (model_test.cc, model_solve_test.cc,
// model_nonnegative_test.cc) share: hand-made transports (no Embree),
// random systems and the expected normal matrix
//   B = A^T A + lambda_s s D^T D + lambda_r s I,  s = mean(diag(A^T A)).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/model.h"
#include "estimator/regularizer.h"
#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra::model_test {

inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

inline double RelErr(const Eigen::MatrixXd& got, const Eigen::MatrixXd& want) {
  return (got - want).norm() / std::max(want.norm(), 1e-300);
}

// A transport over all texels of `grid` and pixels 0..M-1.
inline Transport MakeTransport(const EnvGrid& grid, std::vector<Eigen::MatrixXf> A) {
  Transport t;
  t.grid = grid;
  t.channels = static_cast<int>(A.size());
  const auto m = static_cast<int>(A.front().rows());
  t.image_width = m;
  t.image_height = 1;
  t.kept_texels.resize(A.front().cols());
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  t.kept_pixels.resize(m);
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  t.A = std::move(A);
  return t;
}

inline Scene SceneWith(double lambda_s, double lambda_r) {
  Scene s;
  s.regularization.lambda_s = lambda_s;
  s.regularization.lambda_r = lambda_r;
  return s;
}

// Entries k/16 with k in 0..15: every float product and sum in A^T y (for
// small-integer y) and every double entry of A^T A is exact, so comparisons
// with a double reference test the solve itself, not float rounding.
inline Eigen::MatrixXf DyadicMatrix(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> k(0, 15);
  Eigen::MatrixXf a(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) a(i, j) = static_cast<float>(k(rng)) / 16.0f;
  return a;
}

inline Eigen::MatrixXf IntegerFrame(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> k(-8, 8);
  Eigen::MatrixXf y(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) y(i, j) = static_cast<float>(k(rng));
  return y;
}

// A Lambertian transport: pixel p is a surface point with normal n_p (upper
// hemisphere, albedo 0.5, no occlusion); A(p, t) = rho/pi * int_texel max(0, n.w) dw.
// Smooth and ill-conditioned, like a real transport.
inline Eigen::MatrixXf LambertianMatrix(const EnvGrid& grid, int pixels, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXf a(pixels, grid.size());
  const int s = 4;
  for (int p = 0; p < pixels; ++p) {
    Eigen::Vector3d n;
    do n = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized() + Eigen::Vector3d(0, 0, 0.3);
    while (n.norm() < 1e-3);
    n.normalize();
    for (int r = 0; r < grid.height; ++r)
      for (int c = 0; c < grid.width; ++c) {
        double sum = 0;
        for (int i = 0; i < s; ++i)
          for (int j = 0; j < s; ++j)
            sum += std::max(0.0, n.dot(grid.DirectionUniform(r, c, (i + 0.5) / s, (j + 0.5) / s)));
        a(p, grid.Index(r, c)) = static_cast<float>(0.5 / kPi * sum / (s * s) * grid.SolidAngle(r));
      }
  }
  return a;
}

inline Eigen::MatrixXd ExpectedB(const Eigen::MatrixXf& A, const EnvGrid& grid, const std::vector<int>& kept, double ls,
                          double lr, double* scale_out = nullptr) {
  const Eigen::MatrixXd a = A.cast<double>();
  Eigen::MatrixXd ata = a.transpose() * a;
  const double s = ata.diagonal().mean();
  if (scale_out) *scale_out = s;
  Eigen::MatrixXd B = ata + ls * s * SmoothnessGram(grid, kept);
  B.diagonal().array() += lr * s;
  return B;
}

inline Eigen::MatrixXd RandomSpd(int n, std::uint64_t seed, double ridge) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXd m(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) m(i, j) = n01(rng);
  Eigen::MatrixXd b = m * m.transpose();
  b.diagonal().array() += ridge;
  return b;
}

inline Eigen::MatrixXd RandomMatrix(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXd m(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) m(i, j) = n01(rng);
  return m;
}

inline const EnvGrid kGrid{8, 16};

}  // namespace umbra::model_test
