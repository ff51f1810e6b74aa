// End-to-end tests of the `umbra` command, run in-process: build, inspect,
// synth, estimate, diff on the bunny scene, and the errors a user meets.
#include "cli/commands.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/metrics.h"
#include "io/exr_io.h"
#include "io/model_file.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

using testing::UmbraCaptured;

namespace fs = std::filesystem;
using ::testing::HasSubstr;

int Umbra(std::vector<std::string> args) {
  args.insert(args.begin(), "umbra");
  return RunUmbra(args);
}

std::string BunnyScene(const fs::path& bunny, const std::string& extra_regularization = "") {
  return "camera:\n"
         "  width: 256\n  height: 256\n  fx: 700.0\n  fy: 700.0\n  cx: 127.5\n  cy: 127.5\n"
         "  R: [[1.0, 0.0, 0.0], [0.0, -0.64278761, -0.766044443], [0.0, 0.766044443, -0.64278761]]\n"
         "  t: [0.0, 0.068944, 1.257850885]\n"
         "model:\n  width: 64\n  height: 64\n  env: {height: 32, width: 64}\n"
         "  samples_per_pixel: 4\n  samples_per_texel: 16\n"
         "surfaces:\n"
         "  - mesh: " + bunny.string() + "\n    albedo: 0.7\n"
         "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 40.0}\n    albedo: 0.8\n" +
         (extra_regularization.empty() ? "" : "regularization: " + extra_regularization + "\n") +
         "input: {encoding: srgb}\n";
}

void WriteText(const fs::path& path, const std::string& text) { std::ofstream(path) << text; }

Eigen::VectorXd MeanChannels(const EnvImage& image) {
  Eigen::VectorXd v(image.height * image.width);
  for (int i = 0; i < v.size(); ++i) {
    double s = 0;
    for (int c = 0; c < image.channels; ++c) s += image.data[static_cast<size_t>(i) * image.channels + c];
    v[i] = s / image.channels;
  }
  return v;
}

// One model for the whole suite (building it is the slow part); each test
// works in its own scratch directory.
class BunnyPipeline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::string reason;
    const fs::path bunny = testing::AssetPath("bunny.ply", &reason);
    park_ = testing::AssetPath("hdri/park.exr", &reason);
    skip_reason_ = reason;
    if (bunny.empty() || park_.empty()) return;
    shared_ = testing::ScratchDir("cli_model");
    scene_ = shared_ / "scene.yaml";
    WriteText(scene_, BunnyScene(bunny));
    model_ = shared_ / "bunny.model";
    built_ = Umbra({"build", scene_.string(), "-o", model_.string(), "-q"}) == 0;
  }
  static void TearDownTestSuite() {
    if (!shared_.empty()) fs::remove_all(shared_);
  }
  void SetUp() override {
    if (park_.empty() || model_.empty()) {
      if (!skip_reason_.empty()) GTEST_SKIP() << skip_reason_;
      FAIL() << "assets missing (see above)";
    }
    ASSERT_TRUE(built_) << "umbra build failed for " << scene_;
    dir_ = testing::ScratchDir("cli");
    ready_ = true;
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  static inline fs::path shared_, park_, scene_, model_;
  static inline std::string skip_reason_;
  static inline bool built_ = false;
  fs::path dir_;
  bool ready_ = false;
};

TEST_F(BunnyPipeline, BuildDropsTheLowerHemisphereAndIsReused) {
  if (!ready_) return;
  const Model model = LoadModel(model_.string());
  const EnvGrid& grid = model.transport.grid;
  int upper = 0;
  for (int texel : model.transport.kept_texels) {
    EXPECT_LE(texel / grid.width, grid.height / 2) << "a texel well below the horizon was kept";
    upper += texel / grid.width < grid.height / 2;
  }
  EXPECT_EQ(upper, grid.size() / 2) << "every upper-hemisphere texel carries signal";
  EXPECT_GE(model.transport.stats.texels_dropped, grid.size() / 2 - grid.width);
  EXPECT_EQ(model.transport.channels, 1);
  auto [code, out] = UmbraCaptured({"build", scene_.string(), "-o", model_.string()});
  EXPECT_EQ(code, 0);
  EXPECT_THAT(out, HasSubstr("up to date"));
  auto [code2, json] = UmbraCaptured({"inspect", model_.string(), "--json"});
  EXPECT_EQ(code2, 0);
  EXPECT_THAT(json, HasSubstr("\"condition_estimate\""));
  EXPECT_THAT(json, HasSubstr("\"kept_per_row\""));
  // 17 kept rows of 64 (the upper hemisphere plus the horizon row): 17 x 64
  // east pairs and 16 x 64 south pairs.
  EXPECT_THAT(json, HasSubstr("\"smoothness_pairs\": " + std::to_string(17 * 64 + 16 * 64)));
}

// Sanity only (the frames are made with A itself): the absolute estimate of
// y = A x_true recovers x_true, and a dark blob on the horizon shows up as
// the most negative lobe of the differential map.
TEST_F(BunnyPipeline, RoundTripThroughTheOwnTransport) {
  if (!ready_) return;
  const std::string ref = (dir_ / "ref.png").string(), frame = (dir_ / "frame.png").string();
  const std::string truth = (dir_ / "truth.exr").string(), truth_diff = (dir_ / "truth_diff.exr").string();
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "--exposure", "0.5", "-o", ref,
                   "--env-output", truth}),
            0);
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "--exposure", "0.5", "-o", frame,
                   "--occluder", "200,5,8,0.0", "--diff-output", truth_diff}),
            0);
  const std::string est = (dir_ / "est.exr").string(), diff = (dir_ / "diff.exr").string();
  ASSERT_EQ(Umbra({"estimate", model_.string(), ref, "-o", est}), 0);
  ASSERT_EQ(Umbra({"diff", model_.string(), ref, frame, "-o", diff}), 0);
  EXPECT_TRUE(fs::exists(dir_ / "est.png"));
  EXPECT_TRUE(fs::exists(dir_ / "diff.png"));

  std::map<std::string, std::string> attributes;
  const EnvImage e = ReadExr(est, &attributes), t = ReadExr(truth);
  EXPECT_EQ(attributes["conventions_version"], std::to_string(kConventionsVersion));
  EXPECT_EQ(attributes["kind"], "absolute");
  ASSERT_EQ(e.mask.size(), static_cast<size_t>(32 * 64));
  const EnvGrid grid{32, 64};
  const double ssim = MaskedSsim(grid, MeanChannels(e), MeanChannels(t), e.mask);
  EXPECT_GE(ssim, 0.9);
  for (float v : e.data) ASSERT_TRUE(std::isfinite(v) && v >= 0);

  const EnvImage d = ReadExr(diff), td = ReadExr(truth_diff);
  const Eigen::VectorXd dv = MeanChannels(d), tv = MeanChannels(td);
  int lo = -1;
  for (int i = 0; i < grid.size(); ++i)
    if (d.mask[i] && (lo < 0 || dv[i] < dv[lo])) lo = i;
  ASSERT_GE(lo, 0);
  // The blob's centre: azimuth 200, elevation 5 degrees.
  const Eigen::Vector3d centre = AnglesToDirection(kPi / 2 - 5 * kPi / 180, 200 * kPi / 180);
  int row, col;
  grid.TexelOf(centre, &row, &col);
  EXPECT_LE(std::abs(lo / grid.width - row), 1) << "most negative texel " << lo;
  EXPECT_LE(std::abs(lo % grid.width - col), 1) << "most negative texel " << lo;
  EXPECT_LT(dv[lo], 0);
  EXPECT_LT(tv.minCoeff(), 0);
}

TEST_F(BunnyPipeline, WrongFrameSizeIsRefusedWithBothSizes) {
  if (!ready_) return;
  const std::string ref = (dir_ / "ref.png").string();
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "-o", ref}), 0);
  // A 64 x 32 frame for a square camera.
  WriteText(dir_ / "dummy", "");
  const std::string bad = (dir_ / "bad.exr").string();
  EnvImage img = EnvImage::Zeros(32, 64, 3);
  WriteEnvExr(bad, img, {});
  auto [code, out] = UmbraCaptured({"diff", model_.string(), ref, bad, "-o", (dir_ / "d.exr").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("64x32"));
  EXPECT_THAT(out, HasSubstr("256x256"));
}

TEST_F(BunnyPipeline, NonFinitePixelsAreExcludedAndOutputsStayFinite) {
  if (!ready_) return;
  const std::string ref = (dir_ / "ref.exr").string(), frame = (dir_ / "frame.exr").string();
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "--exposure", "0.5", "-o", ref}), 0);
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "--exposure", "0.5", "-o", frame,
                   "--occluder", "90,10,8,0.2"}),
            0);
  EnvImage f = ReadExr(frame);
  for (int k = 0; k < 50; ++k) f.data[static_cast<size_t>(k) * 97 % f.data.size()] = NAN;
  f.data[5] = INFINITY;
  WriteEnvExr(frame, f, {});
  const std::string diff = (dir_ / "diff.exr").string();
  auto [code, out] = UmbraCaptured({"diff", model_.string(), ref, frame, "-o", diff});
  ASSERT_EQ(code, 0) << out;
  EXPECT_THAT(out, HasSubstr("excluded"));
  for (float v : ReadExr(diff).data) ASSERT_TRUE(std::isfinite(v));
}

// Frames no solve can use are refused by diff and estimate alike, naming the
// file (estimate "converged" on a pixel at 3e38; 1x1, all-zero and
// all-negative frames were accepted).
TEST_F(BunnyPipeline, UnusableFramesAreRefusedByDiffAndEstimateNamingTheFile) {
  if (!ready_) return;
  const std::string ref = (dir_ / "ref.exr").string();
  ASSERT_EQ(Umbra({"synth", model_.string(), "--env", park_.string(), "--exposure", "0.5", "-o", ref}), 0);
  struct Case {
    std::string name;
    EnvImage image;
    std::string expect;
  };
  EnvImage tiny = EnvImage::Zeros(1, 1, 3);
  tiny.data.assign(3, 0.5f);
  EnvImage zero = EnvImage::Zeros(256, 256, 3);
  EnvImage negative = EnvImage::Zeros(256, 256, 3);
  negative.data.assign(negative.data.size(), -0.25f);
  EnvImage huge = EnvImage::Zeros(256, 256, 3);
  huge.data.assign(huge.data.size(), 0.3f);
  huge.data[3 * (100 * 256 + 100)] = 3e38f;
  const std::vector<Case> cases = {{"tiny.exr", tiny, "smaller than the model image"},
                                   {"zero.exr", zero, "no valid pixel has a positive value"},
                                   {"negative.exr", negative, "no valid pixel has a positive value"},
                                   {"huge.exr", huge, "beyond the 1e+06"}};
  for (const Case& c : cases) {
    const std::string path = (dir_ / c.name).string();
    WriteEnvExr(path, c.image, {});
    auto [code, out] = UmbraCaptured({"estimate", model_.string(), path, "-o", (dir_ / "e.exr").string()});
    EXPECT_EQ(code, 1) << c.name << ": " << out;
    EXPECT_THAT(out, HasSubstr(path));
    EXPECT_THAT(out, HasSubstr(c.expect));
    auto [code2, out2] = UmbraCaptured({"diff", model_.string(), ref, path, "-o", (dir_ / "d.exr").string()});
    EXPECT_EQ(code2, 1) << c.name << ": " << out2;
    EXPECT_THAT(out2, HasSubstr(path));
    EXPECT_THAT(out2, HasSubstr(c.expect));
  }
}

// NaN texels made compare print "RMSE nan" and invalid JSON.
TEST_F(BunnyPipeline, CompareRefusesNonFiniteMapsNamingTheFile) {
  if (!ready_) return;
  const std::string a = (dir_ / "a.exr").string(), b = (dir_ / "b.exr").string();
  EnvImage image = EnvImage::Zeros(32, 64, 3);
  image.data.assign(image.data.size(), 0.25f);
  WriteEnvExr(a, image, {});
  image.data[7] = NAN;
  WriteEnvExr(b, image, {});
  for (const std::vector<std::string>& args : {std::vector<std::string>{"compare", a, b},
                                               std::vector<std::string>{"compare", b, a, "--json"}}) {
    auto [code, out] = UmbraCaptured(args);
    EXPECT_EQ(code, 1) << out;
    EXPECT_THAT(out, HasSubstr(b));
    EXPECT_THAT(out, HasSubstr("not finite"));
    EXPECT_THAT(out, ::testing::Not(HasSubstr("RMSE nan")));
  }
}

TEST_F(BunnyPipeline, CorruptModelsAreRefused) {
  if (!ready_) return;
  std::string bytes;
  {
    std::ifstream in(model_, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const fs::path truncated = dir_ / "truncated.model", flipped = dir_ / "flipped.model";
  std::ofstream(truncated, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  std::string flip = bytes;
  flip[flip.size() / 3] ^= 0x10;
  std::ofstream(flipped, std::ios::binary) << flip;
  auto [c1, o1] = UmbraCaptured({"inspect", truncated.string()});
  EXPECT_EQ(c1, 1);
  EXPECT_THAT(o1, HasSubstr("truncated"));
  auto [c2, o2] = UmbraCaptured({"inspect", flipped.string()});
  EXPECT_EQ(c2, 1);
  EXPECT_THAT(o2, HasSubstr("checksum"));
  // A corrupt model is rebuilt, not reused.
  auto [c3, o3] = UmbraCaptured({"build", scene_.string(), "-o", flipped.string(), "-q"});
  EXPECT_EQ(c3, 0);
  EXPECT_THAT(o3, HasSubstr("checksum"));
  EXPECT_NO_THROW(LoadModel(flipped.string()));
}

TEST(CliErrors, MissingMeshFileIsNamed) {
  const fs::path dir = testing::ScratchDir("cli_missing");
  WriteText(dir / "scene.yaml", BunnyScene(dir / "no_such_bunny.ply"));
  auto [code, out] = UmbraCaptured({"build", (dir / "scene.yaml").string(), "-o", (dir / "m").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("no_such_bunny.ply"));
  fs::remove_all(dir);
}

TEST(CliErrors, UnknownYamlKeyNamesKeyAndLine) {
  const fs::path dir = testing::ScratchDir("cli_key");
  std::string scene = BunnyScene(dir / "x.ply");
  scene.replace(scene.find("  fy:"), 5, "  fyy:");  // line 5 of the file
  WriteText(dir / "scene.yaml", scene);
  auto [code, out] = UmbraCaptured({"build", (dir / "scene.yaml").string(), "-o", (dir / "m").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("fyy"));
  EXPECT_THAT(out, HasSubstr("scene.yaml:5"));
  fs::remove_all(dir);
}

// lambda_r -> 1e-12 without smoothing: the program either solves (with a
// logged fallback if LLT fails) and writes finite maps, or refuses with a
// message that names the setting to raise. Never NaN.
TEST(CliErrors, TinyRidgeSolvesOrRefusesClearly) {
  std::string reason;
  const fs::path bunny = testing::AssetPath("bunny.ply", &reason);
  const fs::path park = testing::AssetPath("hdri/park.exr", &reason);
  if (bunny.empty() || park.empty()) {
    if (!reason.empty()) GTEST_SKIP() << reason;
    return;
  }
  const fs::path dir = testing::ScratchDir("cli_ridge");
  WriteText(dir / "scene.yaml", BunnyScene(bunny, "{lambda_s: 0.0, lambda_r: 1.0e-12}"));
  const std::string model = (dir / "m.model").string();
  auto [code, out] = UmbraCaptured({"build", (dir / "scene.yaml").string(), "-o", model, "-q"});
  if (code != 0) {
    EXPECT_EQ(code, 1);
    EXPECT_THAT(out, HasSubstr("lambda_r"));
    EXPECT_FALSE(fs::exists(model));
  } else {
    const std::string ref = (dir / "ref.png").string(), frame = (dir / "frame.png").string();
    ASSERT_EQ(Umbra({"synth", model, "--env", park.string(), "--exposure", "0.5", "-o", ref}), 0);
    ASSERT_EQ(Umbra({"synth", model, "--env", park.string(), "--exposure", "0.5", "-o", frame, "--occluder",
                     "90,10,8,0.2"}),
              0);
    ASSERT_EQ(Umbra({"diff", model, ref, frame, "-o", (dir / "d.exr").string()}), 0);
    ASSERT_EQ(Umbra({"estimate", model, ref, "-o", (dir / "e.exr").string(), "--max-iterations", "200"}), 0);
    for (const char* name : {"d.exr", "e.exr"})
      for (float v : ReadExr((dir / name).string()).data) ASSERT_TRUE(std::isfinite(v)) << name;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace umbra
