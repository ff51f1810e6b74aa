// `umbra render --sequence` end to end on a tiny scene (a 24x24 camera over
// a plane and a small sphere, 4 spp, an HDRI made here): the recording opens
// with RecordingReader, the ground truth lines up with the spec.
#include "cli/sequence.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "cli/commands.h"
#include "estimator/scene.h"
#include "estimator/sensor.h"
#include "io/exr_io.h"
#include "io/recording.h"
#include "io/scene_file.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

using testing::UmbraCaptured;

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class Sequence : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir("sequence");
    // A small sphere as an OBJ file.
    const Mesh sphere = MakeSphere({0, 0, 0.15}, 0.15, 8, 12, Albedo{});
    {
      std::ofstream obj(dir_ / "sphere.obj");
      for (const auto& p : sphere.positions) obj << "v " << p.x() << " " << p.y() << " " << p.z() << "\n";
      for (const auto& t : sphere.triangles) obj << "f " << t.x() + 1 << " " << t.y() + 1 << " " << t.z() + 1 << "\n";
    }
    scene_ = dir_ / "scene.yaml";
    // 24x24 camera 2 m above the plane, looking straight down.
    std::ofstream(scene_) << "camera:\n  width: 24\n  height: 24\n  fx: 30.0\n  fy: 30.0\n  cx: 11.5\n  cy: 11.5\n"
                             "  R: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]\n  t: [0, 0, 2]\n"
                             "model: {width: 12, height: 12, env: {height: 8, width: 16}}\n"
                             "surfaces:\n  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 20.0}\n"
                             "    albedo: 0.5\n"
                             "  - mesh: sphere.obj\n    albedo: 0.7\n"
                             "input: {encoding: srgb}\n";
    EnvImage hdri = EnvImage::Zeros(16, 32, 3);
    for (float& v : hdri.data) v = 1.0f;
    env_ = dir_ / "sky.exr";
    WriteEnvExr(env_.string(), hdri);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::pair<int, std::string> Render(const std::string& spec_text, const fs::path& out) {
    const fs::path spec = dir_ / (out.filename().string() + "_spec.yaml");
    std::ofstream(spec) << spec_text;
    return UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "--sequence", spec.string(), "-o",
                          out.string(), "--spp", "4", "--max-bounces", "1", "--exposure", "0.5", "-q"});
  }

  fs::path dir_, scene_, env_;
};

TEST_F(Sequence, DistantOccluderRecordingWithGroundTruth) {
  const fs::path out = dir_ / "distant";
  // Frame i: azimuth 11.25 + 30 i; frame 3 at 101.25 deg, the centre of env column 4 (90-112.5 deg).
  const auto [code, text] = Render("frames: 4\nfps: 10\nstart_time: \"2026-06-01T12:00:00Z\"\n"
                                   "kind: distant_occluder\nazimuth_start_deg: 11.25\nazimuth_end_deg: 101.25\n"
                                   "elevation_deg: [0, 40]\nwidth_deg: 30\ntransmission: 0\n",
                                   out);
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("frame 4/4 (t = 0.300 s"));
  RecordingReader reader = RecordingReader::Open(out.string());
  EXPECT_EQ(reader.frame_count(), 4);
  EXPECT_DOUBLE_EQ(reader.fps(), 10);
  EXPECT_EQ(reader.info().start_time, "2026-06-01T12:00:00Z");
  EXPECT_EQ(reader.info().bit_depth, 16);
  EXPECT_EQ(fs::weakly_canonical(out / reader.info().scene), fs::weakly_canonical(scene_));
  EXPECT_EQ(LoadScene(reader.info().scene).camera.width, 24);
  EXPECT_THAT(reader.info().generator_yaml, HasSubstr("distant_occluder"));
  std::vector<cv::Mat> frames;
  Frame frame;
  while (reader.Next(&frame)) {
    EXPECT_EQ(frame.image.cols, 24);
    EXPECT_EQ(frame.image.depth(), CV_16U);
    frames.push_back(frame.image.clone());
  }
  ASSERT_EQ(frames.size(), 4u);
  EXPECT_GT(cv::norm(frames[0], frames[3], cv::NORM_L1), 0);

  for (int i = 0; i < 4; ++i) {
    const YAML::Node truth = YAML::LoadFile((out / FormatFramePattern("truth/frame_%05d.yaml", i)).string());
    EXPECT_NEAR(truth["occluder"]["azimuth_deg"].as<double>(), 11.25 + 30 * i, 1e-9);
    EXPECT_DOUBLE_EQ(truth["global_scale"].as<double>(), 1.0);
    EXPECT_DOUBLE_EQ(truth["occluder"]["width_deg"].as<double>(), 30);
    ASSERT_TRUE(fs::exists(out / FormatFramePattern("truth/diff_%05d.exr", i)));
  }
  const EnvImage diff = ReadExr((out / "truth/diff_00003.exr").string());
  ASSERT_EQ(diff.height, 8);
  ASSERT_EQ(diff.width, 16);
  EXPECT_LT(diff.at(3, 4, 0), -0.5);  // elevation 0-22.5, azimuth 90-112.5: fully covered, radiance 1 -> 0
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 16; ++c) {
      const double azimuth = 22.5 * (c + 0.5);
      const bool far = std::fabs(azimuth - 101.25) > 45 || r < 1 || r > 3;
      for (int ch = 0; ch < 3; ++ch) {
        EXPECT_LE(diff.at(r, c, ch), 1e-6);
        if (far) {
          EXPECT_NEAR(diff.at(r, c, ch), 0, 1e-6) << r << "," << c;
        }
      }
    }
}

TEST_F(Sequence, JumpScaleChangesAtTheGivenFrame) {
  const fs::path out = dir_ / "jump";
  const auto [code, text] = Render("frames: 3\nfps: 5\nkind: jump\nframe_index: 1\nfactor: 2\n", out);
  ASSERT_EQ(code, 0) << text;
  std::vector<double> scales;
  for (int i = 0; i < 3; ++i)
    scales.push_back(
        YAML::LoadFile((out / FormatFramePattern("truth/frame_%05d.yaml", i)).string())["global_scale"].as<double>());
  EXPECT_EQ(scales, (std::vector<double>{1, 2, 2}));
  const EnvImage diff1 = ReadExr((out / "truth/diff_00001.exr").string());
  EXPECT_NEAR(diff1.at(0, 0, 0), 1.0, 1e-5);  // (2 - 1) * radiance 1
  const EnvImage diff0 = ReadExr((out / "truth/diff_00000.exr").string());
  EXPECT_NEAR(diff0.at(0, 0, 0), 0.0, 1e-6);
}

TEST_F(Sequence, WalkingOccluderRecordsItsDirection) {
  const fs::path out = dir_ / "walk";
  const auto [code, text] =
      Render("frames: 2\nfps: 2\nkind: walking_occluder\npath_start: [3, -1]\npath_end: [3, 1]\n", out);
  ASSERT_EQ(code, 0) << text;
  RecordingReader reader = RecordingReader::Open(out.string());
  EXPECT_EQ(reader.frame_count(), 2);
  EXPECT_TRUE(reader.info().ground_truth.diff_pattern.empty());
  const YAML::Node t0 = YAML::LoadFile((out / "truth/frame_00000.yaml").string());
  const YAML::Node t1 = YAML::LoadFile((out / "truth/frame_00001.yaml").string());
  const double expected = std::atan2(1.0, 3.0) * 180 / 3.14159265358979;
  EXPECT_NEAR(t0["occluder"]["azimuth_deg"].as<double>(), 360 - expected, 1e-6);
  EXPECT_NEAR(t1["occluder"]["azimuth_deg"].as<double>(), expected, 1e-6);
  EXPECT_NEAR(t1["occluder"]["elevation_deg"].as<double>(),
              std::atan2(0.875, std::sqrt(10.0)) * 180 / 3.14159265358979, 1e-6);
  EXPECT_GT(t1["occluder"]["width_deg"].as<double>(), 0);
  EXPECT_FALSE(t1["occluder"]["in_view"].as<bool>());
}

// Common random numbers and nothing changing: frames after the first reuse
// the first render and only the sensor runs again, so a light flicker is the
// only difference between frames and follows FlickerFactor exactly.
TEST_F(Sequence, StaticCommonSeedReusesTheRenderAndFlickers) {
  const fs::path out = dir_ / "flicker";
  const fs::path spec = dir_ / "flicker_spec.yaml";
  std::ofstream(spec) << "frames: 4\nfps: 30\nkind: static\nrender_seed: common\n";
  const auto [code, text] =
      UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "--sequence", spec.string(), "-o",
                     out.string(), "--spp", "4", "--max-bounces", "1", "--exposure", "0.5", "--linear",
                     "--flicker-depth", "0.2", "--flicker-hz", "100", "-q"});
  ASSERT_EQ(code, 0) << text;
  EXPECT_THAT(text, HasSubstr("frame 2/4 (t = 0.033 s, frame_00001.exr): the render of the frame before"));
  EXPECT_THAT(testing::ReadText(out / "recording.yaml"), HasSubstr("--flicker-depth 0.2 --flicker-hz 100"));
  auto mean = [&](int i) {
    const EnvImage f = ReadExr((out / FormatFramePattern("frame_%05d.exr", i)).string());
    double sum = 0;
    for (float v : f.data) sum += v;
    return sum / static_cast<double>(f.data.size());
  };
  SensorOptions s;
  s.flicker_depth = 0.2;
  s.flicker_hz = 100;
  const double first = mean(0);
  ASSERT_GT(first, 0);
  for (int i = 1; i < 4; ++i) {
    s.time_s = i / 30.0;
    const double f_i = FlickerFactor(s);
    s.time_s = 0;
    EXPECT_NEAR(mean(i) / first, f_i / FlickerFactor(s), 1e-5) << "frame " << i;
  }
  EXPECT_GT(std::fabs(mean(1) / first - 1), 0.05) << "the flicker must show (sin(20 pi / 3) = -0.87)";
}

// The sensor-defect options are checked before anything renders, each bad one named.
TEST_F(Sequence, BadSensorDefectsAreRefusedByName) {
  const fs::path spec = dir_ / "defects_spec.yaml";
  std::ofstream(spec) << "frames: 2\nfps: 30\nkind: static\n";
  const auto [code, text] =
      UmbraCaptured({"render", scene_.string(), "--env", env_.string(), "--sequence", spec.string(), "-o",
                     (dir_ / "defects").string(), "--spp", "4", "--prnu", "2", "--flicker-depth", "1.5",
                     "--hot-pixels", "-1", "-q"});
  EXPECT_NE(code, 0);
  EXPECT_THAT(text, HasSubstr("prnu must be in [0, 0.5], got 2"));
  EXPECT_THAT(text, HasSubstr("flicker_depth must be in [0, 1), got 1.5"));
  EXPECT_THAT(text, HasSubstr("hot_pixels"));
  EXPECT_FALSE(fs::exists(dir_ / "defects" / "recording.yaml"));
}

TEST_F(Sequence, SpecIsStrict) {
  const fs::path spec = dir_ / "bad.yaml";
  std::ofstream(spec) << "frames: 3\nfps: 5\nkind: drift\namplitude: 0.1\nperiod_s: 2\ncolour: red\n";
  try {
    LoadSequenceSpec(spec.string());
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.line(), 6);
    EXPECT_EQ(e.key(), "colour");
  }
  std::ofstream(spec) << "frames: 3\nfps: 5\nkind: drift\namplitude: 0.1\n";
  EXPECT_THROW(LoadSequenceSpec(spec.string()), ConfigError);
  std::ofstream(spec) << "frames: 3\nfps: 5\nkind: sideways\n";
  EXPECT_THROW(LoadSequenceSpec(spec.string()), ConfigError);
  std::ofstream(spec) << "frames: 4\nfps: 2\nkind: drift\namplitude: 0.5\nperiod_s: 2\n";
  const SequenceSpec drift = LoadSequenceSpec(spec.string());
  EXPECT_NEAR(drift.GlobalScale(1), 1.5, 1e-12);  // t = 0.5 s: sin(pi / 2)
  EXPECT_NEAR(drift.GlobalScale(2), 1.0, 1e-12);
}

TEST(Capsule, SpansItsHeightAndRadius) {
  const Mesh capsule = MakeCapsule(1, 2, 0, 1.75, 0.225, Albedo{});
  Eigen::Vector3f lo = capsule.positions[0], hi = capsule.positions[0];
  for (const auto& p : capsule.positions) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  EXPECT_NEAR(lo.z(), 0, 1e-6);
  EXPECT_NEAR(hi.z(), 1.75, 1e-6);
  EXPECT_NEAR(hi.x() - 1, 0.225, 1e-5);
  for (const auto& t : capsule.triangles)
    for (int k = 0; k < 3; ++k) EXPECT_LT(t[k], static_cast<int>(capsule.positions.size()));
}

}  // namespace
}  // namespace umbra
