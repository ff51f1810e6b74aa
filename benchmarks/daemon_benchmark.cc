// umbrad's per-frame latency and replay throughput on the demo
// model (32 x 64 env, 128 x 128 model image, built from scenes/demo once and
// cached in the build tree) and the bundled recordings/demo/walk frames
// (256 x 256 8-bit): preprocess (decode is excluded: frames are decoded
// once up front) + differential solve + temporal filter + detection, the
// way CameraPipeline::Process runs them. Replay/Walk measures the whole
// `umbra replay` path, PNG decoding and output files included.
#include <filesystem>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>
#include <spdlog/spdlog.h>

#include "daemon/config.h"
#include "daemon/pipeline.h"
#include "daemon/pipeline/calibrate.h"
#include "cli/replay.h"
#include "estimator/near_field.h"
#include "estimator/random.h"
#include "io/exr_io.h"
#include "io/model_file.h"
#include "io/model_images.h"
#include "io/recording.h"
#include "io/scene_file.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

fs::path SourceDir() {
  const char* s = std::getenv("UMBRA_SOURCE_DIR");
  return s ? fs::path(s) : fs::path(UMBRA_SOURCE_DIR_DEFAULT);
}

const std::string& DemoModelPath() {
  static const std::string path = [] {
    CameraConfig c;
    c.name = "bench";
    c.scene = (SourceDir() / "scenes/demo/scene.yaml").string();
    c.model = (fs::path(UMBRA_BINARY_DIR_DEFAULT) / "benchmarks" / "demo.model").string();
    LoadOrBuildModel(c, fs::path(c.model).parent_path().string(), {});
    return c.model;
  }();
  return path;
}

std::vector<SourceFrame> WalkFrames() {
  RecordingReader reader = RecordingReader::Open((SourceDir() / "recordings/demo/walk").string());
  std::vector<SourceFrame> frames;
  Frame f;
  while (reader.Next(&f)) {
    SourceFrame s;
    s.image = f.image;
    s.index = f.index;
    s.timestamp_s = f.timestamp;
    s.name = f.source;
    frames.push_back(s);
  }
  return frames;
}

void BM_DaemonFrame(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  CameraConfig camera;
  camera.name = "bench";
  camera.filter.kind = state.range(0) == 0 ? FilterOptions::Kind::kNone : FilterOptions::Kind::kKalman;
  // Arg 2: 1 = the coarse scale on (the default, detection.coarse_smoothing_deg 20), 0 = the fine scale alone.
  if (state.range(1) == 0) camera.coarse_smoothing_deg = 0;
  const std::vector<SourceFrame> frames = WalkFrames();
  CameraPipeline pipeline(camera, LoadModel(DemoModelPath()));
  pipeline.set_fps(25);
  long index = 0;
  // The reference first (not timed).
  for (int i = 0; i < camera.reference_frames; ++i) {
    SourceFrame f = frames[i];
    f.index = index;
    f.timestamp_s = index++ / 25.0;
    pipeline.Process(f);
  }
  size_t next = camera.reference_frames;
  double solve_ms = 0;
  long n = 0;
  for (auto _ : state) {
    SourceFrame f = frames[next];
    next = next + 1 < frames.size() ? next + 1 : camera.reference_frames;
    f.index = index;
    f.timestamp_s = index++ / 25.0;
    const FrameResult r = pipeline.Process(f);
    benchmark::DoNotOptimize(r.map.data());
    solve_ms += r.solve_ms;
    ++n;
  }
  state.counters["solve_ms"] = solve_ms / std::max(1L, n);
  state.counters["texels"] = pipeline.model().kept_texels();
  state.counters["pixels"] = pipeline.model().kept_pixels();
  state.SetLabel(std::string(FilterKindName(camera.filter.kind)) + " filter, " +
                 (camera.coarse_smoothing_deg > 0 ? "two scales" : "fine scale only") +
                 ", 32x64 env, 128x128 model image, 256x256 8-bit frames");
}
BENCHMARK(BM_DaemonFrame)
    ->Args({0, 1})
    ->Args({1, 1})
    ->Args({0, 0})
    ->Args({1, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_ReplayWalk(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const fs::path out = fs::temp_directory_path() / "umbra_bench_replay";
  ReplaySummary s;
  for (auto _ : state) {
    fs::remove_all(out);
    ReplayOptions o;
    o.model_or_config = DemoModelPath();
    o.recording = (SourceDir() / "recordings/demo/walk").string();
    o.output_dir = out.string();
    s = RunReplay(o);
  }
  state.counters["frames"] = s.frames;
  state.counters["fps"] = s.fps;
  state.counters["frame_ms_p50"] = s.frame_ms_p50;
  state.counters["frame_ms_p99"] = s.frame_ms_p99;
  state.SetLabel("umbra replay of recordings/demo/walk: decode + pipeline + event log + maps");
}
BENCHMARK(BM_ReplayWalk)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

// The near-field fit of one event frame (docs/NEAR_FIELD.md) on the demo
// model: a capsule's predicted change at 2.6 m plus Gaussian noise at the
// walk's level (sigma 0.005), the environment the bundled truth_env.exr
// (the fit's cost does not depend on what it finds), seeded 10 degrees off.
// Both cores (the fit's grids and its two simplex starts run on TBB).
void BM_NearFieldFit(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);
  const Model model = LoadModel(DemoModelPath());
  const Scene scene = LoadScene((SourceDir() / "scenes/demo/scene.yaml").string());
  NearFieldModel near(model, scene);
  const Eigen::MatrixXd x = EnvImageToKept(model.transport, ReadExr((SourceDir() / "recordings/demo/truth_env.exr").string()));
  near.SetEnvironment((0.2126 * x.col(0) + 0.7152 * x.col(1) + 0.0722 * x.col(2)) * 2.4);
  Eigen::MatrixXf dy = near.Predict(2.5, 0.7);
  Random rng(1, 1);
  for (int i = 0; i < dy.rows(); ++i) dy(i, 0) += static_cast<float>(0.005 * rng.Gaussian());
  const Eigen::VectorXd w = Eigen::VectorXd::Constant(dy.rows(), 1 / (0.005 * 0.005));
  NearFieldFit fit;
  for (auto _ : state) {
    fit = near.Fit(dy, w, 25.6);
    benchmark::DoNotOptimize(fit.z_near);
  }
  state.counters["predictions"] = fit.evaluations;
  state.counters["distance_m"] = fit.distance_m;
  state.counters["azimuth_deg"] = fit.azimuth_deg;
  state.SetLabel("near-field fit, 128x128 model image x 4 footprint points, 32x64 env, truth (2.5, 0.7) m: 2.60 m, 15.6 deg");
}
BENCHMARK(BM_NearFieldFit)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

// The empirical null's per-frame cost (daemon/pipeline/calibrate.h) at the
// demo's 1088 kept texels, once it applies: one null map added (its texel
// sums, the median sd) and one map standardised, as the pipeline does on an
// event-free frame. To compare with the solve (BM_DaemonFrame's solve_ms).
void BM_EmpiricalNull(benchmark::State& state) {
  constexpr int kTexels = 1088;
  CalibrationStage stage(kTexels, NullCalibrationOptions{}, true, /*guard_frames=*/0);
  Random rng(5, 1);
  auto map = [&] {
    Eigen::VectorXd v(kTexels);
    for (int i = 0; i < kTexels; ++i) v[i] = 0.3 * rng.Gaussian();
    return v;
  };
  const Eigen::VectorXd variance = Eigen::VectorXd::Ones(kTexels);
  for (int t = 0; t < 100; ++t) stage.AddFrame(map(), variance, false);
  if (!stage.standardising()) state.SkipWithError("the empirical null did not apply after 100 maps");
  const Eigen::VectorXd frame = map();
  for (auto _ : state) {
    stage.AddFrame(frame, variance, false);
    Eigen::VectorXd v = frame, var = variance;
    stage.Standardise(&v, &var);
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_EmpiricalNull)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace umbra
