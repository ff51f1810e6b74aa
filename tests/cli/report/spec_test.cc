// The report spec (cli/report/spec.h): a full spec parses with its paths
// resolved against the spec's folder, and each kind of mistake is a
// ConfigError naming the file, the line and the key.
#include "cli/report/spec.h"

#include <filesystem>
#include <fstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "io/config_error.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class ReportSpecTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir("report_spec");
    std::ofstream(dir_ / "scene.yaml") << "# only its existence is checked\n";
    std::ofstream(dir_ / "peer.py") << "# only its existence is checked\n";
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Writes `text` as the spec and loads it.
  ReportSpec Load(const std::string& text) {
    const fs::path path = dir_ / "report.yaml";
    std::ofstream(path) << text;
    return LoadReportSpec(path.string());
  }
  // The ConfigError a spec gives (fails the test if it loads).
  ConfigError ErrorOf(const std::string& text) {
    try {
      Load(text);
    } catch (const ConfigError& e) {
      return e;
    }
    ADD_FAILURE() << "the spec loaded:\n" << text;
    return ConfigError("", 0, "", "");
  }

  fs::path dir_;
};

constexpr const char* kMinimal = "recording: frames\nscene: scene.yaml\nmodel_cache: models\nsolvers:\n  - {kind: cholesky}\n";

TEST_F(ReportSpecTest, FullSpecParses) {
  const ReportSpec spec = Load(
      "recording: frames\nscene: scene.yaml\nmodel_cache: models\nreference_frame: 2\n"
      "sensor: {photons_per_unit: 1000, read_noise: 0.01, seed: 9}\n"
      "solvers:\n  - {kind: cholesky}\n  - {kind: lowrank, ranks: [4, 16]}\n"
      "  - {kind: cg, iterations: [2, 5], warm_start: false}\n  - {kind: gd, iterations: [10]}\n"
      "timing: {min_samples: 4, seconds_per_solver: 0.05}\nbatch_sizes: [1, 8]\n"
      "lambda_sweep: {lambda_s: [0, 1.0], lambda_r: [0.01], compare_solvers: true}\n"
      "absolute: {max_iterations: 200, tolerance: 1.0e-4}\n"
      "snr_sweep: [{photons_per_unit: 0, read_noise: 0}, {photons_per_unit: 500, read_noise: 0.01}]\n"
      "resolution_sweep: [scene.yaml]\n"
      "peer: {python: /usr/bin/python3, script: peer.py, lstsq_frames: 2, repeats: 3, reference_ms: 6.9}\n");
  EXPECT_EQ(spec.recording, (dir_ / "frames").string());
  EXPECT_EQ(spec.scene, (dir_ / "scene.yaml").string());
  EXPECT_EQ(spec.model_cache, (dir_ / "models").string());
  EXPECT_EQ(spec.reference_frame, 2);
  EXPECT_EQ(spec.sensor.photons_per_unit, 1000);
  EXPECT_EQ(spec.sensor.read_noise, 0.01);
  EXPECT_EQ(spec.sensor_seed, 9u);
  ASSERT_EQ(spec.solvers.size(), 4u);
  EXPECT_EQ(spec.solvers[1].ranks, (std::vector<int>{4, 16}));
  EXPECT_FALSE(spec.solvers[2].warm_start);
  EXPECT_EQ(spec.min_samples, 4);
  EXPECT_EQ(spec.seconds_per_solver, 0.05);
  EXPECT_EQ(spec.batch_sizes, (std::vector<int>{1, 8}));
  EXPECT_EQ(spec.lambda_s, (std::vector<double>{0, 1.0}));
  EXPECT_EQ(spec.lambda_r, (std::vector<double>{0.01}));
  EXPECT_TRUE(spec.lambda_compare_solvers);
  EXPECT_EQ(spec.absolute_max_iterations, 200);
  ASSERT_EQ(spec.snr_sweep.size(), 2u);
  EXPECT_EQ(spec.snr_sweep[1].photons_per_unit, 500);
  EXPECT_EQ(spec.resolution_sweep, (std::vector<std::string>{(dir_ / "scene.yaml").string()}));
  EXPECT_EQ(spec.peer_script, (dir_ / "peer.py").string());
  EXPECT_EQ(spec.peer_lstsq_frames, 2);
  EXPECT_EQ(spec.peer_reference_ms, 6.9);
  // One setting per rank and per iteration cap.
  const std::vector<SolverOptions> settings = spec.SolverSettings();
  ASSERT_EQ(settings.size(), 6u);
  EXPECT_EQ(settings[2].rank, 16);
  EXPECT_EQ(settings[4].max_iterations, 5);
  EXPECT_FALSE(settings[4].warm_start);
}

TEST_F(ReportSpecTest, DefaultsWhereOptionalKeysAreMissing) {
  const ReportSpec spec = Load(kMinimal);
  EXPECT_TRUE(spec.hdri.empty());
  EXPECT_TRUE(spec.peer_script.empty());
  EXPECT_TRUE(spec.lambda_s.empty());
  EXPECT_EQ(spec.batch_sizes, (std::vector<int>{1, 8, 32, 128, 256}));
  EXPECT_EQ(spec.min_samples, 24);
}

TEST_F(ReportSpecTest, UnknownKeyIsNamedWithItsLine) {
  const ConfigError e = ErrorOf(std::string(kMinimal) + "timing: {min_samples: 4, budget: 1}\n");
  EXPECT_EQ(e.file(), (dir_ / "report.yaml").string());
  EXPECT_EQ(e.line(), 6);
  EXPECT_THAT(e.key(), HasSubstr("budget"));
  EXPECT_THAT(std::string(e.what()), HasSubstr("report.yaml:6"));
}

TEST_F(ReportSpecTest, UnknownTopLevelKeyIsNamed) {
  const ConfigError e = ErrorOf(std::string(kMinimal) + "solver_list: []\n");
  EXPECT_EQ(e.line(), 6);
  EXPECT_THAT(e.key(), HasSubstr("solver_list"));
}

TEST_F(ReportSpecTest, BadValuesAreNamed) {
  {
    const ConfigError e = ErrorOf(std::string(kMinimal) + "timing: {seconds_per_solver: -1}\n");
    EXPECT_EQ(e.key(), "timing.seconds_per_solver");
    EXPECT_THAT(e.detail(), HasSubstr("must be > 0"));
  }
  {
    const ConfigError e = ErrorOf(std::string(kMinimal) + "sensor: {read_noise: -0.1}\n");
    EXPECT_EQ(e.key(), "sensor.read_noise");
  }
  {
    const ConfigError e = ErrorOf(std::string(kMinimal) + "reference_frame: zero\n");
    EXPECT_EQ(e.key(), "reference_frame");
  }
  {
    const ConfigError e = ErrorOf("recording: frames\nscene: scene.yaml\nmodel_cache: models\nsolvers:\n"
                                  "  - {kind: choleski}\n");
    EXPECT_THAT(e.key(), HasSubstr("kind"));
    EXPECT_EQ(e.line(), 5);
  }
}

TEST_F(ReportSpecTest, SolverKeysMustFitTheKind) {
  EXPECT_THAT(ErrorOf("recording: frames\nscene: scene.yaml\nmodel_cache: models\nsolvers:\n  - {kind: lowrank}\n")
                  .key(),
              HasSubstr("ranks"));
  EXPECT_THAT(ErrorOf("recording: frames\nscene: scene.yaml\nmodel_cache: models\nsolvers:\n"
                      "  - {kind: cholesky, iterations: [3]}\n")
                  .key(),
              HasSubstr("iterations"));
  EXPECT_THAT(ErrorOf("recording: frames\nscene: scene.yaml\nmodel_cache: models\nsolvers: []\n").key(),
              HasSubstr("solvers"));
}

TEST_F(ReportSpecTest, MissingRequiredKeyAndFilesAreNamed) {
  EXPECT_THAT(ErrorOf("scene: scene.yaml\nmodel_cache: models\nsolvers:\n  - {kind: cholesky}\n").key(),
              HasSubstr("recording"));
  EXPECT_THAT(ErrorOf("recording: frames\nscene: nowhere.yaml\nmodel_cache: models\nsolvers:\n  - {kind: cholesky}\n")
                  .key(),
              HasSubstr("scene"));
  EXPECT_THAT(ErrorOf(std::string(kMinimal) + "peer: {script: nowhere.py}\n").key(), HasSubstr("script"));
}

}  // namespace
}  // namespace umbra
