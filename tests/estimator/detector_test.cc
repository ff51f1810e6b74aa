// Noise propagation, temporal integration, blob detection and event tracking
// (estimator/detector.h), on synthetic data with known answers:
//   var(y) = a mean + b from Poisson + Gaussian frames; Var(G dy) against the
//   exact sum and a Monte Carlo estimate through the real solve; 1/W and the
//   Kalman steady state; false-alarm rates; blobs across azimuth 0/360 and
//   the poles; the tracker's start / update / end rules.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <limits>
#include <numeric>
#include <vector>

#include <Eigen/Cholesky>
#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/detector.h"
#include "estimator/equirect.h"
#include "estimator/model.h"
#include "estimator/random.h"
#include "estimator/scene.h"
#include "estimator/transport.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool AllNotNaN(const Eigen::VectorXd& v) {
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (std::isnan(v[i])) return false;
  return true;
}

// A small Lambertian model on one row of `pixels` pixels (tests/estimator/small_model.h).
Model SmallModel(const EnvGrid& grid, int kept_rows, int pixels, std::uint64_t seed) {
  return ::umbra::testing::SmallLambertianModel(grid, kept_rows, pixels, 1, seed);
}

// ---------------------------------------------------------------------------
// PixelNoiseModel

struct NoiseFrames {
  Eigen::VectorXd mean;
  std::vector<Eigen::VectorXf> frames;
};

// y = a Poisson(mean / a) + N(0, b): var(y) = a mean + b.
NoiseFrames PoissonGaussianFrames(int pixels, int frames, double a, double b, std::uint64_t seed) {
  Random rng(seed, 1);
  NoiseFrames out;
  out.mean.resize(pixels);
  for (int i = 0; i < pixels; ++i) out.mean[i] = 0.01 + 0.94 * rng.Uniform();
  for (int f = 0; f < frames; ++f) {
    Eigen::VectorXf y(pixels);
    for (int i = 0; i < pixels; ++i)
      y[i] = static_cast<float>(a * rng.Poisson(out.mean[i] / a) + std::sqrt(b) * rng.Gaussian());
    out.frames.push_back(y);
  }
  return out;
}

TEST(PixelNoiseModel, RecoversShotAndReadNoiseFromPoissonGaussianFrames) {
  const double a = 5e-4, b = 1e-4;  // 2000 electrons at full scale, read noise 0.01
  const int pixels = 16384;
  const NoiseFrames data = PoissonGaussianFrames(pixels, 40, a, b, 7);
  PixelNoiseModel model(pixels);
  EXPECT_FALSE(model.fitted());
  for (const Eigen::VectorXf& y : data.frames) model.Add(y, {});
  EXPECT_EQ(model.frames(), 40);
  ASSERT_TRUE(model.fitted());
  EXPECT_NEAR(model.slope() / a, 1.0, 0.05) << "slope " << model.slope() << ", true " << a;
  EXPECT_NEAR(model.offset() / b, 1.0, 0.05) << "offset " << model.offset() << ", true " << b;
  const Eigen::VectorXd var = model.Variance();
  ASSERT_EQ(var.size(), pixels);
  double worst = 0;
  for (int i = 0; i < pixels; ++i) worst = std::max(worst, std::abs(var[i] / (a * data.mean[i] + b) - 1.0));
  EXPECT_LT(worst, 0.08) << "worst relative error of the per-pixel variance";
}

TEST(PixelNoiseModel, HotPixelsMaskedSamplesAndNaNsDoNotDominateTheFit) {
  const double a = 5e-4, b = 1e-4;
  const int pixels = 16384;
  NoiseFrames data = PoissonGaussianFrames(pixels, 40, a, b, 11);
  Random rng(12, 2);
  PixelNoiseModel model(pixels);
  for (size_t f = 0; f < data.frames.size(); ++f) {
    Eigen::VectorXf& y = data.frames[f];
    std::vector<std::uint8_t> valid(pixels, 1);
    for (int i = 0; i < pixels; ++i) {
      if (i % 97 == 0) y[i] += static_cast<float>(0.1 * rng.Gaussian());  // ~1% hot pixels, 100x the variance
      if (i % 53 == 0 && f % 3 == 0) y[i] = 1e6f;                         // flagged saturated: must be skipped
      if (i % 53 == 0 && f % 3 == 0) valid[i] = 0;
      if (i % 211 == 0 && f == 5) y[i] = std::numeric_limits<float>::quiet_NaN();
    }
    model.Add(y, valid);
  }
  ASSERT_TRUE(model.fitted());
  EXPECT_NEAR(model.slope() / a, 1.0, 0.05) << "slope " << model.slope();
  EXPECT_NEAR(model.offset() / b, 1.0, 0.05) << "offset " << model.offset();
  EXPECT_EQ(model.counts()[53], 40 - 14);  // frames 0, 3, ..., 39 skipped
  EXPECT_TRUE(AllNotNaN(model.Variance()));
  EXPECT_TRUE(model.mean().allFinite());
}

TEST(PixelNoiseModel, WithoutEnoughFramesNothingIsDetectableAndBadFramesAreRejected) {
  PixelNoiseModel model(100);
  Eigen::VectorXf y = Eigen::VectorXf::Constant(100, 0.5f);
  model.Add(y, {});
  EXPECT_FALSE(model.fitted());
  const Eigen::VectorXd var = model.Variance();
  ASSERT_EQ(var.size(), 100);
  EXPECT_TRUE(std::isinf(var[0]) && var[0] > 0);
  model.Add(Eigen::VectorXf::Zero(99), {});                 // wrong size
  model.Add(y, std::vector<std::uint8_t>(7, 1));            // wrong mask size
  EXPECT_EQ(model.rejected_frames(), 2);
  EXPECT_EQ(model.frames(), 1);
  model.Add(y, {});
  ASSERT_TRUE(model.fitted());  // noise-free frames: a = b = 0, floored variance
  EXPECT_EQ(model.slope(), 0);
  EXPECT_EQ(model.offset(), 0);
  EXPECT_TRUE(model.Variance().allFinite());
  EXPECT_GT(model.Variance().minCoeff(), 0);
  model.Reset();
  EXPECT_EQ(model.frames(), 0);
  EXPECT_FALSE(model.fitted());
}

// ---------------------------------------------------------------------------
// TexelNoise

TEST(TexelNoise, MatchesTheExactPropagatedVariance) {
  const EnvGrid grid{8, 16};
  const Model model = SmallModel(grid, 5, 300, 21);
  const TexelNoise noise(model);
  const int n = model.kept_texels(), m = model.kept_pixels();
  EXPECT_EQ(noise.texels(), n);
  EXPECT_EQ(noise.pixels(), m);
  EXPECT_EQ(noise.bytes(), static_cast<std::size_t>(n) * m * sizeof(std::uint16_t));  // bfloat16

  // G = B^-1 A^T in double, independently of the factor.
  const Eigen::MatrixXd G = model.systems[0].B.llt().solve(model.transport.A[0].cast<double>().transpose());
  Random rng(22, 0);
  Eigen::VectorXd pixel_var(m);
  for (int i = 0; i < m; ++i) pixel_var[i] = 1e-5 * (0.2 + rng.Uniform());
  const Eigen::VectorXd want = G.array().square().matrix() * pixel_var;
  const Eigen::VectorXd got = noise.Variance(pixel_var);
  ASSERT_EQ(got.size(), n);
  const double worst = ((got - want).array() / want.array()).abs().maxCoeff();
  // G∘G is held in bfloat16: each entry within 2^-8 (0.39 %) of its value, so
  // a sum of non-negative terms is too; the float sum adds a little.
  EXPECT_LT(worst, 4e-3) << "worst relative error";
  EXPECT_GT(worst, 0) << "not rounded at all: is G∘G still float?";
}

// The propagation of a smoothed map S dx: (S G)∘(S G), correlations between
// texels included, against the product formed densely.
TEST(TexelNoise, SmoothedPropagationMatchesTheDenseProduct) {
  const EnvGrid grid{8, 16};
  const Model model = SmallModel(grid, 5, 300, 23);
  const Eigen::SparseMatrix<double> s = SphereSmoothing(grid, model.transport.kept_texels, 40.0, 2.0);
  ASSERT_GT(s.nonZeros(), 4 * model.kept_texels()) << "a smoothing that smooths";
  const TexelNoise noise(model, s);
  const Eigen::MatrixXd G = model.systems[0].B.llt().solve(model.transport.A[0].cast<double>().transpose());
  const Eigen::MatrixXd SG = Eigen::MatrixXd(s) * G;
  Random rng(24, 0);
  Eigen::VectorXd pixel_var(model.kept_pixels());
  for (Eigen::Index i = 0; i < pixel_var.size(); ++i) pixel_var[i] = 1e-5 * (0.2 + rng.Uniform());
  const Eigen::VectorXd want = SG.array().square().matrix() * pixel_var;
  const Eigen::VectorXd got = noise.Variance(pixel_var);
  ASSERT_EQ(got.size(), want.size());
  EXPECT_LT(((got - want).array() / want.array()).abs().maxCoeff(), 4e-3);  // bfloat16 entries
  // And it is not the unsmoothed one.
  const Eigen::VectorXd plain = TexelNoise(model).Variance(pixel_var);
  EXPECT_GT(((plain - want).array() / want.array()).abs().maxCoeff(), 0.1);
}

// SphereSmoother: Apply() is Matrix() times the map, on a kept set with holes
// (whole rows and single texels missing), at both of the pipeline's scales;
// Matrix() is the Gaussian of the texels' angle, normalised over the kept ones.
TEST(SphereSmoother, ApplyIsTheMatrixAndTheMatrixIsTheNormalisedGaussian) {
  const EnvGrid grid{16, 32};
  std::vector<int> kept;
  Random rng(61, 0);
  for (int t = 0; t < grid.width * grid.height; ++t)
    if (t / grid.width != 3 && t / grid.width < 12 && rng.Uniform() > 0.15) kept.push_back(t);
  const int n = static_cast<int>(kept.size());
  auto direction = [&](int t) {
    const int r = t / grid.width, c = t % grid.width;
    const double th = 0.5 * (grid.ThetaEdge(r) + grid.ThetaEdge(r + 1)), ph = 0.5 * (grid.PhiEdge(c) + grid.PhiEdge(c + 1));
    return Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
  };
  for (const auto& [sigma_deg, cut] : {std::pair{5.0, 3.0}, std::pair{20.0, 2.0}, std::pair{60.0, 3.0}}) {
    const SphereSmoother smoother(grid, kept, sigma_deg, cut);
    const Eigen::SparseMatrix<double> s = smoother.Matrix();
    ASSERT_EQ(s.rows(), n);
    Eigen::VectorXd x(n);
    for (int k = 0; k < n; ++k) x[k] = rng.Uniform() - 0.5;
    const Eigen::VectorXd want = s * x;
    const Eigen::VectorXd got = smoother.Apply(x);
    EXPECT_LT((got - want).cwiseAbs().maxCoeff(), 1e-13) << sigma_deg;
    const Eigen::VectorXd row_sums = s * Eigen::VectorXd::Ones(n);
    EXPECT_LT((row_sums.array() - 1).abs().maxCoeff(), 1e-12) << sigma_deg;
    // Entries in proportion to exp(-a^2 / 2 sigma^2) times the texel's solid angle.
    const double sigma = sigma_deg * kPi / 180;
    const Eigen::MatrixXd dense(s);
    for (int i = 0; i < n; i += 7) {
      const int ti = kept[static_cast<size_t>(i)];
      int ref = -1;
      for (int j = 0; j < n; ++j) {
        const int tj = kept[static_cast<size_t>(j)];
        const double a = std::acos(std::clamp(direction(ti).dot(direction(tj)), -1.0, 1.0));
        const double g = std::exp(-a * a / (2 * sigma * sigma)) * grid.SolidAngle(tj / grid.width);
        if (a < 0.95 * cut * sigma) {
          ASSERT_GT(dense(i, j), 0) << "inside the cut";
          if (ref < 0) ref = j;
          const int tr = kept[static_cast<size_t>(ref)];
          const double ar = std::acos(std::clamp(direction(ti).dot(direction(tr)), -1.0, 1.0));
          const double gr = std::exp(-ar * ar / (2 * sigma * sigma)) * grid.SolidAngle(tr / grid.width);
          EXPECT_NEAR(dense(i, j) / dense(i, ref), g / gr, 1e-9 * g / gr);
        } else if (a > 1.05 * cut * sigma) {
          EXPECT_EQ(dense(i, j), 0) << "outside the cut";
        }
      }
    }
  }
  const SphereSmoother identity(grid, kept, 0.0);
  Eigen::VectorXd x = Eigen::VectorXd::LinSpaced(n, -1, 1);
  EXPECT_EQ(identity.Apply(x), x);
  EXPECT_TRUE(identity.Apply(Eigen::VectorXd::Ones(3)).hasNaN()) << "a wrong size";
  EXPECT_THROW(SphereSmoother(grid, {grid.width * grid.height}, 5.0), std::invalid_argument);
}

TEST(TexelNoise, MatchesMonteCarloVarianceOfTheDifferentialSolve) {
  const EnvGrid grid{8, 16};
  const Model model = SmallModel(grid, 5, 300, 31);
  const TexelNoise noise(model);
  const int n = model.kept_texels(), m = model.kept_pixels();
  Random rng(32, 0);
  Eigen::VectorXd pixel_var(m);
  for (int i = 0; i < m; ++i) pixel_var[i] = 4e-6 * (0.1 + 2.0 * rng.Uniform());  // a*mean + b-like spread
  const Eigen::VectorXd predicted = noise.Variance(pixel_var);

  const int trials = 4000;
  Eigen::VectorXd sum_sq = Eigen::VectorXd::Zero(n);
  Eigen::MatrixXf dy(m, 1);
  Eigen::MatrixXd dx;
  for (int t = 0; t < trials; ++t) {
    for (int i = 0; i < m; ++i) dy(i, 0) = static_cast<float>(std::sqrt(pixel_var[i]) * rng.Gaussian());
    const SolveStatus status = SolveDifferential(model, dy, {}, &dx);
    ASSERT_TRUE(status.ok()) << status.message;
    sum_sq += dx.col(0).array().square().matrix();
  }
  const Eigen::VectorXd measured = sum_sq / trials;
  const double worst = ((measured - predicted).array() / predicted.array()).abs().maxCoeff();
  // Standard error of a variance from 4000 samples: 2.2%.
  EXPECT_LT(worst, 0.10) << "worst relative difference between Monte Carlo and propagated variance";
}

TEST(TexelNoise, BadPixelVariancesGiveInfinityNotNaN) {
  const EnvGrid grid{8, 16};
  const Model model = SmallModel(grid, 5, 120, 41);
  const TexelNoise noise(model);
  Eigen::VectorXd v = Eigen::VectorXd::Constant(model.kept_pixels(), 1e-6);
  v[3] = kNaN;
  v[7] = kInf;
  v[9] = -1;
  Eigen::VectorXd out = noise.Variance(v);
  ASSERT_EQ(out.size(), model.kept_texels());
  EXPECT_TRUE(AllNotNaN(out));
  EXPECT_TRUE(std::isinf(out.maxCoeff()));
  out = noise.Variance(Eigen::VectorXd::Ones(5));  // wrong size
  ASSERT_EQ(out.size(), model.kept_texels());
  EXPECT_TRUE(std::isinf(out.minCoeff()));
  EXPECT_THROW(TexelNoise(model, 1), std::invalid_argument);
}

// Run by hand (--gtest_also_run_disabled_tests): the full-size cost.
TEST(TexelNoise, DISABLED_FullSizeCost) {
  const int n = 1088, m = 16384;
  Random rng(51, 0);
  Transport t;
  t.grid = EnvGrid{32, 64};
  t.image_width = 128;
  t.image_height = 128;
  t.kept_texels.resize(n);
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  t.kept_pixels.resize(m);
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  Eigen::MatrixXf a(m, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) a(i, j) = static_cast<float>(rng.Uniform() * 1e-3);
  t.A.push_back(a);
  Scene scene;
  const Model model = BuildModel(std::move(t), scene);
  const TexelNoise noise(model);
  std::printf("G∘G %d x %d: %.2f s, %.1f MB\n", n, m, noise.build_seconds(), noise.bytes() / 1048576.0);
  const auto start = std::chrono::steady_clock::now();
  const Eigen::VectorXd v = noise.Variance(Eigen::VectorXd::Constant(m, 1e-5));
  std::printf("Variance: %.2f ms\n",
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  EXPECT_TRUE(v.allFinite());
}

// ---------------------------------------------------------------------------
// TemporalFilter

// Mean over texels of mean^2 / variance: 1 when variance() is right (the
// true map is 0, every texel an independent trial).
double NormalisedSquare(const TemporalFilter& filter) {
  const Eigen::VectorXd v = filter.variance();
  return (filter.mean().array().square() / v.array()).mean();
}

TEST(TemporalFilter, SlidingMeanDividesFrameVarianceByWindowButNotCommonVariance) {
  FilterOptions options;
  options.kind = FilterOptions::Kind::kMean;
  options.window = 8;
  TemporalFilter filter(options);
  EXPECT_DOUBLE_EQ(filter.latency_frames(), 3.5);
  const int n = 20000;
  Random rng(61, 0);
  Eigen::VectorXd var_frame(n), var_common = Eigen::VectorXd::Constant(n, 0.3), common(n);
  for (int k = 0; k < n; ++k) {
    var_frame[k] = 0.5 + 1.5 * rng.Uniform();
    common[k] = std::sqrt(var_common[k]) * rng.Gaussian();  // e.g. the reference frame's noise
  }
  Eigen::VectorXd dx(n);
  for (int t = 0; t < 20; ++t) {
    for (int k = 0; k < n; ++k) dx[k] = common[k] + std::sqrt(var_frame[k]) * rng.Gaussian();
    filter.Update(dx, var_frame, var_common);
    if (t == 2) {  // warm-up: 3 frames so far
      const Eigen::VectorXd want = var_frame / 3.0 + var_common;
      EXPECT_LT((filter.variance() - want).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
  const Eigen::VectorXd want = var_frame / 8.0 + var_common;
  EXPECT_LT((filter.variance() - want).cwiseAbs().maxCoeff(), 1e-12);
  // Standard error of the mean of 20000 chi-square(1) values: 1%.
  EXPECT_NEAR(NormalisedSquare(filter), 1.0, 0.06);
}

TEST(TemporalFilter, KalmanVarianceConvergesToTheSteadyStateAndMatchesMonteCarlo) {
  FilterOptions options;
  options.kind = FilterOptions::Kind::kKalman;
  options.process_noise = 0.05;
  TemporalFilter filter(options);
  // p^2 = f p + f with f = 0.05: p = 0.25, K = 0.2, latency (1 - K) / K = 4.
  EXPECT_NEAR(filter.steady_state_gain(), 0.2, 1e-12);
  EXPECT_NEAR(filter.latency_frames(), 4.0, 1e-9);
  const int n = 20000;
  Random rng(71, 0);
  const Eigen::VectorXd var_frame = Eigen::VectorXd::Constant(n, 2.0);
  const Eigen::VectorXd var_common = Eigen::VectorXd::Constant(n, 0.1);
  Eigen::VectorXd common(n), dx(n);
  for (int k = 0; k < n; ++k) common[k] = std::sqrt(var_common[k]) * rng.Gaussian();
  for (int t = 0; t < 200; ++t) {
    for (int k = 0; k < n; ++k) dx[k] = common[k] + std::sqrt(var_frame[k]) * rng.Gaussian();
    filter.Update(dx, var_frame, var_common);
  }
  // Steady state of the actual output variance V = (1-K)^2 V + K^2 R: K R / (2 - K).
  const double want = 0.2 * 2.0 / 1.8 + 0.1;
  EXPECT_NEAR(filter.variance()[0], want, 1e-9);
  EXPECT_NEAR(NormalisedSquare(filter), 1.0, 0.06);
}

// Sum over frames after a noise-free unit step of (1 - response): the mean
// delay of the step response.
double MeasuredStepDelay(FilterOptions options) {
  TemporalFilter filter(options);
  const Eigen::VectorXd var = Eigen::VectorXd::Ones(1), none;
  for (int t = 0; t < 300; ++t) filter.Update(Eigen::VectorXd::Zero(1), var, none);
  double delay = 0;
  for (int t = 0; t < 300; ++t) {
    filter.Update(Eigen::VectorXd::Ones(1), var, none);
    delay += 1.0 - filter.mean()[0];
  }
  return delay;
}

TEST(TemporalFilter, LatencyIsTheMeasuredDelayOfAStep) {
  FilterOptions none;
  none.kind = FilterOptions::Kind::kNone;
  EXPECT_EQ(TemporalFilter(none).latency_frames(), 0.0);
  EXPECT_NEAR(MeasuredStepDelay(none), 0.0, 1e-12);
  for (int window : {1, 4, 8, 15}) {
    FilterOptions mean;
    mean.kind = FilterOptions::Kind::kMean;
    mean.window = window;
    EXPECT_NEAR(MeasuredStepDelay(mean), TemporalFilter(mean).latency_frames(), 1e-9) << "window " << window;
  }
  for (double f : {0.01, 0.05, 0.5}) {
    FilterOptions kalman;
    kalman.kind = FilterOptions::Kind::kKalman;
    kalman.process_noise = f;
    const double latency = TemporalFilter(kalman).latency_frames();
    EXPECT_NEAR(MeasuredStepDelay(kalman), latency, 1e-6 * std::max(1.0, latency)) << "process noise " << f;
  }
}

TEST(TemporalFilter, MissingAndBadObservationsNeverProduceNaN) {
  for (FilterOptions::Kind kind : {FilterOptions::Kind::kNone, FilterOptions::Kind::kMean, FilterOptions::Kind::kKalman}) {
    FilterOptions options;
    options.kind = kind;
    TemporalFilter filter(options);
    Eigen::VectorXd dx(6), var(6), common(6);
    dx << 1, kNaN, 2, 3, kInf, 4;
    var << 1, 1, 0, -1, 1, kNaN;
    common << 0, 0, 0, 0, 0, 0;
    filter.Update(dx, var, common);
    dx << 1, 1, 1, 1, 1, 1;
    var << 1, 1, 1, 1, 1, 1;
    common << 0, kNaN, -2, kInf, 0, 0;
    filter.Update(dx, var, common);
    dx[0] = kNaN;
    filter.Update(dx, var, Eigen::VectorXd());
    EXPECT_TRUE(filter.mean().allFinite()) << static_cast<int>(kind);
    EXPECT_TRUE(AllNotNaN(filter.variance())) << static_cast<int>(kind);
    filter.Update(dx, Eigen::VectorXd::Ones(3), Eigen::VectorXd());  // size mismatch: dropped
    EXPECT_EQ(filter.dropped_frames(), 1);
    EXPECT_EQ(filter.frames(), 3);
  }
  FilterOptions options;
  options.kind = FilterOptions::Kind::kKalman;
  TemporalFilter filter(options);
  Eigen::VectorXd dx(2), var(2);
  dx << 5, kNaN;
  var << 1, 1;
  filter.Update(dx, var, Eigen::VectorXd());
  EXPECT_EQ(filter.mean()[1], 0.0);  // never observed: no estimate
  EXPECT_TRUE(std::isinf(filter.variance()[1]));
  EXPECT_EQ(filter.mean()[0], 5.0);
  options.process_noise = 0;
  EXPECT_THROW(TemporalFilter{options}, std::invalid_argument);
  options.kind = FilterOptions::Kind::kMean;
  options.window = 0;
  EXPECT_THROW(TemporalFilter{options}, std::invalid_argument);
}

// ---------------------------------------------------------------------------
// Detection

std::vector<int> AllTexels(const EnvGrid& grid) {
  std::vector<int> kept(grid.size());
  std::iota(kept.begin(), kept.end(), 0);
  return kept;
}

TEST(DetectionThreshold, IsTheBonferroniTwoSidedGaussianQuantile) {
  EXPECT_NEAR(DetectionThreshold(1, 0.05), 1.959963985, 1e-8);
  EXPECT_NEAR(DetectionThreshold(1000, 1e-3), 4.891638476, 1e-8);
  EXPECT_NEAR(DetectionThreshold(1088, 1e-3), 4.908209243, 1e-8);
  EXPECT_TRUE(std::isinf(DetectionThreshold(10, 0)));
  EXPECT_TRUE(std::isinf(DetectionThreshold(10, kNaN)));
  EXPECT_EQ(DetectionThreshold(10, 1.0), 0.0);
  EXPECT_NEAR(DetectionThreshold(0, 0.05), 1.959963985, 1e-8);
  EXPECT_TRUE(std::isfinite(DetectionThreshold(1088, 1e-300)));
}

TEST(DetectBlobs, FalseAlarmRateOnPureNoiseIsTheSetting) {
  const EnvGrid grid{32, 64};
  std::vector<int> kept;
  for (int t = 0; t < 17 * 64; ++t) kept.push_back(t);  // 1088 texels: the upper hemisphere and a row
  const int n = static_cast<int>(kept.size());
  Random rng(81, 0);
  Eigen::VectorXd variance(n), value(n);
  for (int k = 0; k < n; ++k) variance[k] = 1e-4 * (0.5 + 1.5 * rng.Uniform());
  const Eigen::VectorXd sigma = variance.cwiseSqrt();
  for (double target : {1e-2, 1e-1}) {
    DetectionOptions options;
    options.false_alarm = target;
    const int trials = 20000;
    int alarms = 0;
    for (int t = 0; t < trials; ++t) {
      for (int k = 0; k < n; ++k) value[k] = sigma[k] * rng.Gaussian();
      alarms += DetectBlobs(grid, kept, value, variance, options).empty() ? 0 : 1;
    }
    const double rate = static_cast<double>(alarms) / trials;
    // Bonferroni over independent texels: 1 - (1 - target / n)^n, a hair below target.
    EXPECT_GT(rate, 0.7 * target) << "target " << target << ", measured " << rate;
    EXPECT_LT(rate, 1.3 * target) << "target " << target << ", measured " << rate;
  }
}

TEST(DetectBlobs, ABlobAcrossAzimuthZeroIsOneBlobWithItsCentroidNearZero) {
  const EnvGrid grid{32, 64};
  const std::vector<int> kept = AllTexels(grid);
  Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size()), variance = Eigen::VectorXd::Ones(grid.size());
  for (int r = 14; r <= 17; ++r)
    for (int c : {62, 63, 0, 1}) value[grid.Index(r, c)] = -8;
  for (bool eight : {true, false}) {
    DetectionOptions options;
    options.eight_connected = eight;
    const std::vector<Blob> blobs = DetectBlobs(grid, kept, value, variance, options);
    ASSERT_EQ(blobs.size(), 1u) << "eight_connected " << eight;
    const Blob& b = blobs[0];
    EXPECT_EQ(b.sign, -1);
    EXPECT_EQ(b.texels, 16);
    EXPECT_LT(std::min(b.azimuth_deg, 360.0 - b.azimuth_deg), 0.5) << "azimuth " << b.azimuth_deg;
    EXPECT_GE(b.azimuth_deg, 0.0);
    EXPECT_LT(b.azimuth_deg, 360.0);
    EXPECT_NEAR(b.elevation_deg, 0.0, 0.5);
    EXPECT_NEAR(b.score, 8.0, 1e-12);
    EXPECT_NEAR(b.sum_z, -128.0, 1e-9);
  }
}

TEST(DetectBlobs, NeighboursAcrossThePoleAndDiagonals) {
  const EnvGrid grid{32, 64};
  const std::vector<int> kept = AllTexels(grid);
  const Eigen::VectorXd variance = Eigen::VectorXd::Ones(grid.size());
  DetectionOptions eight, four;
  four.eight_connected = false;
  auto count = [&](const std::vector<std::pair<int, int>>& texels, const DetectionOptions& options) {
    Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size());
    for (auto [r, c] : texels) value[grid.Index(r, c)] = 9;
    return DetectBlobs(grid, kept, value, variance, options).size();
  };
  // Opposite halves of the zenith row meet at the pole.
  EXPECT_EQ(count({{0, 5}, {0, 37}}, four), 1u);
  EXPECT_EQ(count({{31, 60}, {31, 28}}, four), 1u);
  EXPECT_EQ(count({{0, 5}, {0, 38}}, four), 2u);
  EXPECT_EQ(count({{0, 5}, {0, 38}}, eight), 1u);
  EXPECT_EQ(count({{0, 5}, {0, 20}}, eight), 2u);
  // Diagonals, also across azimuth 0.
  EXPECT_EQ(count({{10, 63}, {11, 0}}, eight), 1u);
  EXPECT_EQ(count({{10, 63}, {11, 0}}, four), 2u);
  // Not across the pole for other rows.
  EXPECT_EQ(count({{1, 5}, {1, 37}}, eight), 2u);
  // A pole cap around the whole zenith row: centroid at the zenith.
  Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size());
  for (int c = 0; c < 64; ++c) value[grid.Index(0, c)] = 9;
  const std::vector<Blob> cap = DetectBlobs(grid, kept, value, variance, eight);
  ASSERT_EQ(cap.size(), 1u);
  EXPECT_GT(cap[0].elevation_deg, 89.0);
  EXPECT_TRUE(std::isfinite(cap[0].azimuth_deg));
}

TEST(DetectBlobs, DiscsGiveSignCentroidExtentAndAreSortedByScore) {
  const EnvGrid grid{32, 64};
  const std::vector<int> kept = AllTexels(grid);
  Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size()), variance = Eigen::VectorXd::Constant(grid.size(), 4.0);
  const Eigen::Vector3d dark = AnglesToDirection((90.0 - 30.0) * kPi / 180, 120.0 * kPi / 180);  // az 120, el 30
  const Eigen::Vector3d bright = AnglesToDirection((90.0 + 10.0) * kPi / 180, 300.0 * kPi / 180);  // az 300, el -10
  const double radius = 20.0 * kPi / 180;
  int dark_texels = 0;
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      const Eigen::Vector3d d = grid.CenterDirection(r, c);
      if (std::acos(std::clamp(d.dot(dark), -1.0, 1.0)) < radius) {
        value[grid.Index(r, c)] = -12;  // z = -6, above the ~5.0 threshold
        ++dark_texels;
      }
      if (std::acos(std::clamp(d.dot(bright), -1.0, 1.0)) < 0.5 * radius) value[grid.Index(r, c)] = 20;  // z = 10
    }
  const std::vector<Blob> blobs = DetectBlobs(grid, kept, value, variance, {});
  ASSERT_EQ(blobs.size(), 2u);
  const Blob& b = blobs[0];
  EXPECT_EQ(b.sign, 1);
  EXPECT_NEAR(b.score, 10.0, 1e-12);
  EXPECT_LT(AngularDistanceDeg(b.azimuth_deg, b.elevation_deg, 300, -10), 2.0)
      << b.azimuth_deg << ", " << b.elevation_deg;
  EXPECT_GE(b.extent_deg, 20.0 - 6.0);
  EXPECT_LE(b.extent_deg, 20.0 + 1.0);
  const Blob& d = blobs[1];
  EXPECT_EQ(d.sign, -1);
  EXPECT_NEAR(d.score, 6.0, 1e-12);
  EXPECT_EQ(d.texels, dark_texels);
  EXPECT_LT(AngularDistanceDeg(d.azimuth_deg, d.elevation_deg, 120, 30), 2.0)
      << d.azimuth_deg << ", " << d.elevation_deg;
  EXPECT_GE(d.extent_deg, 40.0 - 6.0) << d.extent_deg;
  EXPECT_LE(d.extent_deg, 40.0 + 1.0) << d.extent_deg;
  const double cap = 2 * kPi * (1 - std::cos(radius));
  EXPECT_NEAR(d.solid_angle_sr / cap, 1.0, 0.15) << d.solid_angle_sr << " sr against a cap of " << cap;
  EXPECT_NEAR(d.sum_z, -6.0 * dark_texels, 1e-9);
}

TEST(DetectBlobs, MinTexelsAndTheTexelSizeFloorOfTheExtent) {
  const EnvGrid grid{32, 64};
  const std::vector<int> kept = AllTexels(grid);
  Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size());
  const Eigen::VectorXd variance = Eigen::VectorXd::Ones(grid.size());
  value[grid.Index(16, 10)] = -9;
  std::vector<Blob> blobs = DetectBlobs(grid, kept, value, variance, {});
  ASSERT_EQ(blobs.size(), 1u);
  EXPECT_NEAR(blobs[0].extent_deg, 180.0 / 32, 1e-9);
  EXPECT_NEAR(blobs[0].azimuth_deg, 10.5 * 360.0 / 64, 1e-9);
  EXPECT_NEAR(blobs[0].elevation_deg, 90.0 - 16.5 * 180.0 / 32, 1e-9);
  EXPECT_EQ(blobs[0].peak_texel, grid.Index(16, 10));
  DetectionOptions options;
  options.min_texels = 2;
  EXPECT_TRUE(DetectBlobs(grid, kept, value, variance, options).empty());
}

TEST(DetectBlobs, NonFiniteValuesAndBadVariancesAreNotDetectable) {
  const EnvGrid grid{8, 16};
  const std::vector<int> kept = AllTexels(grid);
  Eigen::VectorXd value = Eigen::VectorXd::Zero(grid.size()), variance = Eigen::VectorXd::Ones(grid.size());
  value[10] = kNaN;
  value[20] = kInf;
  value[30] = -kInf;
  value[40] = 100;
  variance[40] = 0;
  value[50] = 100;
  variance[50] = -1;
  value[60] = 100;
  variance[60] = kNaN;
  value[70] = 100;
  variance[70] = kInf;
  value[80] = 1e300;
  variance[80] = 1e-300;  // z overflows: still a finite, detectable blob
  const std::vector<Blob> blobs = DetectBlobs(grid, kept, value, variance, {});
  ASSERT_EQ(blobs.size(), 1u);
  EXPECT_EQ(blobs[0].peak_texel, 80);
  EXPECT_TRUE(std::isfinite(blobs[0].score));
  EXPECT_TRUE(std::isfinite(blobs[0].azimuth_deg));
  EXPECT_TRUE(DetectBlobs(grid, kept, value, Eigen::VectorXd::Ones(3), {}).empty());
  const std::vector<int> bad_kept(grid.size(), 100000);  // out of range: ignored
  EXPECT_TRUE(DetectBlobs(grid, bad_kept, value, variance, {}).empty());
  const Eigen::VectorXd z = ZScores(value, variance);
  EXPECT_TRUE(z.allFinite());
  EXPECT_EQ(z[40], 0.0);
}

// ---------------------------------------------------------------------------
// Tracking

TEST(AngularDistanceDeg, GreatCircleAnglesWrapAndPoles) {
  EXPECT_NEAR(AngularDistanceDeg(0, 0, 90, 0), 90.0, 1e-9);
  EXPECT_NEAR(AngularDistanceDeg(359, 0, 1, 0), 2.0, 1e-9);
  EXPECT_NEAR(AngularDistanceDeg(0, 90, 180, 90), 0.0, 1e-9);
  EXPECT_NEAR(AngularDistanceDeg(10, 20, 190, -20), 180.0, 1e-9);
  EXPECT_NEAR(AngularDistanceDeg(0, 0, 0, 1e-7), 1e-7, 1e-12);
  EXPECT_TRUE(std::isinf(AngularDistanceDeg(kNaN, 0, 0, 0)));
}

Blob MakeBlob(double az, double el, int sign, double score = 7) {
  Blob b;
  b.azimuth_deg = az;
  b.elevation_deg = el;
  b.sign = sign;
  b.score = score;
  b.texels = 3;
  b.extent_deg = 10;
  return b;
}

std::vector<TrackEvent> Of(const std::vector<TrackEvent>& events, TrackEvent::Type type) {
  std::vector<TrackEvent> out;
  for (const TrackEvent& e : events)
    if (e.type == type) out.push_back(e);
  return out;
}

TEST(EventTracker, StartsAfterMinFramesUpdatesAndEndsAfterTheGap) {
  TrackerOptions options;  // min_frames 3, event_gap 5, gate 25
  EventTracker tracker(options);
  const double dt = 0.1;
  for (long f = 0; f < 10; ++f) {
    const std::vector<TrackEvent> events =
        tracker.Update(f, f * dt, {MakeBlob(10 + 2.0 * f, 5, -1, f == 6 ? 20 : 7)});
    if (f < 2) {
      EXPECT_TRUE(events.empty()) << "frame " << f;
      EXPECT_FALSE(tracker.active());
      continue;
    }
    ASSERT_EQ(events.size(), 1u) << "frame " << f;
    EXPECT_EQ(events[0].type, f == 2 ? TrackEvent::Type::kStart : TrackEvent::Type::kUpdate) << "frame " << f;
    EXPECT_EQ(events[0].id, 1);
    EXPECT_EQ(events[0].start_frame, 0);
    EXPECT_EQ(events[0].frame, f);
    EXPECT_NEAR(events[0].duration_s, f * dt, 1e-12);
    EXPECT_NEAR(events[0].blob.azimuth_deg, 10 + 2.0 * f, 1e-12);
    EXPECT_TRUE(tracker.active());
  }
  for (long f = 10; f < 20; ++f) {
    const std::vector<TrackEvent> events = tracker.Update(f, f * dt, {});
    if (f < 14) {
      EXPECT_TRUE(events.empty()) << "frame " << f;
      EXPECT_TRUE(tracker.active()) << "frame " << f;
    } else if (f == 14) {  // the 5th frame without a match
      ASSERT_EQ(events.size(), 1u);
      const TrackEvent& e = events[0];
      EXPECT_EQ(e.type, TrackEvent::Type::kEnd);
      EXPECT_EQ(e.id, 1);
      EXPECT_EQ(e.frame, 14);
      EXPECT_EQ(e.last_frame, 9);
      EXPECT_NEAR(e.duration_s, 0.9, 1e-12);  // start to last seen
      EXPECT_NEAR(e.blob.azimuth_deg, 28, 1e-12);
      EXPECT_NEAR(e.peak_score, 20, 1e-12);
      EXPECT_NEAR(e.peak_blob.azimuth_deg, 22, 1e-12);
      EXPECT_FALSE(tracker.active());
    } else {
      EXPECT_TRUE(events.empty());
    }
  }
  EXPECT_EQ(tracker.next_id(), 2);
}

TEST(EventTracker, CandidatesNeedConsecutiveFramesAndUseNoIds) {
  EventTracker tracker({}, 100);
  long f = 0;
  EXPECT_TRUE(tracker.Update(f++, 0, {MakeBlob(50, 0, 1)}).empty());
  EXPECT_TRUE(tracker.Update(f++, 0, {MakeBlob(50, 0, 1)}).empty());
  EXPECT_TRUE(tracker.Update(f++, 0, {}).empty());  // breaks the run
  EXPECT_EQ(tracker.candidates(), 0);
  EXPECT_TRUE(tracker.Update(f++, 0, {MakeBlob(50, 0, 1)}).empty());
  EXPECT_TRUE(tracker.Update(f++, 0, {MakeBlob(50, 0, 1)}).empty());
  EXPECT_EQ(tracker.next_id(), 100);
  const std::vector<TrackEvent> events = tracker.Update(f++, 0, {MakeBlob(50, 0, 1)});
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].type, TrackEvent::Type::kStart);
  EXPECT_EQ(events[0].id, 100);  // first id = first_id
  EXPECT_EQ(events[0].start_frame, 3);
  EXPECT_EQ(tracker.next_id(), 101);
}

TEST(EventTracker, TwoSeparatedBlobsAreTwoEventsWithStableIds) {
  EventTracker tracker;
  std::vector<TrackEvent> starts;
  for (long f = 0; f < 3; ++f) {
    const auto events = tracker.Update(f, f, {MakeBlob(359.0 - f, 0, -1, 9), MakeBlob(180 + f, 20, -1, 5)});
    for (const TrackEvent& e : Of(events, TrackEvent::Type::kStart)) starts.push_back(e);
  }
  ASSERT_EQ(starts.size(), 2u);
  EXPECT_EQ(starts[0].id, 1);
  EXPECT_EQ(starts[1].id, 2);
  const long id_west = std::abs(starts[0].blob.azimuth_deg - 357) < 1e-9 ? starts[0].id : starts[1].id;
  // The blobs' order in the list swaps (by score) and the first crosses azimuth 0: ids follow positions.
  for (long f = 3; f < 8; ++f) {
    const double az_west = std::fmod(357.0 + 2.0 * (f - 2), 360.0);  // 359, 1, 3, ...
    const auto events = tracker.Update(f, f, {MakeBlob(180 + f, 20, -1, 9), MakeBlob(az_west, 0, -1, 5)});
    ASSERT_EQ(events.size(), 2u) << "frame " << f;
    for (const TrackEvent& e : events) {
      EXPECT_EQ(e.type, TrackEvent::Type::kUpdate);
      const bool west = e.id == id_west;
      EXPECT_NEAR(e.blob.elevation_deg, west ? 0 : 20, 1e-12) << "frame " << f << " id " << e.id;
    }
  }
  EXPECT_EQ(tracker.open_events(), 2);
}

TEST(EventTracker, AJumpBeyondTheGateStartsANewEventAndSignsDoNotMix) {
  EventTracker tracker;
  long f = 0;
  for (; f < 5; ++f) tracker.Update(f, f, {MakeBlob(0, 0, -1)});
  ASSERT_TRUE(tracker.active());
  // Same place, opposite sign: not a match (a new candidate), and the
  // negative event misses.
  EXPECT_TRUE(tracker.Update(f, f, {MakeBlob(0, 0, 1)}).empty());
  ++f;
  // Jump by 60 degrees (gate 25): frames 6, 7, 8 make a new event.
  std::vector<TrackEvent> all;
  for (; f < 12; ++f) {
    const auto events = tracker.Update(f, f, {MakeBlob(60, 0, -1)});
    all.insert(all.end(), events.begin(), events.end());
  }
  const auto starts = Of(all, TrackEvent::Type::kStart);
  const auto ends = Of(all, TrackEvent::Type::kEnd);
  const auto updates = Of(all, TrackEvent::Type::kUpdate);
  ASSERT_EQ(starts.size(), 1u);
  EXPECT_EQ(starts[0].id, 2);
  EXPECT_EQ(starts[0].frame, 8);
  EXPECT_EQ(starts[0].start_frame, 6);
  ASSERT_EQ(ends.size(), 1u);
  EXPECT_EQ(ends[0].id, 1);
  EXPECT_EQ(ends[0].frame, 9);  // misses at frames 5..9
  EXPECT_EQ(ends[0].last_frame, 4);
  for (const TrackEvent& e : updates) EXPECT_EQ(e.id, 2);
  EXPECT_EQ(updates.size(), 3u);  // frames 9, 10, 11
  // Within a frame: the end comes before the update.
  std::vector<TrackEvent> frame9;
  for (const TrackEvent& e : all)
    if (e.frame == 9) frame9.push_back(e);
  ASSERT_EQ(frame9.size(), 2u);
  EXPECT_EQ(frame9[0].type, TrackEvent::Type::kEnd);
  EXPECT_EQ(frame9[1].type, TrackEvent::Type::kUpdate);
}

TEST(EventTracker, EndAllClosesEverythingAndIdsKeepIncreasing) {
  EventTracker tracker;
  for (long f = 0; f < 4; ++f) tracker.Update(f, 10.0 + f, {MakeBlob(0, 0, -1), MakeBlob(90, 0, 1), MakeBlob(200, 0, -1)});
  // A candidate that has not started yet.
  tracker.Update(4, 14.0, {MakeBlob(0, 0, -1), MakeBlob(90, 0, 1), MakeBlob(200, 0, -1), MakeBlob(300, -40, 1)});
  EXPECT_EQ(tracker.open_events(), 3);
  EXPECT_EQ(tracker.candidates(), 1);
  const std::vector<TrackEvent> ends = tracker.EndAll(5, 15.0);
  ASSERT_EQ(ends.size(), 3u);
  for (size_t i = 0; i < ends.size(); ++i) {
    EXPECT_EQ(ends[i].type, TrackEvent::Type::kEnd);
    EXPECT_EQ(ends[i].id, static_cast<long>(i) + 1);
    EXPECT_EQ(ends[i].frame, 5);
    EXPECT_NEAR(ends[i].duration_s, 4.0, 1e-12);
  }
  EXPECT_FALSE(tracker.active());
  EXPECT_EQ(tracker.candidates(), 0);
  EXPECT_TRUE(tracker.EndAll(6, 16.0).empty());
  TrackerOptions quick;
  quick.min_frames = 1;
  EventTracker instant(quick, 4);
  const auto events = instant.Update(0, 0, {MakeBlob(0, 0, 1)});
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].type, TrackEvent::Type::kStart);
  EXPECT_EQ(events[0].id, 4);
  // After EndAll, the next event takes the next id.
  for (long f = 6; f < 9; ++f) tracker.Update(f, f, {MakeBlob(45, 45, 1)});
  EXPECT_EQ(tracker.next_id(), 5);
}

TEST(EventTracker, NonFiniteInputsAreIgnoredAndBadOptionsRefused) {
  EventTracker tracker;
  Blob bad = MakeBlob(kNaN, 0, -1);
  Blob no_sign = MakeBlob(10, 0, 0);
  for (long f = 0; f < 5; ++f) EXPECT_TRUE(tracker.Update(f, f, {bad, no_sign}).empty());
  EXPECT_EQ(tracker.candidates(), 0);
  for (long f = 5; f < 8; ++f) tracker.Update(f, f == 6 ? kNaN : f, {MakeBlob(10, 0, -1)});
  const auto ends = tracker.EndAll(8, kInf);
  ASSERT_EQ(ends.size(), 1u);
  EXPECT_TRUE(std::isfinite(ends[0].time_s));
  EXPECT_NEAR(ends[0].time_s, 7.0, 1e-12);
  EXPECT_NEAR(ends[0].duration_s, 2.0, 1e-12);
  TrackerOptions options;
  options.min_frames = 0;
  EXPECT_THROW(EventTracker{options}, std::invalid_argument);
  options = {};
  options.gate_deg = kNaN;
  EXPECT_THROW(EventTracker{options}, std::invalid_argument);
  EXPECT_EQ(TrackEventTypeName(TrackEvent::Type::kEnd), std::string("end"));
}

}  // namespace
}  // namespace umbra
