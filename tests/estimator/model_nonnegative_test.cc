// The non-negative estimate of the model (estimator/model.h:
// EstimateNonNegative), x >= 0 by ADMM, against an independent coordinate
// descent on the same QP.
#include "tests/estimator/model_test_support.h"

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

namespace umbra {
namespace {

using namespace model_test;  // the shared transports and reference formulas

// ----------------------------------------------------------- non-negative

// 0.5 x^T B x - b^T x
double Objective(const Eigen::MatrixXd& B, const Eigen::VectorXd& b, const Eigen::VectorXd& x) {
  return 0.5 * x.dot(B * x) - b.dot(x);
}

// Independent reference: cyclic coordinate descent on the same QP with x >= 0.
Eigen::VectorXd CoordinateDescentNnqp(const Eigen::MatrixXd& B, const Eigen::VectorXd& b, int sweeps) {
  Eigen::VectorXd x = Eigen::VectorXd::Zero(b.size());
  Eigen::VectorXd g = -b;  // gradient B x - b
  for (int s = 0; s < sweeps; ++s)
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      const double xi = std::max(0.0, x(i) - g(i) / B(i, i));
      const double delta = xi - x(i);
      if (delta != 0) {
        g += delta * B.col(i);
        x(i) = xi;
      }
    }
  return x;
}

struct NnCase {
  Model model;
  Eigen::MatrixXd B;
  Eigen::VectorXd b;
  Eigen::MatrixXf y;
};

NnCase MakeNnCase(const Eigen::VectorXd& x_true, double ls, double lr, int m, std::uint64_t seed) {
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, seed);
  NnCase c{BuildModel(MakeTransport(kGrid, {A}), SceneWith(ls, lr)), {}, {}, {}};
  c.y = (A.cast<double>() * x_true).cast<float>();
  c.B = c.model.systems[0].B;
  c.b = A.cast<double>().transpose() * c.y.cast<double>();
  return c;
}

TEST(EstimateNonNegative, MatchesUnconstrainedWhenItIsPositive) {
  // A smooth, positive sky: brighter above, never near zero.
  Eigen::VectorXd x_true(kGrid.size());
  for (int r = 0; r < kGrid.height; ++r)
    for (int c = 0; c < kGrid.width; ++c) {
      const Eigen::Vector3d d = kGrid.CenterDirection(r, c);
      x_true(kGrid.Index(r, c)) = 2.0 + d.z() + 0.3 * d.x();
    }
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 300, 81);
  const Eigen::VectorXd unconstrained = nc.B.ldlt().solve(nc.b);
  ASSERT_GT(unconstrained.minCoeff(), 0.05 * unconstrained.maxCoeff()) << "test set-up: must be well inside x > 0";
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, nc.y, {}, NonNegativeOptions{}, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  ASSERT_EQ(x.rows(), kGrid.size());
  ASSERT_EQ(x.cols(), 1);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  EXPECT_LE(RelErr(x, unconstrained), 1e-3) << "iterations " << report.iterations << " converged "
                                            << report.converged;
  EXPECT_TRUE(report.converged) << "iterations " << report.iterations << ", primal " << report.primal_residual
                                << ", dual " << report.dual_residual;
  EXPECT_GE(report.iterations, 1);
  EXPECT_LE(report.iterations, NonNegativeOptions{}.max_iterations);
}

TEST(EstimateNonNegative, SatisfiesKktWithActiveConstraints) {
  // A dark sky with two bright sources and a frame with an offset pulling
  // much of the unconstrained solution negative.
  Eigen::VectorXd x_true = Eigen::VectorXd::Zero(kGrid.size());
  x_true(kGrid.Index(1, 3)) = 40;
  x_true(kGrid.Index(3, 11)) = 15;
  NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 300, 82);
  nc.y.array() -= 0.2f * nc.y.mean();
  nc.b = nc.model.transport.A[0].cast<double>().transpose() * nc.y.cast<double>();
  const Eigen::VectorXd unconstrained = nc.B.ldlt().solve(nc.b);
  ASSERT_LT(unconstrained.minCoeff(), -0.01 * unconstrained.maxCoeff()) << "test set-up: constraints must be active";

  NonNegativeOptions options;
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, nc.y, {}, options, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  ASSERT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  const Eigen::VectorXd xv = x.col(0);
  int active = 0;
  for (Eigen::Index i = 0; i < xv.size(); ++i) active += xv(i) == 0.0;
  EXPECT_GT(active, 0);
  EXPECT_LT(active, xv.size());
  // KKT: gradient B x - b is ~0 where x > 0 and >= ~0 where x = 0.
  const Eigen::VectorXd grad = nc.B * xv - nc.b;
  const double tol = 1e-3 * nc.b.cwiseAbs().maxCoeff();
  int bad_free = 0, bad_active = 0;
  for (Eigen::Index i = 0; i < xv.size(); ++i) {
    if (xv(i) > 1e-6 * xv.maxCoeff()) bad_free += std::abs(grad(i)) > tol;
    else bad_active += grad(i) < -tol;
  }
  EXPECT_EQ(bad_free, 0) << "max |grad| on free set; tol " << tol;
  EXPECT_EQ(bad_active, 0) << "negative gradient on active set; tol " << tol;
  // Optimal: no worse than an independent coordinate-descent solution.
  const Eigen::VectorXd ref = CoordinateDescentNnqp(nc.B, nc.b, 20000);
  const double f_ref = Objective(nc.B, nc.b, ref), f = Objective(nc.B, nc.b, xv);
  EXPECT_LE(f - f_ref, 1e-4 * std::abs(f_ref)) << "ADMM " << f << " vs coordinate descent " << f_ref;
  EXPECT_LE(RelErr(xv, ref), 1e-2);
  EXPECT_TRUE(report.converged) << "iterations " << report.iterations;
}

TEST(EstimateNonNegative, ColourChannelsAreIndependent) {
  Eigen::VectorXd x_true(kGrid.size());
  for (int i = 0; i < kGrid.size(); ++i) x_true(i) = 1.0 + 0.5 * kGrid.CenterDirection(i / kGrid.width, i % kGrid.width).z();
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 200, 83);
  Eigen::MatrixXf y3(nc.y.rows(), 3);
  y3.col(0) = nc.y.col(0);
  y3.col(1) = 0.5f * nc.y.col(0);
  y3.col(2) = -nc.y.col(0);  // all-negative data: the estimate is x = 0
  Eigen::MatrixXd x;
  NonNegativeReport report;
  ASSERT_TRUE(EstimateNonNegative(nc.model, y3, {}, NonNegativeOptions{}, &x, &report).ok());
  ASSERT_EQ(x.cols(), 3);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  EXPECT_LE(RelErr(x.col(1), 0.5 * x.col(0)), 1e-3);
  EXPECT_LE(x.col(2).cwiseAbs().maxCoeff(), 1e-6 * x.col(0).cwiseAbs().maxCoeff());
}

TEST(EstimateNonNegative, ExcludedPixelsAreIgnored) {
  Eigen::VectorXd x_true = Eigen::VectorXd::Constant(kGrid.size(), 1.0);
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 200, 84);
  Eigen::MatrixXf y = nc.y;
  std::vector<std::uint8_t> valid(y.rows(), 1);
  valid[5] = 0;
  y(5) = 1e20f;
  y(6) = kNaN;
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, y, valid, NonNegativeOptions{}, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(st.excluded_pixels, 2);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
}

}  // namespace
}  // namespace umbra
