// `umbra albedo` end to end on a tiny version of the evaluation scene
// (scenes/eval/albedo): the bunny at 0.6 on the patched, striped ground
// texture, path-traced with 4 bounces under three HDRIs with independent
// seeds, against a model built from the white twin. Checks the outputs, that
// the estimate beats a uniform albedo against the true scene's model, and the
// refusals (one frame, a model not built with one uniform albedo), a grey
// model with a bounce pass, the rebuild with the estimated albedo, the start
// from an earlier estimate, and the warning for lightings that are too similar.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "io/exr_io.h"
#include "io/model_file.h"
#include "tests/support/albedo_scene.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;
using testing::UmbraCaptured;

double Field(const std::string& text, const std::string& name) {
  std::smatch m;
  if (!std::regex_search(text, m, std::regex(name + " ([0-9.eE+-]+)"))) return -1;
  return std::stod(m[1]);
}

// Radiance -> image value per HDRI, keeping each frame below the clip level
// (a clipped pixel reads the same whatever its albedo).
constexpr const char* kExposures[] = {"0.5", "0.6", "0.5"};

class AlbedoCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::string reason;
    const fs::path bunny = testing::AssetPath("bunny.ply", &reason);
    for (const char* h : {"park", "sunset", "city"}) {  // exposures in kExposures
      hdris_.push_back(testing::AssetPath(std::string("hdri/") + h + ".exr", &reason));
      if (hdris_.back().empty()) asset_missing_ = true;
    }
    skip_reason_ = reason;
    if (bunny.empty() || asset_missing_) return;
    dir_ = testing::ScratchDir("albedo_cli");
    const fs::path texture = testing::SourceDir() / "scenes/eval/albedo/ground_albedo.png";
    std::ofstream(dir_ / "white.yaml") << testing::SmallAlbedoScene(bunny, texture, true);
    std::ofstream(dir_ / "true.yaml") << testing::SmallAlbedoScene(bunny, texture, false);
    for (const char* kind : {"white", "true"}) {
      const auto [code, text] = UmbraCaptured({"build", (dir_ / (std::string(kind) + ".yaml")).string(), "-o",
                                               (dir_ / (std::string(kind) + ".model")).string(), "-q"});
      if (code != 0) setup_error_ += text;
    }
    for (size_t k = 0; k < hdris_.size(); ++k) {
      const fs::path frame = dir_ / ("frame_" + std::to_string(k) + ".exr");
      const auto [code, text] = UmbraCaptured({"render", (dir_ / "true.yaml").string(), "--env", hdris_[k].string(),
                                               "-o", frame.string(), "--linear", "--spp", "64", "--max-bounces", "4",
                                               "--exposure", kExposures[k], "--seed", std::to_string(11 + k), "-q"});
      if (code != 0) setup_error_ += text;
      frames_.push_back(frame.string());
    }
  }
  static void TearDownTestSuite() {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  void SetUp() override {
    if (dir_.empty()) {
      if (!skip_reason_.empty()) GTEST_SKIP() << skip_reason_;
      FAIL() << "assets missing (see above)";
    }
    ASSERT_TRUE(setup_error_.empty()) << setup_error_;
  }

  static inline fs::path dir_;
  static inline std::vector<fs::path> hdris_;
  static inline std::vector<std::string> frames_;
  static inline std::string skip_reason_, setup_error_;
  static inline bool asset_missing_ = false;
};

TEST_F(AlbedoCli, EstimatesTheAlbedoBetterThanAUniformOneAndWritesAUsableModel) {
  const fs::path out = dir_ / "albedo.exr", model_out = dir_ / "albedo.model";
  std::vector<std::string> args = {"albedo", (dir_ / "white.model").string()};
  args.insert(args.end(), frames_.begin(), frames_.end());
  args.insert(args.end(), {"-o", out.string(), "--model-out", model_out.string(), "--truth-model",
                           (dir_ / "true.model").string()});
  const auto [code, text] = UmbraCaptured(args);
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("albedo updates (stopped: change below 1.0e-03)"));
  EXPECT_THAT(text, Not(HasSubstr("too similar")));
  const double error = Field(text, "albedo_rel_rms"), uniform = Field(text, "uniform_rel_rms");
  ASSERT_GT(error, 0) << text;
  ASSERT_GT(uniform, 0) << text;
  std::printf("albedo relative RMS %.4f, uniform albedo %.4f, oracle %.4f\n", error, uniform,
              Field(text, "oracle_rel_rms"));
  // The texture's patches and stripe: a uniform albedo is far off; the
  // estimate must remove most of that (figures in docs/ALBEDO.md).
  EXPECT_LT(error, 0.5 * uniform) << text;  // measured: 0.077 against 0.273

  const EnvImage albedo = ReadExr(out.string());
  ASSERT_EQ(albedo.width, 32);
  ASSERT_EQ(albedo.height, 32);
  ASSERT_EQ(albedo.channels, 1);
  EXPECT_TRUE(fs::exists(dir_ / "albedo.png"));
  float lo = 1, hi = 0;
  for (float v : albedo.data) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  EXPECT_GE(lo, 0.02f);
  EXPECT_LE(hi, 1.0f);

  // The written model is the white one with each row scaled by the albedo.
  const Model white = LoadModel((dir_ / "white.model").string());
  const Model scaled = LoadModel(model_out.string());
  ASSERT_EQ(scaled.transport.kept_pixels, white.transport.kept_pixels);
  ASSERT_EQ(scaled.transport.kept_texels, white.transport.kept_texels);
  EXPECT_NE(scaled.scene_hash, white.scene_hash);
  for (size_t i = 0; i < white.transport.kept_pixels.size(); i += 37) {
    const int p = white.transport.kept_pixels[i];
    const Eigen::VectorXf expected = white.transport.A[0].row(static_cast<Eigen::Index>(i)) * albedo.data[p];
    EXPECT_LT((scaled.transport.A[0].row(static_cast<Eigen::Index>(i)).transpose() - expected).norm(),
              1e-6f * (expected.norm() + 1e-20f))
        << "pixel " << p;
  }
  // ... and the other commands take it: `umbra estimate` solves a frame with it.
  const auto [estimate_code, estimate_text] =
      UmbraCaptured({"estimate", model_out.string(), frames_[0], "-o", (dir_ / "env.exr").string()});
  EXPECT_EQ(estimate_code, 0) << estimate_text;
}

// One grey albedo with a bounce pass: the rows carry bounce light from
// surroundings of that albedo, which the white direct rows lack.
TEST_F(AlbedoCli, TakesAUniformGreyModelWithABouncePass) {
  std::string scene = testing::ReadText(dir_ / "white.yaml");
  scene = std::regex_replace(scene, std::regex("albedo: 1\n"), "albedo: 0.5\n");
  scene = std::regex_replace(scene, std::regex("bounces: 0"), "bounces: 1");
  std::ofstream(dir_ / "grey.yaml") << scene;
  const auto [build_code, build_text] =
      UmbraCaptured({"build", (dir_ / "grey.yaml").string(), "-o", (dir_ / "grey.model").string(), "-q"});
  ASSERT_EQ(build_code, 0) << build_text;
  std::vector<std::string> args = {"albedo", (dir_ / "grey.model").string()};
  args.insert(args.end(), frames_.begin(), frames_.end());
  args.insert(args.end(), {"-o", (dir_ / "grey.exr").string(), "--truth-model", (dir_ / "true.model").string(),
                           "--truth-white", (dir_ / "white.model").string()});
  const auto [code, text] = UmbraCaptured(args);
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("uniform albedo 0.5"));
  const double error = Field(text, "albedo_rel_rms"), uniform = Field(text, "uniform_rel_rms");
  ASSERT_GT(error, 0) << text;
  std::printf("grey model with a bounce pass: albedo relative RMS %.4f, uniform albedo %.4f\n", error, uniform);
  EXPECT_LT(error, 0.5 * uniform) << text;
}

// The outer loop: the transport rebuilt with the estimate on the points the
// bounces reach. On 4-bounce frames it must beat the direct white rows, and
// the model it writes is the rebuilt one (a bounce pass, its own rows).
TEST_F(AlbedoCli, RebuildsTheTransportWithTheEstimatedAlbedo) {
  std::vector<std::string> args = {"albedo", (dir_ / "white.model").string()};
  args.insert(args.end(), frames_.begin(), frames_.end());
  args.insert(args.end(), {"--truth-model", (dir_ / "true.model").string(), "-q"});
  std::vector<std::string> plain = args, rebuilt = args;
  plain.insert(plain.end(), {"-o", (dir_ / "plain.exr").string()});
  rebuilt.insert(rebuilt.end(), {"-o", (dir_ / "rebuilt.exr").string(), "--rebuilds", "1", "--model-out",
                                 (dir_ / "rebuilt.model").string()});
  const auto [plain_code, plain_text] = UmbraCaptured(plain);
  ASSERT_EQ(plain_code, 0) << plain_text;
  const auto [code, text] = UmbraCaptured(rebuilt);
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("rebuild 1/1 (2 bounces)"));
  const double error = Field(text, "albedo_rel_rms"), plain_error = Field(plain_text, "albedo_rel_rms");
  ASSERT_GT(error, 0) << text;
  ASSERT_GT(plain_error, 0) << plain_text;
  std::printf("albedo relative RMS: direct white rows %.4f, one rebuild %.4f\n", plain_error, error);
  EXPECT_LT(error, 0.9 * plain_error) << text;
  const Model white = LoadModel((dir_ / "white.model").string());
  const Model model = LoadModel((dir_ / "rebuilt.model").string());
  EXPECT_TRUE(model.transport.stats.bounce_pass);
  EXPECT_EQ(model.transport.kept_pixels, white.transport.kept_pixels);
  EXPECT_EQ(model.scene_hash, white.scene_hash + "+albedo");

  // A scene edited since the build would be rebuilt as it is now: refused.
  fs::copy_file(dir_ / "white.yaml", dir_ / "edited.yaml", fs::copy_options::overwrite_existing);
  const auto [build_code, build_text] =
      UmbraCaptured({"build", (dir_ / "edited.yaml").string(), "-o", (dir_ / "edited.model").string(), "-q"});
  ASSERT_EQ(build_code, 0) << build_text;
  std::ofstream(dir_ / "edited.yaml", std::ios::app) << "# edited\n";
  std::vector<std::string> edited = {"albedo", (dir_ / "edited.model").string()};
  edited.insert(edited.end(), frames_.begin(), frames_.end());
  edited.insert(edited.end(), {"-o", (dir_ / "edited.exr").string(), "--rebuilds", "1", "--iterations", "1", "-q"});
  const auto [edited_code, edited_text] = UmbraCaptured(edited);
  EXPECT_EQ(edited_code, 1) << edited_text;
  EXPECT_THAT(edited_text, HasSubstr("changed since model"));
  EXPECT_THAT(edited_text, HasSubstr("edited.yaml"));
}

// --initial: an earlier estimate as the start. Started from its own result
// the alternation is already at its fixed point and stops within a few
// updates, at the same error; an image that is not an albedo in model-image
// space is refused, naming the file.
TEST_F(AlbedoCli, StartsFromAnEarlierEstimate) {
  std::vector<std::string> args = {"albedo", (dir_ / "white.model").string()};
  args.insert(args.end(), frames_.begin(), frames_.end());
  args.insert(args.end(), {"--truth-model", (dir_ / "true.model").string()});
  std::vector<std::string> first = args, again = args, wrong = args;
  first.insert(first.end(), {"-o", (dir_ / "first.exr").string()});
  const auto [first_code, first_text] = UmbraCaptured(first);
  ASSERT_EQ(first_code, 0) << first_text;
  again.insert(again.end(), {"-o", (dir_ / "again.exr").string(), "--initial", (dir_ / "first.exr").string()});
  const auto [code, text] = UmbraCaptured(again);
  ASSERT_EQ(code, 0) << text;
  std::smatch m1, m2;
  const std::regex updates("([0-9]+) albedo updates");
  ASSERT_TRUE(std::regex_search(first_text, m1, updates)) << first_text;
  ASSERT_TRUE(std::regex_search(text, m2, updates)) << text;
  const int n_first = std::stoi(m1[1]), n_again = std::stoi(m2[1]);
  std::printf("updates from a uniform start %d, from the earlier estimate %d\n", n_first, n_again);
  EXPECT_LE(n_again, 3) << text;
  EXPECT_LT(n_again, n_first) << first_text;
  const double error = Field(text, "albedo_rel_rms"), first_error = Field(first_text, "albedo_rel_rms");
  ASSERT_GT(error, 0) << text;
  EXPECT_NEAR(error, first_error, 0.1 * first_error) << text;

  wrong.insert(wrong.end(), {"-o", (dir_ / "wrong.exr").string(), "--initial", frames_[0]});
  const auto [wrong_code, wrong_text] = UmbraCaptured(wrong);
  EXPECT_EQ(wrong_code, 1) << wrong_text;
  EXPECT_THAT(wrong_text, HasSubstr("--initial '" + frames_[0] + "'"));
  EXPECT_FALSE(fs::exists(dir_ / "wrong.exr"));
}

TEST_F(AlbedoCli, RefusesTruthSkiesThatDoNotMatchTheFrames) {
  std::vector<std::string> args = {"albedo", (dir_ / "white.model").string()};
  args.insert(args.end(), frames_.begin(), frames_.end());
  args.insert(args.end(), {"-o", (dir_ / "skies.exr").string(), "--iterations", "1", "--truth-model",
                           (dir_ / "true.model").string(), "--truth-env", hdris_[0].string()});
  const auto [code, text] = UmbraCaptured(args);
  EXPECT_EQ(code, 1) << text;
  EXPECT_THAT(text, HasSubstr("--truth-env: 1 HDRIs for 3 frames (one per frame, in order)"));
}

TEST_F(AlbedoCli, RefusesOneFrame) {
  const auto [code, text] =
      UmbraCaptured({"albedo", (dir_ / "white.model").string(), frames_[0], "-o", (dir_ / "one.exr").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(text, HasSubstr("at least 2 frames"));
  EXPECT_FALSE(fs::exists(dir_ / "one.exr"));
}

TEST_F(AlbedoCli, RefusesAModelWithoutOneUniformAlbedo) {
  const auto [code, text] = UmbraCaptured({"albedo", (dir_ / "true.model").string(), frames_[0], frames_[1], "-o",
                                           (dir_ / "nonwhite.exr").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(text, HasSubstr("not built with one uniform albedo"));
  EXPECT_THAT(text, HasSubstr("surfaces ground (a texture) of"));
}

TEST_F(AlbedoCli, WarnsWhenTheLightingsAreTheSame) {
  // The same HDRI rendered twice with independent seeds: only noise differs.
  const fs::path again = dir_ / "frame_0_again.exr";
  const auto [render_code, render_text] =
      UmbraCaptured({"render", (dir_ / "true.yaml").string(), "--env", hdris_[0].string(), "-o", again.string(),
                     "--linear", "--spp", "64", "--max-bounces", "4", "--exposure", kExposures[0], "--seed", "99",
                     "-q"});
  ASSERT_EQ(render_code, 0) << render_text;
  const auto [code, text] = UmbraCaptured({"albedo", (dir_ / "white.model").string(), frames_[0], again.string(),
                                           "-o", (dir_ / "same.exr").string(), "--iterations", "1"});
  EXPECT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("too similar"));
  EXPECT_THAT(text, HasSubstr("lighting diversity"));
}

}  // namespace
}  // namespace umbra
