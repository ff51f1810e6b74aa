// Building the ray transport A with Embree + TBB on a small scene: a sphere
// on a white plane, 32 x 32 model pixels, a 16 x 32 env map, 4 samples per
// pixel, 16 per texel; direct only (Arg 0) and with one interreflection
// bounce (Arg 1). rays/s counts every ray traced (primary, occlusion,
// indirect) over the benchmark's wall time.
#include <cstdint>

#include <benchmark/benchmark.h>
#include <spdlog/spdlog.h>

#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

Scene SphereOnPlane(int bounces) {
  Scene scene;
  scene.source = "benchmark";
  Albedo ground;
  ground.constant.setConstant(0.8f);
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, ground, "ground"));
  scene.surfaces.push_back(MakeSphere({0, 0, 0.1}, 0.1, 32, 64, Albedo{}, "ball"));
  scene.camera = MakeLookAtCamera({0, -0.6, 0.5}, {0, 0, 0.05}, 32, 32, 50);
  scene.model.width = scene.model.height = 32;
  scene.model.env_height = 16;
  scene.model.env_width = 32;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  scene.model.bounces = bounces;
  return scene;
}

// Args: interreflection bounces; ray queries (0 = the fast builder with
// coherent native-width packets, 1 = the fast builder with single rays,
// 2 = the original scalar builder kept as the reference), to show what
// packets and the fast builder each buy.
void BM_BuildTransport(benchmark::State& state) {
  spdlog::set_level(spdlog::level::warn);  // BuildTransport logs a summary line per build
  const Scene scene = SphereOnPlane(static_cast<int>(state.range(0)));
  std::uint64_t rays = 0, pixels = 0;
  double builder_seconds = 0;
  int kept_pixels = 0, kept_texels = 0;
  for (auto _ : state) {
    const RayQueries queries[] = {RayQueries::kPackets16, RayQueries::kSingle, RayQueries::kReference};
    const Transport t = BuildTransport(scene, {}, queries[state.range(1)]);
    rays += t.stats.rays;
    pixels += static_cast<std::uint64_t>(t.stats.pixels_total);
    builder_seconds += t.stats.seconds;
    kept_pixels = t.stats.pixels_kept;
    kept_texels = t.stats.texels_kept;
    benchmark::DoNotOptimize(t.A[0].data());
  }
  state.counters["rays/s"] = benchmark::Counter(static_cast<double>(rays), benchmark::Counter::kIsRate);
  state.counters["pixels/s"] = benchmark::Counter(static_cast<double>(pixels), benchmark::Counter::kIsRate);
  // The builder's own measure (TransportStats.rays / TransportStats.seconds).
  state.counters["builder_rays/s"] = builder_seconds > 0 ? static_cast<double>(rays) / builder_seconds : 0.0;
  state.counters["rays/build"] =
      state.iterations() > 0 ? static_cast<double>(rays) / static_cast<double>(state.iterations()) : 0.0;
  state.counters["kept_pixels"] = kept_pixels;
  state.counters["kept_texels"] = kept_texels;
}
BENCHMARK(BM_BuildTransport)
    ->ArgNames({"bounces", "queries"})
    ->Args({0, 0})
    ->Args({0, 1})
    ->Args({0, 2})
    ->Args({1, 0})
    ->Args({1, 1})
    ->Args({1, 2})
    ->Args({3, 0})
    ->UseRealTime()
    ->MinTime(0.2)
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace umbra
