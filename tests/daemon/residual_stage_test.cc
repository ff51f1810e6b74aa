// The residual stage (daemon/pipeline/residual.h): a change the environment
// explains stays explained, a compact change in the image does not, and the
// noise alone (heavy-tailed, with a firefly) raises nothing.
#include "daemon/pipeline/residual.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/random.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

constexpr int kWidth = 48, kHeight = 40;
constexpr double kSigma = 0.01;

class ResidualStageTest : public ::testing::Test {
 protected:
  ResidualStageTest() : model_(testing::SmallLambertianModel(EnvGrid{8, 16}, 4, kWidth, kHeight, 3)) {}

  // Student-t noise (7 dof: kurtosis 6, heavier than the 5.5 measured on
  // path-traced frames) of standard deviation kSigma.
  Eigen::VectorXd Noise(std::uint64_t seed) const {
    Random rng(seed, 1);
    Eigen::VectorXd n(model_.kept_pixels());
    for (Eigen::Index i = 0; i < n.size(); ++i) {
      double chi2 = 0;
      for (int k = 0; k < 7; ++k) {
        const double g = rng.Gaussian();
        chi2 += g * g;
      }
      n[i] = kSigma * std::sqrt(5.0 / 7.0) * rng.Gaussian() / std::sqrt(chi2 / 7);
    }
    return n;
  }

  ResidualCheck Run(const ResidualStage& stage, const Eigen::VectorXd& dy) const {
    const Eigen::MatrixXd dx = testing::SolveWith(model_, dy);
    const std::vector<std::uint8_t> valid(static_cast<size_t>(model_.kept_pixels()), 1);
    return stage.Test(dy.cast<float>(), dx, valid);
  }

  ResidualStage Stage(UnexplainedOptions options = {}) const {
    ResidualStage stage(model_, options);
    stage.SetPixelVariance(Eigen::VectorXd::Constant(model_.kept_pixels(), kSigma * kSigma));
    return stage;
  }

  Model model_;
};

TEST_F(ResidualStageTest, NoiseAloneRaisesNothingAndSkipsTheProduct) {
  const ResidualStage stage = Stage();
  int tested = 0;
  for (std::uint64_t seed = 1; seed <= 100; ++seed) {
    const ResidualCheck c = Run(stage, Noise(seed));
    EXPECT_FALSE(c.unexplained) << "seed " << seed;
    tested += c.tested;
    EXPECT_NEAR(c.q_dy, 1.0, 0.2) << "seed " << seed;
  }
  EXPECT_LE(tested, 5) << "noise frames must seldom need A dx";
}

TEST_F(ResidualStageTest, OneFireflyIsNotARegion) {
  const ResidualStage stage = Stage();
  Eigen::VectorXd dy = Noise(7);
  dy[20 * kWidth + 20] = 30 * kSigma;  // its 3x3 windows reach the region level, the pixel is alone
  const ResidualCheck c = Run(stage, dy);
  EXPECT_TRUE(c.tested);  // dy has a region
  EXPECT_FALSE(c.unexplained);
}

TEST_F(ResidualStageTest, AnEnvironmentChangeIsExplained) {
  const ResidualStage stage = Stage();
  // A strong darkening of a few texels: dy = A dx_true, 40 sigma where the shadow is deepest.
  Eigen::VectorXd dx_true = Eigen::VectorXd::Zero(model_.kept_texels());
  for (int k : {17, 18, 33, 34}) dx_true[k] = -1;
  Eigen::VectorXd change = (model_.transport.A[0].cast<double>() * dx_true);
  change *= 40 * kSigma / change.cwiseAbs().maxCoeff();
  const ResidualCheck c = Run(stage, change + Noise(11));
  EXPECT_TRUE(c.tested) << "a 40-sigma shadow has regions in dy";
  EXPECT_FALSE(c.unexplained) << "explained " << c.explained;
}

TEST_F(ResidualStageTest, ACompactChangeInTheImageIsUnexplainedWithItsRegion) {
  const ResidualStage stage = Stage();
  Eigen::VectorXd dy = Noise(13);
  for (int v = 10; v < 16; ++v)
    for (int u = 30; u < 36; ++u) dy[v * kWidth + u] += 20 * kSigma;  // something bright in view
  const ResidualCheck c = Run(stage, dy);
  ASSERT_TRUE(c.unexplained);
  ASSERT_FALSE(c.regions.empty());
  const ResidualRegion& g = c.regions.front();
  EXPECT_LE(g.u_min, 31);
  EXPECT_GE(g.u_max, 34);
  EXPECT_LE(g.v_min, 11);
  EXPECT_GE(g.v_max, 14);
  EXPECT_NEAR(g.centroid_u, 32.5, 1.5);
  EXPECT_NEAR(g.centroid_v, 12.5, 1.5);
  EXPECT_LT(c.explained, 0.5);
  EXPECT_GT(c.score, 10);
  EXPECT_GT(c.region_ratio, 100);
}

TEST_F(ResidualStageTest, DisabledOrWithoutVariancesTestsNothing) {
  Eigen::VectorXd dy = Noise(17);
  for (int v = 10; v < 16; ++v)
    for (int u = 30; u < 36; ++u) dy[v * kWidth + u] += 20 * kSigma;
  UnexplainedOptions off;
  off.enabled = false;
  EXPECT_FALSE(Run(Stage(off), dy).unexplained);
  const ResidualStage no_variance(model_, UnexplainedOptions{});
  EXPECT_FALSE(Run(no_variance, dy).unexplained);
}

}  // namespace
}  // namespace umbra
