// Robust reweighting (estimator/robust.h) on a small Lambertian model: hot
// pixels far outside the noise make a map peak above the detection threshold
// with the plain solve and none after reweighting; on Gaussian data the
// weights barely change the solution.
#include "estimator/robust.h"

#include <cmath>
#include <cstdint>
#include <limits>

#include <gtest/gtest.h>

#include "estimator/detector.h"
#include "estimator/random.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

using testing::Forward;
using testing::Lobe;
using testing::SmallLambertianModel;
using testing::SolveWith;

const Model& TestModel() {
  static const Model model = SmallLambertianModel(EnvGrid{8, 16}, 4, 20, 20, 5);  // 64 texels, 400 pixels
  return model;
}

double MaxAbs(const Eigen::VectorXd& v) { return v.cwiseAbs().maxCoeff(); }

TEST(RobustWeight, HuberAndStudentT) {
  RobustOptions huber;
  EXPECT_EQ(RobustWeight(0.5, huber), 1.0);
  EXPECT_EQ(RobustWeight(-3.0, huber), 1.0);
  EXPECT_DOUBLE_EQ(RobustWeight(-6.0, huber), 0.5);
  EXPECT_EQ(RobustWeight(std::numeric_limits<double>::quiet_NaN(), huber), 0.0);
  RobustOptions t;
  t.loss = RobustLoss::kStudentT;
  t.student_nu = 4;
  EXPECT_DOUBLE_EQ(RobustWeight(1.0, t), 1.0);
  EXPECT_DOUBLE_EQ(RobustWeight(4.0, t), 5.0 / 20.0);
  RobustOptions bad;
  bad.max_iterations = 0;
  EXPECT_FALSE(bad.Check().empty());
}

TEST(RobustSolve, TenHotPixelsOfFiftySigmaMakeNoPeakAfterWeighting) {
  const Model& model = TestModel();
  const int m = model.kept_pixels(), n = model.kept_texels();
  const double sigma = 0.01;
  const Eigen::VectorXd var = Eigen::VectorXd::Constant(m, sigma * sigma);
  const TexelNoise texel_noise(model);
  const Eigen::VectorXd var_dx = texel_noise.Variance(var);
  const double threshold = DetectionThreshold(n, 1e-3);
  const auto solve = [&](const Eigen::VectorXd& dy) { return SolveWith(model, dy); };
  const auto forward = [&](const Eigen::VectorXd& dx) { return Forward(model, dx); };
  for (RobustLoss loss : {RobustLoss::kHuber, RobustLoss::kStudentT}) {
    for (std::uint64_t seed = 1; seed <= 5; ++seed) {
      Random rng(seed, 7);
      Eigen::VectorXd dy(m);
      for (int i = 0; i < m; ++i) dy[i] = sigma * rng.Gaussian();
      for (int h = 0; h < 10; ++h) dy[rng.Below(m)] += 50 * sigma;
      const double plain = MaxAbs(ZScores(solve(dy), var_dx));
      EXPECT_GT(plain, threshold) << "seed " << seed << ": without weighting the hot pixels make a peak";
      RobustOptions options;
      options.loss = loss;
      Eigen::VectorXd dx, w;
      const RobustReport report = RobustSolve(dy, var, solve, forward, options, &dx, &w);
      EXPECT_GE(report.iterations, 1);
      EXPECT_GE(report.downweighted_pixels, 10);
      const double robust = MaxAbs(ZScores(dx, var_dx));
      EXPECT_LT(robust, threshold) << "seed " << seed << " loss " << static_cast<int>(loss) << ": plain " << plain;
      EXPECT_LT(w.minCoeff(), 0.2);
    }
  }
}

TEST(RobustSolve, OnGaussianDataTheWeightsBarelyChangeTheSolution) {
  const Model& model = TestModel();
  const int m = model.kept_pixels();
  const double sigma = 0.01;
  const Eigen::VectorXd var = Eigen::VectorXd::Constant(m, sigma * sigma);
  const auto solve = [&](const Eigen::VectorXd& dy) { return SolveWith(model, dy); };
  const auto forward = [&](const Eigen::VectorXd& dx) { return Forward(model, dx); };
  const Eigen::VectorXd truth = Lobe(model, 20, 2.0, 25.0);
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    Random rng(seed, 9);
    Eigen::VectorXd dy = Forward(model, truth);
    for (int i = 0; i < m; ++i) dy[i] += sigma * rng.Gaussian();
    const Eigen::VectorXd plain = solve(dy);
    Eigen::VectorXd dx;
    RobustSolve(dy, var, solve, forward, RobustOptions{}, &dx);
    EXPECT_LT((dx - plain).norm() / plain.norm(), 0.03) << "seed " << seed;
  }
}

TEST(RobustSolve, NonFinitePixelsAndSizeMismatches) {
  const Model& model = TestModel();
  const int m = model.kept_pixels();
  const auto solve = [&](const Eigen::VectorXd& dy) { return SolveWith(model, dy); };
  const auto forward = [&](const Eigen::VectorXd& dx) { return Forward(model, dx); };
  Eigen::VectorXd dy = Eigen::VectorXd::Zero(m);
  dy[3] = std::numeric_limits<double>::quiet_NaN();
  Eigen::VectorXd dx, w;
  RobustSolve(dy, Eigen::VectorXd::Constant(m, 1e-4), solve, forward, RobustOptions{}, &dx, &w);
  EXPECT_TRUE(dx.allFinite());
  EXPECT_EQ(w[3], 0.0);
  const RobustReport report = RobustSolve(dy, Eigen::VectorXd::Constant(m - 1, 1e-4), solve, forward, {}, &dx);
  EXPECT_EQ(report.iterations, 0);
  EXPECT_TRUE(dx.allFinite());
}

}  // namespace
}  // namespace umbra
