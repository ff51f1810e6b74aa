// The per-frame solves at the default size: a 32 x 64 env map with its upper
// hemisphere kept (rows 0..15, 1024 texels) and a 128 x 128 model image
// (16384 pixels). The transport is synthesised, not traced: the solve's cost
// depends only on the shapes. The differential solve streams A (64 MiB of
// float32) once per frame, so its floor is A's bytes at the machine's
// streaming bandwidth (measured on the 2-core dev machine: ~55 GB/s, ~1.2 ms); "fraction_of_55GBps"
// says how close a solve comes to it.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#include <spdlog/spdlog.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/batched_product.h"
#include "estimator/model.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

constexpr int kEnvHeight = 32, kEnvWidth = 64;
constexpr int kImageSize = 128;
constexpr int kKeptRows = kEnvHeight / 2;  // the upper hemisphere
constexpr double kStreamBytesPerSecond = 55e9;

// A: [16384 x 1024] float, in [0, 1e-3]: a Lambertian term max(0, n_p . d_t)
// for a random upper-hemisphere normal per pixel (smooth, ill-conditioned,
// like a real transport) plus uniform noise (so that B is not too singular).
Transport SynthesiseTransport(int env_height = kEnvHeight, int env_width = kEnvWidth, int image_size = kImageSize) {
  Transport t;
  t.grid = EnvGrid{env_height, env_width};
  t.image_width = t.image_height = image_size;
  t.channels = 1;
  t.kept_pixels.resize(static_cast<size_t>(image_size) * image_size);
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  t.kept_texels.resize(static_cast<size_t>(env_height / 2) * env_width);
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);  // the upper hemisphere: rows 0 .. H/2-1
  const auto m = static_cast<Eigen::Index>(t.kept_pixels.size());
  const auto n = static_cast<Eigen::Index>(t.kept_texels.size());
  Eigen::Matrix3Xf dirs(3, n);
  for (Eigen::Index k = 0; k < n; ++k) {
    const int texel = t.kept_texels[k];
    dirs.col(k) = t.grid.CenterDirection(texel / env_width, texel % env_width).cast<float>();
  }
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<float> uniform(0.0f, 1.0f);
  Eigen::Matrix3Xf normals(3, m);
  for (Eigen::Index p = 0; p < m; ++p) {
    const float z = 0.3f + 0.7f * uniform(rng), phi = static_cast<float>(2 * kPi) * uniform(rng);
    const float r = std::sqrt(1 - z * z);
    normals.col(p) << r * std::cos(phi), r * std::sin(phi), z;
  }
  Eigen::MatrixXf a(m, n);
  for (Eigen::Index k = 0; k < n; ++k)
    for (Eigen::Index p = 0; p < m; ++p)
      a(p, k) = 1e-3f * (0.75f * std::max(0.0f, normals.col(p).dot(dirs.col(k))) + 0.25f * uniform(rng));
  t.A.push_back(std::move(a));
  t.stats.pixels_total = t.stats.pixels_kept = static_cast<int>(m);
  t.stats.texels_total = t.grid.size();
  t.stats.texels_kept = static_cast<int>(n);
  t.stats.texels_dropped = t.stats.texels_total - t.stats.texels_kept;
  return t;
}

// Built once per program (about a second: A^T A in double).
const Model& BenchModel() {
  static const Model model = [] {
    spdlog::set_level(spdlog::level::warn);
    Model m;
    m.transport = SynthesiseTransport();
    m.regularization = Regularization{1e-2, 1e-4};
    m.systems.push_back(BuildChannelSystem(m.transport.A[0], m.transport.grid, m.transport.kept_texels,
                                           m.regularization, "benchmark model"));
    m.factor_note = "LLT";
    m.DeriveCompactTransport();
    return m;
  }();
  return model;
}

Eigen::MatrixXf RandomFrame(Eigen::Index rows, Eigen::Index cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.0f, 1e-3f);
  Eigen::MatrixXf y(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) y(i, j) = noise(rng);
  return y;
}

double TransportBytes(const Model& model) {
  return static_cast<double>(model.transport.A[0].size()) * sizeof(float);
}

// frames/s, A's bytes streamed per second and that as a fraction of the floor
// (`bytes`: of the copy of A the solve reads; default the float32 one).
void ReportFrameCounters(benchmark::State& state, const Model& model, double bytes = 0) {
  if (bytes == 0) bytes = TransportBytes(model);
  state.counters["frames/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["A_bytes/s"] = benchmark::Counter(bytes, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["fraction_of_55GBps"] =
      benchmark::Counter(bytes / kStreamBytesPerSecond, benchmark::Counter::kIsIterationInvariantRate);
}

// The stiff-and-large case of docs/STABILITY.md: a 64 x 128 env map (its
// upper hemisphere: 4096 texels) with a 256 x 256 model image (65536
// pixels): A is 1 GiB of float32, B and its factor 128 MiB each. Built once
// when first used (about a minute here: A^T A dominates); the memory and the
// set-up times are reported as counters.
struct LargeCase {
  Model model;
  double build_s = 0, factor_s = 0;
};
const LargeCase& Large() {
  static const LargeCase large = [] {
    spdlog::set_level(spdlog::level::warn);
    LargeCase c;
    const auto t0 = std::chrono::steady_clock::now();
    c.model.transport = SynthesiseTransport(64, 128, 256);
    c.model.regularization = Regularization{1e-2, 1e-4};
    const auto t1 = std::chrono::steady_clock::now();
    c.model.systems.push_back(BuildChannelSystem(c.model.transport.A[0], c.model.transport.grid,
                                                 c.model.transport.kept_texels, c.model.regularization,
                                                 "large benchmark model"));
    const auto t2 = std::chrono::steady_clock::now();
    c.build_s = std::chrono::duration<double>(t1 - t0).count();
    c.factor_s = std::chrono::duration<double>(t2 - t1).count();
    return c;
  }();
  return large;
}

void BM_LargeModelSolve(benchmark::State& state) {
  const LargeCase& c = Large();
  const Model& model = c.model;
  const Eigen::MatrixXf dy = RandomFrame(model.kept_pixels(), 1, 5);
  Eigen::MatrixXd dx;
  SolveStatus status;
  for (auto _ : state) {
    status = SolveDifferential(model, dy, {}, &dx);
    benchmark::DoNotOptimize(dx.data());
  }
  if (!status.ok()) state.SkipWithError(status.message.c_str());
  ReportFrameCounters(state, model);
  state.counters["texels"] = model.kept_texels();
  state.counters["pixels"] = model.kept_pixels();
  state.counters["A_MiB"] = TransportBytes(model) / 1048576.0;
  state.counters["B_and_L_MiB"] = 2.0 * model.kept_texels() * model.kept_texels() * sizeof(double) / 1048576.0;
  state.counters["system_and_factor_s"] = c.factor_s;
  state.counters["condition"] = model.ConditionEstimate();
  state.counters["backward_error"] = status.backward_error;
  state.SetLabel("64x128 env (4096 kept texels), 256x256 model image");
}
BENCHMARK(BM_LargeModelSolve)->UseRealTime()->Unit(benchmark::kMillisecond)->Iterations(20);

// Arg: frame channels (1 = grey, 3 = RGB sharing the grey transport's factor).
void BM_SolveDifferential(benchmark::State& state) {
  const Model& model = BenchModel();
  const Eigen::MatrixXf dy = RandomFrame(model.kept_pixels(), state.range(0), 1);
  Eigen::MatrixXd dx;
  if (!SolveDifferential(model, dy, {}, &dx).ok()) state.SkipWithError("solve failed");
  for (auto _ : state) {
    const SolveStatus status = SolveDifferential(model, dy, {}, &dx);
    benchmark::DoNotOptimize(status.code);
    benchmark::DoNotOptimize(dx.data());
    benchmark::ClobberMemory();
  }
  ReportFrameCounters(state, model);
}
BENCHMARK(BM_SolveDifferential)->ArgName("channels")->Arg(1)->Arg(3)->UseRealTime()->Unit(benchmark::kMillisecond);

// A^T Y for K frames at once (estimator/batched_product.h, what the batched
// replay and, at K = 1, the float solve use). Args: K, threads (1 or 2).
// items_per_second = frames per second of the product alone.
void BM_ReproducibleProduct(benchmark::State& state) {
  const Model& model = BenchModel();
  const Eigen::MatrixXf y = RandomFrame(model.kept_pixels(), static_cast<int>(state.range(0)), 5);
  const bool parallel = state.range(1) > 1;
  Eigen::MatrixXd z;
  for (auto _ : state) {
    ReproducibleTransposeTimes(model.transport.A[0], y, &z, parallel);
    benchmark::DoNotOptimize(z.data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
  const double flops = 2.0 * static_cast<double>(model.transport.A[0].size()) * static_cast<double>(state.range(0));
  state.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_ReproducibleProduct)
    ->ArgNames({"K", "threads"})
    ->Args({1, 1})
    ->Args({8, 1})
    ->Args({32, 1})
    ->Args({128, 1})
    ->Args({128, 2})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

// Arg: 0 = the default solve (A^T y at the precision the model's condition
// picks: float32 for this synthetic model), 1 = without the backward-error
// check, 2 = with A^T y accumulated in double (what an ill-conditioned model
// gets: forced here by lowering the stored rcond below the switch, same
// factor), 3 = A^T y from the 16-bit fixed-point copy of A (what a model
// with condition below 2e4, such as the demo scene, gets), 4 = the same
// without the check.
void BM_SolveDifferentialVariants(benchmark::State& state) {
  static const Model stiff = [] {
    Model m = BenchModel();
    m.systems[0].factor.rcond = 1e-7;
    return m;
  }();
  const Model& model = state.range(0) == 2 ? stiff : BenchModel();
  const Eigen::MatrixXf dy = RandomFrame(model.kept_pixels(), 1, 3);
  SolveOptions options;
  options.check_backward_error = state.range(0) != 1 && state.range(0) != 4;
  const bool fixed = state.range(0) >= 3;
  if (fixed) options.product = ProductPrecision::kFixed16;
  Eigen::MatrixXd dx;
  for (auto _ : state) {
    const SolveStatus status = SolveDifferential(model, dy, {}, &dx, options);
    benchmark::DoNotOptimize(status.code);
    benchmark::DoNotOptimize(dx.data());
  }
  ReportFrameCounters(state, model, fixed ? static_cast<double>(model.compact_a[0].bytes()) : 0);
}
BENCHMARK(BM_SolveDifferentialVariants)
    ->ArgName("variant")
    ->Arg(0)
    ->Arg(1)
    ->Arg(2)
    ->Arg(3)
    ->Arg(4)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

// Args: excluded (saturated) pixels k; method 0 = Woodbury update of the
// prefactored B, 1 = refactor B - A_bad^T A_bad. Both are exact; k = 164 is
// 1% of the 16384 pixels.
void BM_SolveDifferentialExcluded(benchmark::State& state) {
  const Model& model = BenchModel();
  const Eigen::MatrixXf dy = RandomFrame(model.kept_pixels(), 1, 2);
  std::vector<std::uint8_t> valid(model.kept_pixels(), 1);
  const auto excluded = static_cast<int>(state.range(0));
  for (int k = 0; k < excluded; ++k) valid[(k * 1021 + 17) % valid.size()] = 0;
  SolveOptions options;
  if (state.range(1) == 1) options.max_woodbury_rank = 0;
  const Exclusion expected = state.range(1) == 1 ? Exclusion::kRefactor : Exclusion::kWoodbury;
  Eigen::MatrixXd dx;
  const SolveStatus first = SolveDifferential(model, dy, valid, &dx, options);
  if (!first.ok() || first.excluded_pixels != excluded || first.exclusion != expected)
    state.SkipWithError("solve with excluded pixels failed or took another path");
  for (auto _ : state) {
    const SolveStatus status = SolveDifferential(model, dy, valid, &dx, options);
    benchmark::DoNotOptimize(status.code);
    benchmark::DoNotOptimize(dx.data());
    benchmark::ClobberMemory();
  }
  ReportFrameCounters(state, model);
}
BENCHMARK(BM_SolveDifferentialExcluded)
    ->ArgNames({"excluded", "refactor"})
    ->ArgsProduct({{1, 16, 164, 512}, {0, 1}})
    ->UseRealTime()
    ->MinTime(0.2)
    ->Unit(benchmark::kMillisecond);

// The LLT of the 1024 x 1024 system (~8 ms on the 2-core dev machine), with its rcond estimate.
void BM_FactorSpd(benchmark::State& state) {
  const Model& model = BenchModel();
  const Eigen::MatrixXd& B = model.systems[0].B;
  for (auto _ : state) {
    const Factor f = FactorSpd(B, "benchmark");
    benchmark::DoNotOptimize(f.L.data());
  }
  state.counters["N"] = static_cast<double>(B.rows());
}
BENCHMARK(BM_FactorSpd)->UseRealTime()->MinTime(0.2)->Unit(benchmark::kMillisecond);

// The absolute (x >= 0) estimate by ADMM, capped at `max_iterations` (Arg).
void BM_EstimateNonNegative(benchmark::State& state) {
  const Model& model = BenchModel();
  // A sky that is dark but for a few bright patches: many active constraints.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> uniform(0.0f, 1.0f);
  Eigen::VectorXf x_true(model.kept_texels());
  for (Eigen::Index k = 0; k < x_true.size(); ++k) x_true[k] = uniform(rng) < 0.05f ? 10.0f * uniform(rng) : 0.0f;
  Eigen::MatrixXf y = model.transport.A[0] * x_true;
  y += RandomFrame(y.rows(), 1, 4);
  NonNegativeOptions options;
  options.max_iterations = static_cast<int>(state.range(0));
  Eigen::MatrixXd x;
  NonNegativeReport report;
  for (auto _ : state) {
    const SolveStatus status = EstimateNonNegative(model, y, {}, options, &x, &report);
    if (!status.ok()) {
      state.SkipWithError("non-negative estimate failed");
      break;
    }
    benchmark::DoNotOptimize(x.data());
  }
  state.counters["frames/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["admm_iterations"] = report.iterations;
  state.counters["converged"] = report.converged ? 1 : 0;
}
BENCHMARK(BM_EstimateNonNegative)
    ->ArgName("max_iterations")
    ->Arg(200)
    ->UseRealTime()
    ->MinTime(0.2)
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace umbra
