// The per-frame cost of the noise-robust detector pieces at the demo size
// (128 x 128 model pixels, a 32 x 64 env map with rows 0..16 kept: 1088
// texels), next to the plain differential solve they add to:
//   PixelNoise: DifferenceVariance (the per-frame variance) and
//     UpdateEventFree (the forgetting-factor update);
//   RobustSolve with k reweighting passes (each one forward product A dx and
//     one solve; tolerance 0 so that all k run);
//   the residual test: the forward product y_hat = A dx plus TestResidual;
//   TexelNoise::Variance: one re-propagation of the pixel variances;
//   the matched filter S dx of one map at the fine and the coarse scale;
//   NullCalibrator: adding a map's maximum and the threshold lookup, with n
//     maxima stored (a sorted insertion and an O(n) refit per added map).
// The transport is synthesised like solve_benchmark.cc's (a Lambertian term
// plus uniform noise), here with the demo's 1088 kept texels.
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#include <spdlog/spdlog.h>

#include "estimator/bf16_matrix.h"
#include "estimator/conventions.h"
#include "estimator/detector.h"
#include "estimator/equirect.h"
#include "estimator/model.h"
#include "estimator/null_calibration.h"
#include "estimator/pixel_noise.h"
#include "estimator/residual_test.h"
#include "estimator/robust.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

constexpr int kEnvHeight = 32, kEnvWidth = 64, kKeptRows = 17, kImageSize = 128;
constexpr double kSigma = 1e-3;

const Model& DemoSizeModel() {
  static const Model model = [] {
    spdlog::set_level(spdlog::level::warn);
    Model m;
    Transport& t = m.transport;
    t.grid = EnvGrid{kEnvHeight, kEnvWidth};
    t.image_width = t.image_height = kImageSize;
    t.channels = 1;
    t.kept_pixels.resize(static_cast<size_t>(kImageSize) * kImageSize);
    std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
    t.kept_texels.resize(static_cast<size_t>(kKeptRows) * kEnvWidth);
    std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
    const auto rows = static_cast<Eigen::Index>(t.kept_pixels.size());
    const auto cols = static_cast<Eigen::Index>(t.kept_texels.size());
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<float> uniform(0.0f, 1.0f);
    Eigen::MatrixXf a(rows, cols);
    for (Eigen::Index p = 0; p < rows; ++p) {
      const float z = 0.3f + 0.7f * uniform(rng), phi = static_cast<float>(2 * kPi) * uniform(rng);
      const Eigen::Vector3f n(std::sqrt(1 - z * z) * std::cos(phi), std::sqrt(1 - z * z) * std::sin(phi), z);
      for (Eigen::Index k = 0; k < cols; ++k) {
        const int texel = t.kept_texels[static_cast<size_t>(k)];
        const Eigen::Vector3f d = t.grid.CenterDirection(texel / kEnvWidth, texel % kEnvWidth).cast<float>();
        a(p, k) = 1e-3f * (0.75f * std::max(0.0f, n.dot(d)) + 0.25f * uniform(rng));
      }
    }
    t.A.push_back(std::move(a));
    m.regularization = Regularization{1e-2, 1e-4};
    m.systems.push_back(BuildChannelSystem(t.A[0], t.grid, t.kept_texels, m.regularization, "noise benchmark model"));
    m.factor_note = "LLT";
    m.DeriveCompactTransport();
    return m;
  }();
  return model;
}

Eigen::VectorXd Noise(Eigen::Index size, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, kSigma);
  Eigen::VectorXd v(size);
  for (Eigen::Index i = 0; i < size; ++i) v[i] = normal(rng);
  return v;
}

Eigen::VectorXd Solve(const Model& model, const Eigen::VectorXd& dy) {
  Eigen::MatrixXd dx;
  SolveDifferential(model, dy.cast<float>(), {}, &dx);
  return dx.col(0);
}

Eigen::VectorXf Forward(const Model& model, const Eigen::VectorXd& dx) {
  return model.transport.A[0] * dx.cast<float>();  // float32, like the solve's A^T product
}

void FramesPerSecond(benchmark::State& state) {
  state.counters["frames/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_PlainSolve(benchmark::State& state) {
  const Model& model = DemoSizeModel();
  const Eigen::VectorXd dy = Noise(model.kept_pixels(), 1);
  for (auto _ : state) benchmark::DoNotOptimize(Solve(model, dy));
  FramesPerSecond(state);
}
BENCHMARK(BM_PlainSolve)->Unit(benchmark::kMillisecond);

PixelNoise ReferenceNoise(int pixels) {
  Eigen::MatrixXf frames(pixels, 10);
  for (int k = 0; k < 10; ++k) frames.col(k) = (0.5 + Noise(pixels, 10 + k).array()).cast<float>().matrix();
  PixelNoise noise(pixels);
  noise.Initialise(frames);
  return noise;
}

void BM_PixelNoiseVariance(benchmark::State& state) {
  const PixelNoise noise = ReferenceNoise(kImageSize * kImageSize);
  for (auto _ : state) benchmark::DoNotOptimize(noise.DifferenceVariance());
  FramesPerSecond(state);
}
BENCHMARK(BM_PixelNoiseVariance)->Unit(benchmark::kMicrosecond);

// One re-propagation of the pixel variances to the texels (TexelNoise::
// Variance: G∘G, bfloat16, times the variances), which umbrad runs every
// noise.refresh_every event-free frames for each scale. The propagation is
// synthetic (its values do not change the cost): 1088 x 16384, as the demo's.
void BM_TexelNoiseVariance(benchmark::State& state) {
  const Eigen::Index n = kEnvWidth * kKeptRows, m = kImageSize * kImageSize;
  Eigen::MatrixXf block(n, 256);
  Bf16Matrix g(n, m);
  for (Eigen::Index p0 = 0; p0 < m; p0 += 256) {
    block = (1e-3 * (1.0 + Eigen::ArrayXXf::Random(n, 256))).matrix();
    g.SetColumns(p0, block);
  }
  const TexelNoise noise(std::move(g), 0.0);
  const Eigen::VectorXd var = (kSigma * kSigma * (1.0 + Noise(m, 5).array().abs() / kSigma)).matrix();
  for (auto _ : state) benchmark::DoNotOptimize(noise.Variance(var));
  state.counters["MB"] = static_cast<double>(noise.bytes()) / 1048576.0;
  state.counters["GB/s"] = benchmark::Counter(static_cast<double>(noise.bytes()) / 1e9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_TexelNoiseVariance)->Unit(benchmark::kMillisecond);

// The matched filter S dx of one map, per scale: first arg 5 = the fine scale
// (detection.smoothing_deg, cut at 3 sigma), 20 = the coarse one (cut at 2
// sigma, as the pipeline's kCoarseCutSigmas); second arg 1 = SphereSmoother
// (what FilterStage::Update applies), 0 = the same S as a sparse matrix.
void BM_SmoothMap(benchmark::State& state) {
  const Model& model = DemoSizeModel();
  const double sigma = static_cast<double>(state.range(0));
  const Eigen::SparseMatrix<double, Eigen::RowMajor> s =
      SphereSmoothing(model.transport.grid, model.transport.kept_texels, sigma, sigma >= 20 ? 2.0 : 3.0);
  const Eigen::VectorXd x = Noise(model.kept_texels(), 3);
  if (state.range(1) == 1) {  // what FilterStage does: SphereSmoother, the grid's symmetry
    const SphereSmoother smoother(model.transport.grid, model.transport.kept_texels, sigma, sigma >= 20 ? 2.0 : 3.0);
    for (auto _ : state) {
      Eigen::VectorXd d = smoother.Apply(x);
      benchmark::DoNotOptimize(d.data());
    }
  } else {  // the sparse matrix, row by row (what it did before)
    for (auto _ : state) {
      Eigen::VectorXd d = s * x;
      benchmark::DoNotOptimize(d.data());
    }
  }
  state.counters["nonzeros"] = static_cast<double>(s.nonZeros());
}
BENCHMARK(BM_SmoothMap)->Args({5, 0})->Args({5, 1})->Args({20, 0})->Args({20, 1})->Unit(benchmark::kMicrosecond);

void BM_PixelNoiseUpdate(benchmark::State& state) {
  PixelNoise noise = ReferenceNoise(kImageSize * kImageSize);
  const Eigen::VectorXf y = (0.5 + Noise(kImageSize * kImageSize, 99).array()).cast<float>().matrix();
  for (auto _ : state) benchmark::DoNotOptimize(noise.UpdateEventFree(y));
  FramesPerSecond(state);
}
BENCHMARK(BM_PixelNoiseUpdate)->Unit(benchmark::kMicrosecond);

void BM_RobustSolve(benchmark::State& state) {
  const Model& model = DemoSizeModel();
  Eigen::VectorXd dy = Noise(model.kept_pixels(), 2);
  for (int h = 0; h < 10; ++h) dy[h * 1601] += 50 * kSigma;  // a few hot pixels, so the weights do something
  const Eigen::VectorXd var = Eigen::VectorXd::Constant(model.kept_pixels(), kSigma * kSigma);
  RobustOptions options;
  options.max_iterations = static_cast<int>(state.range(0));
  options.tolerance = 0;
  const auto solve = [&](const Eigen::VectorXd& v) { return Solve(model, v); };
  const auto forward = [&](const Eigen::VectorXd& x) { return Forward(model, x).cast<double>().eval(); };
  Eigen::VectorXd dx;
  for (auto _ : state) benchmark::DoNotOptimize(RobustSolve(dy, var, solve, forward, options, &dx));
  FramesPerSecond(state);
}
BENCHMARK(BM_RobustSolve)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

void BM_ResidualTest(benchmark::State& state) {
  const Model& model = DemoSizeModel();
  const Eigen::VectorXd dy = Noise(model.kept_pixels(), 3);
  const Eigen::VectorXd dx = Solve(model, dy);
  const Eigen::VectorXd var = Eigen::VectorXd::Constant(model.kept_pixels(), kSigma * kSigma);
  const double expected = 0.9 * model.kept_pixels();  // its value does not change the cost
  const bool with_forward = state.range(0) != 0;
  const Eigen::VectorXd y_hat = Forward(model, dx).cast<double>();
  for (auto _ : state) {
    const Eigen::VectorXd fitted = with_forward ? Forward(model, dx).cast<double>().eval() : y_hat;
    benchmark::DoNotOptimize(TestResidual(dy, fitted, var, expected, model.transport.kept_pixels, kImageSize,
                                          kImageSize));
  }
  FramesPerSecond(state);
}
// Arg 0: TestResidual alone; 1: with the forward product A dx it needs.
BENCHMARK(BM_ResidualTest)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void BM_NullCalibration(benchmark::State& state) {
  const Model& model = DemoSizeModel();
  NullCalibrationOptions options;
  options.min_fit_samples = 20;
  options.capacity = static_cast<int>(state.range(0));  // n stays fixed: each new maximum replaces the oldest
  NullCalibrator calibrator(model.kept_texels(), options);
  std::mt19937_64 rng(4);
  std::normal_distribution<double> normal(4.0, 0.5);
  for (int64_t i = 0; i < state.range(0); ++i) calibrator.AddMaximum(normal(rng));
  const Eigen::VectorXd z = Noise(model.kept_texels(), 5) / kSigma;
  for (auto _ : state) {
    calibrator.AddScores(z);  // one event-free map: its maximum joins the sample
    benchmark::DoNotOptimize(calibrator.Threshold());
  }
  FramesPerSecond(state);
}
BENCHMARK(BM_NullCalibration)->Arg(30)->Arg(1000)->Arg(30000)->Unit(benchmark::kMicrosecond);

void BM_NullCalibrationLookup(benchmark::State& state) {
  NullCalibrator calibrator(1088);
  for (int i = 0; i < 1000; ++i) calibrator.AddMaximum(4 + 0.001 * i);
  for (auto _ : state) benchmark::DoNotOptimize(calibrator.Threshold());  // cached between additions
  FramesPerSecond(state);
}
BENCHMARK(BM_NullCalibrationLookup)->Unit(benchmark::kNanosecond);

}  // namespace
}  // namespace umbra
