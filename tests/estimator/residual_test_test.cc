// The residual test (estimator/residual_test.h) on a small Lambertian model
// with a 20 x 20 image: a change of the environment (dy = A dx + noise) is
// explained; a compact image-space blob, not in the span of A, is flagged
// with its region; the expected chi2 matches noise-only frames.
#include "estimator/residual_test.h"

#include <cmath>
#include <cstdint>
#include <limits>

#include <gtest/gtest.h>

#include "estimator/random.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

using testing::Forward;
using testing::Lobe;
using testing::SmallLambertianModel;
using testing::SolveWith;

constexpr int kSide = 20;
constexpr double kSigma = 0.01;

const Model& TestModel() {
  static const Model model = SmallLambertianModel(EnvGrid{8, 16}, 4, kSide, kSide, 5);
  return model;
}

Eigen::VectorXd Noise(int m, std::uint64_t seed) {
  Random rng(seed, 11);
  Eigen::VectorXd n(m);
  for (int i = 0; i < m; ++i) n[i] = kSigma * rng.Gaussian();
  return n;
}

ResidualResult TestFrame(const Eigen::VectorXd& dy, const ResidualDof& dof, const ResidualTestOptions& options = {}) {
  const Model& model = TestModel();
  const Eigen::VectorXd y_hat = Forward(model, SolveWith(model, dy));
  return TestResidual(dy, y_hat, Eigen::VectorXd::Constant(dy.size(), kSigma * kSigma), dof.expected_chi2,
                      model.transport.kept_pixels, kSide, kSide, options);
}

TEST(ResidualTest, ExpectedChi2MatchesNoiseOnlyFrames) {
  const Model& model = TestModel();
  const ResidualDof dof = ResidualDegreesOfFreedom(model.transport.A[0], model.systems[0].factor);
  EXPECT_GT(dof.effective_dof, 1);
  EXPECT_LT(dof.effective_dof, model.kept_texels());
  double mean = 0;
  const int frames = 300;
  for (int f = 0; f < frames; ++f) mean += TestFrame(Noise(model.kept_pixels(), 1000 + f), dof).chi2 / frames;
  // The mean of 300 chi2 values with nu ~ 370 has a standard error of ~0.4%.
  EXPECT_NEAR(mean / dof.expected_chi2, 1.0, 0.02) << "expected " << dof.expected_chi2;
  EXPECT_THROW(ResidualDegreesOfFreedom(model.transport.A[0].leftCols(3), model.systems[0].factor),
               std::invalid_argument);
}

TEST(ResidualTest, AnEnvironmentChangeIsExplained) {
  const Model& model = TestModel();
  const ResidualDof dof = ResidualDegreesOfFreedom(model.transport.A[0], model.systems[0].factor);
  int flagged = 0;
  for (std::uint64_t seed = 1; seed <= 40; ++seed) {
    const Eigen::VectorXd change = Forward(model, Lobe(model, static_cast<int>(seed % 64), 1.0, 25.0));
    // A large change: its own chi2 is many times the noise's, so leaving much of it unexplained would show.
    EXPECT_GT(change.squaredNorm() / (kSigma * kSigma), 5 * dof.expected_chi2) << "seed " << seed;
    const ResidualResult r = TestFrame(change + Noise(model.kept_pixels(), seed), dof);
    EXPECT_EQ(r.pixels_used, model.kept_pixels());
    flagged += r.unexplained ? 1 : 0;
    EXPECT_LT(r.score, 3.5) << "seed " << seed << ": ratio " << r.ratio;
  }
  EXPECT_EQ(flagged, 0);
}

// A 4 x 4 block at (u, v) = (12..15, 5..8) brightens by 6 sigma: no
// environment makes one compact patch of independently oriented pixels
// brighter, so most of it stays in the residual.
TEST(ResidualTest, ACompactImageBlobIsFlaggedWithItsRegion) {
  const Model& model = TestModel();
  const ResidualDof dof = ResidualDegreesOfFreedom(model.transport.A[0], model.systems[0].factor);
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    Eigen::VectorXd dy = Noise(model.kept_pixels(), 50 + seed);
    for (int v = 5; v <= 8; ++v)
      for (int u = 12; u <= 15; ++u) dy[v * kSide + u] += 6 * kSigma;
    const ResidualResult r = TestFrame(dy, dof);
    EXPECT_TRUE(r.unexplained) << "seed " << seed << ": ratio " << r.ratio << " threshold " << r.threshold_ratio;
    EXPECT_GT(r.score, 5);
    ASSERT_FALSE(r.regions.empty()) << "seed " << seed;
    const ResidualRegion& top = r.regions.front();
    EXPECT_GE(top.u_min, 11);
    EXPECT_LE(top.u_max, 16);
    EXPECT_GE(top.v_min, 4);
    EXPECT_LE(top.v_max, 9);
    EXPECT_GE(top.pixels, 8);
    EXPECT_NEAR(top.centroid_u, 13.5, 1.0);
    EXPECT_NEAR(top.centroid_v, 6.5, 1.0);
  }
}

TEST(ResidualTest, HeavierTailsWidenTheThresholdAndBadInputIsHarmless) {
  const Model& model = TestModel();
  const ResidualDof dof = ResidualDegreesOfFreedom(model.transport.A[0], model.systems[0].factor);
  const Eigen::VectorXd dy = Noise(model.kept_pixels(), 3);
  ResidualTestOptions heavy;
  heavy.kurtosis = 5.5;
  const ResidualResult gaussian = TestFrame(dy, dof), wide = TestFrame(dy, dof, heavy);
  EXPECT_NEAR((wide.threshold_ratio - 1) / (gaussian.threshold_ratio - 1), 1.5, 1e-9);  // sqrt((5.5 - 1) / 2)
  Eigen::VectorXd with_nan = dy;
  with_nan[7] = std::numeric_limits<double>::quiet_NaN();
  const ResidualResult r = TestFrame(with_nan, dof);
  EXPECT_EQ(r.pixels_used, model.kept_pixels() - 1);
  EXPECT_TRUE(std::isfinite(r.chi2));
  const ResidualResult mismatch = TestResidual(dy, dy.head(5), dy, 100, model.transport.kept_pixels, kSide, kSide);
  EXPECT_EQ(mismatch.pixels_used, 0);
  EXPECT_FALSE(mismatch.unexplained);
}

}  // namespace
}  // namespace umbra
