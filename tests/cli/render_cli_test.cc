// `umbra render` end to end, in-process, on a tiny analytic scene (a bare
// plane seen from above under a uniform HDRI written by the test): frames
// come out at the right values in every output format, with their settings
// recorded, and bad settings are refused with a reason.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cli/commands.h"
#include "estimator/sensor.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

using testing::ReadText;
using testing::UmbraCaptured;

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class RenderCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir("render_cli");
    scene_ = dir_ / "plane.yaml";
    // 24x24 camera 2 m above a plane of albedo 0.5, looking straight down.
    std::ofstream(scene_) << "camera:\n  width: 24\n  height: 24\n  fx: 30.0\n  fy: 30.0\n  cx: 11.5\n  cy: 11.5\n"
                             "  R: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]\n  t: [0, 0, 2]\n"
                             "surfaces:\n  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 50.0}\n"
                             "    albedo: 0.5\n"
                             "input: {encoding: srgb}\n";
    // A uniform HDRI of radiance 0.8 with a few decoding artefacts to clamp.
    EnvImage hdri = EnvImage::Zeros(16, 32, 3);
    for (float& v : hdri.data) v = 0.8f;
    hdri.at(15, 3, 0) = -5.0f;  // below the horizon: invisible from the plane
    env_ = dir_ / "uniform.exr";
    WriteEnvExr(env_.string(), hdri);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_, scene_, env_;
};

TEST_F(RenderCli, LinearExrHoldsAlbedoTimesRadianceAndItsSettings) {
  const fs::path out = dir_ / "frame.exr";
  const auto [code, text] = UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "-o", out.string(),
                                           "--spp", "16", "--exposure", "0.5", "--seed", "7", "-q"});
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("1 negative"));
  EXPECT_THAT(text, HasSubstr("rays/s"));
  std::map<std::string, std::string> attributes;
  const EnvImage frame = ReadExr(out.string(), &attributes);
  ASSERT_EQ(frame.width, 24);
  ASSERT_EQ(frame.height, 24);
  ASSERT_EQ(frame.channels, 3);
  for (float v : frame.data) EXPECT_NEAR(v, 0.5 * 0.8 * 0.5, 0.01);
  EXPECT_EQ(attributes["samples_per_pixel"], "16");
  EXPECT_EQ(attributes["seed"], "7");
  EXPECT_EQ(attributes["exposure"], "0.5");
  EXPECT_EQ(attributes["bits"], "0");
  EXPECT_EQ(attributes["encoding"], "linear float");
  EXPECT_EQ(attributes["env_values_clamped"], "1");
  EXPECT_THAT(attributes["renderer"], HasSubstr("path tracer"));
}

// A black cap of radius 30 degrees around the zenith over the uniform sky:
// a plane point loses the cosine-weighted fraction sin^2(alpha) of its light,
// i.e. 25% for alpha = 30 deg. The HDRI here has 11.25-degree rows, so the
// darkened pixels (centres within 30 deg) reach alpha = 33.75 deg and the
// bilinear lookup blurs the edge: each pixel must lie between the values for
// alpha = 22.5 and 38 degrees.
TEST_F(RenderCli, OccluderDarkensTheHdriDisc) {
  const fs::path out = dir_ / "occluded.exr";
  const auto [code, text] =
      UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "-o", out.string(), "--spp", "64",
                     "--exposure", "0.5", "--occluder", "0,90,30,0", "-q"});
  ASSERT_EQ(code, 0) << text;
  std::map<std::string, std::string> attributes;
  const EnvImage frame = ReadExr(out.string(), &attributes);
  const double open = 0.5 * 0.8 * 0.5;
  auto lit = [&](double alpha_deg) { return open * (1 - std::pow(std::sin(alpha_deg * 3.14159265358979 / 180), 2)); };
  for (float v : frame.data) {
    EXPECT_LE(v, lit(22.5) + 0.005);
    EXPECT_GE(v, lit(38.0) - 0.005);
  }
  EXPECT_THAT(attributes["occluder"], HasSubstr("radius 30 deg"));
  const auto [bad, message] = UmbraCaptured(
      {"render", scene_.string(), "--env", env_.string(), "-o", out.string(), "--occluder", "0,90,30", "-q"});
  EXPECT_EQ(bad, 1);
  EXPECT_THAT(message, HasSubstr("--occluder"));
}

TEST_F(RenderCli, PngsDecodeToTheRenderedValuesAndHaveASidecar) {
  const double expected = 0.5 * 0.8;  // rho L at exposure 1
  for (const std::string bits : {"8", "12", "16"}) {
    const fs::path out = dir_ / ("frame" + bits + ".png");
    const auto [code, text] = UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "-o", out.string(),
                                             "--spp", "16", "--bits", bits, "--read-noise", "0.001", "-q"});
    ASSERT_EQ(code, 0) << text;
    InputOptions input;
    input.encoding = Encoding::kSrgb;
    CameraModel camera = MakeLookAtCamera({0, 0, 2}, {0, 0, 0}, 24, 24, 30);
    const ModelFrame frame = LoadModelFrame(out.string(), camera, input, 24, 24);
    ASSERT_EQ(frame.channels, 3);
    EXPECT_NEAR(frame.values.mean(), expected, 0.01 * expected) << bits << " bits";
    const std::string sidecar = ReadText(out.string() + ".yaml");
    EXPECT_THAT(sidecar, HasSubstr("bits: " + bits));
    EXPECT_THAT(sidecar, HasSubstr("encoding: \"srgb\""));
    EXPECT_THAT(sidecar, HasSubstr("read_noise: 0.001"));
    EXPECT_THAT(sidecar, HasSubstr("samples_per_pixel: 16"));
    EXPECT_THAT(sidecar, HasSubstr("env: \"" + env_.string() + "\""));
  }
}

TEST_F(RenderCli, BadSettingsAreRefusedWithAReason) {
  const std::string png = (dir_ / "bad.png").string(), exr = (dir_ / "bad.exr").string();
  auto run = [&](std::vector<std::string> extra, const std::string& output) {
    std::vector<std::string> args = {"render", scene_.string(), "--env", env_.string(), "-o", output, "-q"};
    args.insert(args.end(), extra.begin(), extra.end());
    return UmbraCaptured(args);
  };
  auto [c1, t1] = run({"--linear"}, png);
  EXPECT_EQ(c1, 1);
  EXPECT_THAT(t1, HasSubstr("--linear writes a float EXR"));
  auto [c2, t2] = run({"--bits", "8"}, exr);
  EXPECT_EQ(c2, 1);
  EXPECT_THAT(t2, HasSubstr("--bits applies to PNG output"));
  auto [c3, t3] = run({"--spp", "0", "--vignetting", "1.5", "--exposure", "-1"}, png);
  EXPECT_EQ(c3, 1);
  EXPECT_THAT(t3, HasSubstr("samples_per_pixel"));
  EXPECT_THAT(t3, HasSubstr("vignetting"));
  EXPECT_THAT(t3, HasSubstr("exposure"));
  auto [c4, t4] = run({}, (dir_ / "frame.jpg").string());
  EXPECT_EQ(c4, 1);
  EXPECT_THAT(t4, HasSubstr("must end in .png"));
  auto [c5, t5] = run({"--bits", "10"}, png);
  EXPECT_NE(c5, 0);
  EXPECT_FALSE(fs::exists(png));
  // A scene that reads frames with a power gamma cannot get encoded PNGs
  // (the sensor writes sRGB or linear): refused naming the scene; EXR is fine.
  const fs::path gamma_scene = dir_ / "gamma.yaml";
  {
    std::string text = ReadText(scene_.string());
    text.replace(text.find("input: {encoding: srgb}"), 23, "input: {encoding: gamma, gamma: 2.2}");
    std::ofstream(gamma_scene) << text;
  }
  auto [c6, t6] = UmbraCaptured({"render", gamma_scene.string(), "--env", env_.string(), "-o", png, "-q"});
  EXPECT_EQ(c6, 1);
  EXPECT_THAT(t6, HasSubstr("gamma.yaml"));
  EXPECT_THAT(t6, HasSubstr("power gamma"));
  EXPECT_FALSE(fs::exists(png));
  auto [c7, t7] = UmbraCaptured({"render", gamma_scene.string(), "--env", env_.string(), "-o", exr, "--spp", "4",
                                 "-q"});
  EXPECT_EQ(c7, 0) << t7;
}

}  // namespace
}  // namespace umbra
