// Per-pixel noise (estimator/pixel_noise.h) on synthetic frames with known
// per-pixel variances: a region with 3x the variance, one outlier frame, a
// global gain ramp, the shrinkage weight, the forgetting-factor update.
#include "estimator/pixel_noise.h"

#include <cmath>
#include <cstdint>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/detector.h"
#include "estimator/random.h"

namespace umbra {
namespace {

// [pixels x frames]: y_ik = gain_k (m_i + sigma_i N(0, 1)), m_i in [0.2, 0.8],
// sigma_i^2 = base_var, times `ratio` for the second half of the pixels.
struct Frames {
  Eigen::MatrixXf y;
  Eigen::VectorXd mean, var;
};

Frames MakeFrames(int pixels, int frames, double base_var, double ratio, std::uint64_t seed,
                  const std::vector<double>& gains = {}) {
  Random rng(seed, 3);
  Frames out;
  out.y.resize(pixels, frames);
  out.mean.resize(pixels);
  out.var.resize(pixels);
  for (int i = 0; i < pixels; ++i) {
    out.mean[i] = 0.2 + 0.6 * rng.Uniform();
    out.var[i] = base_var * (i >= pixels / 2 ? ratio : 1.0);
  }
  for (int k = 0; k < frames; ++k) {
    const double g = gains.empty() ? 1.0 : gains[static_cast<size_t>(k)];
    for (int i = 0; i < pixels; ++i)
      out.y(i, k) = static_cast<float>(g * (out.mean[i] + std::sqrt(out.var[i]) * rng.Gaussian()));
  }
  return out;
}

double MeanOver(const Eigen::VectorXd& v, int begin, int end) { return v.segment(begin, end - begin).mean(); }

TEST(PixelNoise, MadConstantIsExactForTwoAndMatchesTheLargeSampleLimit) {
  EXPECT_DOUBLE_EQ(MadSquaredConstant(2), 0.5);
  // Large K: MAD -> 0.6745 sigma, so E[MAD^2] -> 0.4549.
  EXPECT_NEAR(MadSquaredConstant(201), 0.4549, 0.01);
  // K = 3: MAD = the smaller gap from the middle value; its square is well below 0.4549.
  EXPECT_LT(MadSquaredConstant(3), 0.4);
}

// 3x the variance in half the pixels gives 3x the estimate: within 12% at K = 5
// and 6% at K = 10 and 30 (averaged over 4000 pixels each; prior off so that the raw
// per-pixel estimate is measured). The a y + b model gives the same value to both.
TEST(PixelNoise, PixelsWithThreeTimesTheNoiseGetThreeTimesTheVariance) {
  const int pixels = 8000;
  for (int k : {5, 10, 30}) {
    const Frames data = MakeFrames(pixels, k, 1e-4, 3.0, 100 + k);
    PixelNoiseOptions options;
    options.prior_frames = 0;
    PixelNoise noise(pixels, options);
    noise.Initialise(data.y);
    const Eigen::VectorXd var = noise.Variance();
    const double quiet = MeanOver(var, 0, pixels / 2), loud = MeanOver(var, pixels / 2, pixels);
    const double tolerance = k == 5 ? 0.12 : 0.06;
    EXPECT_NEAR(loud / quiet, 3.0, 3.0 * tolerance) << "K = " << k;
    EXPECT_NEAR(quiet / 1e-4, 1.0, tolerance) << "K = " << k << ": the estimate is unbiased";
    EXPECT_NEAR(noise.DifferenceVariance()[0] / var[0], 1.0 + 1.0 / k, 1e-12);
    EXPECT_NEAR(noise.ReferenceVariance()[0] / var[0], 1.0 / k, 1e-12);

    PixelNoiseModel global(pixels);
    for (int f = 0; f < k; ++f) global.Add(data.y.col(f), {});
    const Eigen::VectorXd gvar = global.Variance();
    EXPECT_LT(MeanOver(gvar, pixels / 2, pixels) / MeanOver(gvar, 0, pixels / 2), 1.2)
        << "the global fit cannot tell the regions apart";
  }
}

TEST(PixelNoise, OneOutlierFrameDoesNotMoveTheEstimateMuch) {
  const int pixels = 4000, k = 10;
  Frames data = MakeFrames(pixels, k, 1e-4, 1.0, 21);
  PixelNoiseOptions options;
  options.prior_frames = 0;
  PixelNoise clean(pixels, options);
  clean.Initialise(data.y);
  Random rng(22, 0);
  for (int i = 0; i < pixels; ++i) data.y(i, 4) += static_cast<float>(0.1 * rng.Gaussian());  // 10 sigma per pixel
  PixelNoise hit(pixels, options);
  hit.Initialise(data.y);
  const double ratio = hit.Variance().mean() / clean.Variance().mean();
  EXPECT_LT(ratio, 1.35) << "one of 10 frames at 100x the variance";
  EXPECT_GT(ratio, 0.95);
  // The sample variance, for contrast, grows about tenfold.
  PixelNoiseModel global(pixels);
  for (int f = 0; f < k; ++f) global.Add(data.y.col(f), {});
  EXPECT_GT(global.Variance().mean() / clean.Variance().mean(), 5.0);
}

TEST(PixelNoise, AGlobalGainRampDoesNotInflateTheVariance) {
  const int pixels = 4000, k = 12;
  std::vector<double> ramp;
  for (int f = 0; f < k; ++f) ramp.push_back(1.0 + 0.02 * f + 0.03 * std::sin(2.0 * f));  // drift plus flicker
  const Frames steady = MakeFrames(pixels, k, 1e-4, 1.0, 31);
  const Frames drifting = MakeFrames(pixels, k, 1e-4, 1.0, 31, ramp);
  PixelNoise a(pixels), b(pixels);
  a.Initialise(steady.y);
  b.Initialise(drifting.y);
  // Frames are compensated to their mean gain, whose noise is mean_gain^2 times the unit-gain one.
  double mean_ramp = 0;
  for (double g : ramp) mean_ramp += g / k;
  EXPECT_NEAR(b.Variance().mean() / (mean_ramp * mean_ramp * a.Variance().mean()), 1.0, 0.03);
  // Gains are recovered relative to their mean.
  for (int f = 0; f < k; ++f) EXPECT_NEAR(b.reference_gains()[f], ramp[f] / mean_ramp, 2e-3) << f;
  // Uncompensated: the ramp's spread (~0.04 * 0.5 per pixel) dwarfs a 0.01 sigma.
  PixelNoiseModel global(pixels);
  for (int f = 0; f < k; ++f) global.Add(drifting.y.col(f), {});
  EXPECT_GT(global.Variance().mean() / a.Variance().mean(), 2.0);
  // Event-free frames at another gain (1.3 times the mean) do not inflate it either: 20 of them
  // at forgetting 0.99 would more than double it if the gain were not divided out.
  const double before = b.Variance().mean();
  Random rng(33, 0);
  for (int t = 0; t < 20; ++t) {
    Eigen::VectorXf y(pixels);
    for (int i = 0; i < pixels; ++i)
      y[i] = static_cast<float>(1.3 * mean_ramp * (drifting.mean[i] + 0.01 * rng.Gaussian()));
    ASSERT_TRUE(b.UpdateEventFree(y));
  }
  EXPECT_NEAR(b.Variance().mean() / before, 1.0, 0.08);
}

// K = 2: the data count as 2 frames, the prior as prior_frames = 4, so the
// shrunk value sits 4/6 of the way from the raw estimate to the prior.
TEST(PixelNoise, ShrinkageAtKTwoPullsTowardsThePriorByTheStatedWeight) {
  const int pixels = 2000;
  const Frames data = MakeFrames(pixels, 2, 1e-4, 1.0, 41);
  PixelNoiseOptions options;
  options.prior_frames = 4;
  PixelNoise noise(pixels, options);
  noise.Initialise(data.y);
  const Eigen::VectorXd var = noise.Variance(), prior = noise.Prior(), raw = noise.raw_variance();
  for (int i = 0; i < pixels; i += 97) {
    const double expected = std::max((2 * raw[i] + 4 * prior[i]) / 6, 1e-3 * 1e-4 * 0.5);
    EXPECT_NEAR(var[i], expected, 1e-12 + 1e-9 * expected) << i;
  }
  // The prior itself is the a y + b fit of a flat-variance scene: about 1e-4 everywhere.
  EXPECT_NEAR(prior.mean() / 1e-4, 1.0, 0.15);
  // Shrinkage makes the K = 2 estimate much less scattered than the raw one.
  const auto rel_sd = [](const Eigen::VectorXd& v) {
    return std::sqrt((v.array() - v.mean()).square().mean()) / v.mean();
  };
  EXPECT_LT(rel_sd(var), 0.45 * rel_sd(raw));
}

TEST(PixelNoise, EventFreeFramesTrackAChangeOfNoiseWithTheForgettingFactor) {
  const int pixels = 2000, k = 5;
  const Frames data = MakeFrames(pixels, k, 1e-4, 1.0, 51);
  PixelNoiseOptions options;
  options.forgetting = 0.9;
  options.prior_frames = 0;
  PixelNoise noise(pixels, options);
  EXPECT_FALSE(noise.UpdateEventFree(data.y.col(0)));
  EXPECT_TRUE(std::isinf(noise.Variance()[0]));
  EXPECT_TRUE(std::isinf(noise.DifferenceVariance()[0]));
  EXPECT_TRUE(std::isinf(noise.ReferenceVariance()[0]));
  noise.Initialise(data.y);
  // The noise doubles; after many frames the estimate follows (the clip lets
  // it grow by at most clip_sigma^2 per frame, so it gets there).
  Random rng(52, 0);
  for (int t = 0; t < 80; ++t) {
    Eigen::VectorXf y(pixels);
    for (int i = 0; i < pixels; ++i)
      y[i] = static_cast<float>(noise.reference()[i] + std::sqrt(2e-4 * (1 + 1.0 / k)) * rng.Gaussian());
    ASSERT_TRUE(noise.UpdateEventFree(y));
  }
  EXPECT_NEAR(noise.Variance().mean() / 2e-4, 1.0, 0.1);
  EXPECT_NEAR(noise.effective_frames()[0], 10.0, 0.1);  // 1 / (1 - 0.9)
  EXPECT_FALSE(noise.UpdateEventFree(Eigen::VectorXf::Zero(3)));
}

TEST(PixelNoise, BadSetupThrows) {
  EXPECT_THROW(PixelNoise(0), std::invalid_argument);
  PixelNoiseOptions bad;
  bad.forgetting = 0;
  EXPECT_THROW(PixelNoise(10, bad), std::invalid_argument);
  PixelNoise noise(10);
  EXPECT_THROW(noise.Initialise(Eigen::MatrixXf::Zero(10, 1)), std::invalid_argument);
  EXPECT_THROW(noise.Initialise(Eigen::MatrixXf::Zero(9, 3)), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
