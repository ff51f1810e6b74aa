// `umbra report` end to end, in-process, on a tiny scene the test writes
// (a box on a plane, 16x16 pixels, an 8x16 env, a sky HDRI): three frames
// rendered by `umbra render --sequence`, then a report over a few solvers
// with the lambda sweep, absolute maps, a model sweep and a noise sweep. It
// must exit 0 and write summary.md, results.csv, the plots, the example maps
// and (with --docs) BENCHMARKS.md. Set UMBRA_KEEP_REPORT_TEST to keep the
// scratch directory for a look at the output.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "io/exr_io.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using testing::ReadText;
using testing::UmbraCaptured;

// The scene, sequence and spec of the tiny report, written into `dir`.
void WriteTinyReport(const fs::path& dir) {
  std::ofstream(dir / "box.obj") << "v -0.2 -0.2 0\nv 0.2 -0.2 0\nv 0.2 0.2 0\nv -0.2 0.2 0\n"
                                    "v -0.2 -0.2 0.4\nv 0.2 -0.2 0.4\nv 0.2 0.2 0.4\nv -0.2 0.2 0.4\n"
                                    "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n"
                                    "f 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";
  // 16x16 camera 3 m up, tilted 50 degrees from straight down (the demo's tilt).
  std::ofstream(dir / "scene.yaml")
      << "camera:\n  width: 16\n  height: 16\n  fx: 14.0\n  fy: 14.0\n  cx: 7.5\n  cy: 7.5\n"
         "  R: [[1, 0, 0], [0, -0.64278761, -0.766044443], [0, 0.766044443, -0.64278761]]\n"
         "  t: [0, 0.0, 3.0]\n"
         "model:\n  width: 16\n  height: 16\n  env: {height: 8, width: 16}\n  samples_per_pixel: 2\n"
         "  samples_per_texel: 4\n  bounces: 0\n  seed: 1\n"
         "surfaces:\n  - mesh: box.obj\n    name: box\n    albedo: 0.7\n"
         "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 20.0}\n    name: ground\n    albedo: 0.8\n"
         "regularization: {lambda_s: 1.0, lambda_r: 1.0e-2}\n"
         "input: {encoding: srgb, saturation: 0.99, mono: true}\n";
  std::ofstream(dir / "occluder.yaml") << "frames: 3\nfps: 25\nstart_time: \"2026-06-01T12:00:00Z\"\n"
                                          "kind: distant_occluder\nrender_seed: common\npresent_frames: [1, 2]\n"
                                          "azimuth_start_deg: 30\nazimuth_end_deg: 200\nelevation_deg: [0, 40]\n"
                                          "width_deg: 40\ntransmission: 0.05\n";
  // A sky brighter towards the zenith, so every texel lights the plane differently.
  EnvImage sky = EnvImage::Zeros(16, 32, 3);
  for (int r = 0; r < sky.height; ++r)
    for (int c = 0; c < sky.width; ++c)
      for (int k = 0; k < 3; ++k) sky.at(r, c, k) = 0.3f + 0.6f * static_cast<float>(sky.height - r) / sky.height;
  WriteEnvExr((dir / "sky.exr").string(), sky);
  std::ofstream(dir / "report.yaml")
      << "recording: frames\nscene: scene.yaml\nmodel_cache: models\nhdri: sky.exr\nreference_frame: 0\n"
         "sensor: {photons_per_unit: 2500, read_noise: 0.004, seed: 1}\n"
         "solvers:\n  - {kind: cholesky}\n  - {kind: dense}\n  - {kind: lowrank, ranks: [4, 16]}\n"
         "  - {kind: cg, iterations: [2, 5]}\n  - {kind: gd, iterations: [10]}\n"
         "timing: {min_samples: 4, seconds_per_solver: 0.05}\nbatch_sizes: [1, 8]\n"
         "lambda_sweep: {lambda_s: [0.1, 1.0], lambda_r: [1.0e-2], compare_solvers: true}\n"
         "absolute: {max_iterations: 200, tolerance: 1.0e-4}\n"
         "snr_sweep: [{photons_per_unit: 0, read_noise: 0}, {photons_per_unit: 500, read_noise: 0.01}]\n"
         "resolution_sweep: [scene.yaml]\n";
}

TEST(ReportCommand, TinySpecRunsEndToEnd) {
  const fs::path dir = testing::ScratchDir("report");
  WriteTinyReport(dir);
  {
    const auto [code, text] =
        UmbraCaptured({"render", (dir / "scene.yaml").string(), "--env", (dir / "sky.exr").string(), "--sequence",
                       (dir / "occluder.yaml").string(), "-o", (dir / "frames").string(), "--spp", "4", "--linear",
                       "--exposure", "1", "--seed", "7", "-q"});
    ASSERT_EQ(code, 0) << text;
  }
  const fs::path out = dir / "out";
  const auto [code, text] =
      UmbraCaptured({"report", (dir / "report.yaml").string(), "-o", out.string(), "--skip-peer", "-q", "--docs",
                     (dir / "docs").string()});
  ASSERT_EQ(code, 0) << text;
  const std::string summary = ReadText(out / "summary.md");
  EXPECT_THAT(summary, HasSubstr("# umbra solver report"));
  EXPECT_THAT(summary, HasSubstr("## Solvers: error against per-frame time"));
  EXPECT_THAT(summary, HasSubstr("| lowrank_k16 |"));
  EXPECT_THAT(summary, HasSubstr("## Batched replay"));
  EXPECT_THAT(summary, HasSubstr("## lambda_s and lambda_r"));
  EXPECT_THAT(summary, HasSubstr("## SSIM vs SNR"));
  EXPECT_THAT(summary, HasSubstr("## Absolute maps (reference frame)\n\n| method |"));
  EXPECT_THAT(summary, HasSubstr("## Cost and error vs model size"));
  EXPECT_THAT(summary, HasSubstr("the spec has no `peer` entry"));
  const std::string csv = ReadText(out / "results.csv");
  EXPECT_THAT(csv, HasSubstr("section,name,param,metric,value\n"));
  EXPECT_THAT(csv, HasSubstr("solvers,cholesky,,rmse,"));
  for (const char* png : {"error_vs_time.png", "deviation_vs_time.png", "error_vs_time_best_lambda.png",
                          "batched_fps.png", "lambda_lcurve.png", "lambda_gcv.png", "lambda_rmse.png",
                          "ssim_vs_snr.png", "error_vs_resolution.png", "cost_vs_size.png"}) {
    const cv::Mat img = cv::imread((out / png).string(), cv::IMREAD_COLOR);
    EXPECT_EQ(img.cols, 960) << png;
    EXPECT_EQ(img.rows, 640) << png;
  }
  EXPECT_TRUE(fs::exists(out / "maps" / "frame_00002_truth.png"));
  // The middle differential frame (frame 2 of 0..2, reference 0).
  EXPECT_TRUE(fs::exists(out / "maps" / "frame_00002_cholesky.png"));
  // --docs: BENCHMARKS.md is the summary under its own header, images moved to benchmarks/.
  const std::string doc = ReadText(dir / "docs" / "BENCHMARKS.md");
  EXPECT_THAT(doc, HasSubstr("# Benchmarks: error against run time\n"));
  EXPECT_THAT(doc, HasSubstr("## The latest run"));
  EXPECT_THAT(doc, HasSubstr("![error vs time](benchmarks/error_vs_time.png)"));
  EXPECT_THAT(doc, HasSubstr("](benchmarks/maps/frame_00002_truth.png)"));
  EXPECT_TRUE(fs::exists(dir / "docs" / "benchmarks" / "error_vs_time.png"));
  EXPECT_TRUE(fs::exists(dir / "docs" / "benchmarks" / "maps" / "frame_00002_truth.png"));
  if (!std::getenv("UMBRA_KEEP_REPORT_TEST")) fs::remove_all(dir);
}

}  // namespace
}  // namespace umbra
