// `umbra calibrate` and `umbra align` end to end, in-process, the way a user
// sets up a site: the pattern PNG printed by `--make-pattern` becomes the
// texture of a sheet (an OBJ with uvs, placed by the scene file) that
// `umbra render` path traces from several cameras; calibrate must give the
// cameras back and write scene files that load; align must put the bunny
// back where it stands in a rendered, noisy frame. Bad inputs fail with a
// message naming the image.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "cli/commands.h"
#include "estimator/conventions.h"
#include "io/calibration.h"
#include "io/exr_io.h"
#include "io/scene_file.h"
#include "tests/support/test_support.h"
#include "tests/support/umbra_cli.h"

namespace umbra {
namespace {

using testing::ReadText;
using testing::UmbraCaptured;

namespace fs = std::filesystem;
using ::testing::HasSubstr;

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / kPi;
}

std::string Row(const Eigen::Matrix3d& m, int r) { return fmt::format("[{:.12g}, {:.12g}, {:.12g}]", m(r, 0), m(r, 1), m(r, 2)); }

// A camera block for the scene YAML.
std::string CameraBlock(const CameraModel& c) {
  std::string s = fmt::format("camera:\n  width: {}\n  height: {}\n  fx: {}\n  fy: {}\n  cx: {}\n  cy: {}\n", c.width,
                              c.height, c.fx, c.fy, c.cx, c.cy);
  const Eigen::Matrix3d& r = c.camera_from_world_rotation;
  const Eigen::Vector3d& t = c.camera_from_world_translation;
  s += "  R: [" + Row(r, 0) + ", " + Row(r, 1) + ", " + Row(r, 2) + "]\n";
  s += fmt::format("  t: [{:.12g}, {:.12g}, {:.12g}]\n", t.x(), t.y(), t.z());
  return s;
}

// The camera with `intrinsics` at `eye`, turned so that `target` appears at
// image point `at`, rolled about its optical axis.
CameraModel PlaceCamera(const CameraModel& intrinsics, const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                        double roll_deg, const Eigen::Vector2d& at) {
  CameraModel c = intrinsics;
  const Eigen::Matrix3d look = CameraFromWorldLookAt(eye, target, Eigen::Vector3d::UnitZ());
  const Eigen::Vector3d wanted((at.x() - c.cx) / c.fx, (at.y() - c.cy) / c.fy, 1.0);
  const Eigen::Matrix3d turn = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), wanted).toRotationMatrix();
  const Eigen::Matrix3d roll = Eigen::AngleAxisd(roll_deg * kPi / 180.0, wanted.normalized()).toRotationMatrix();
  c.camera_from_world_rotation = roll * turn * look;
  c.camera_from_world_translation = -c.camera_from_world_rotation * eye;
  return c;
}

// The site: the printed sheet lying on a grey floor, pattern origin at
// (0.05, -0.02), turned 30 degrees; views rendered by `umbra render`.
class SetupCli : public ::testing::Test {
 protected:
  static constexpr int kViews = 10;
  static void SetUpTestSuite() {
    dir_ = new fs::path(testing::ScratchDir("setup_cli"));
    const fs::path& d = *dir_;
    // The pattern, 40 px per 25 mm square, as the user would print it.
    auto [code, out] = UmbraCaptured({"calibrate", "--make-pattern", (d / "pattern.png").string(), "--dpi", "40.64"});
    ASSERT_EQ(code, 0) << out;
    ChessboardSpec spec;
    const PatternImage p = MakeChessboardImage(spec, 40.64, 0.0125);  // what the command wrote
    ASSERT_EQ(p.px_per_square, 40);
    ASSERT_EQ(cv::imread((d / "pattern.png").string(), cv::IMREAD_UNCHANGED).size(), p.image.size());
    // The sheet in the pattern frame, uv (0,0) at the print's bottom-left.
    const double left = -p.origin_px.x() * p.metres_per_px, top = p.origin_px.y() * p.metres_per_px;
    const double right = left + p.width_m(), bottom = top - p.height_m();
    std::ofstream(d / "sheet.obj") << fmt::format(
        "v {0} {2} 0\nv {1} {2} 0\nv {1} {3} 0\nv {0} {3} 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n",
        left, right, bottom, top);
    surfaces_ = new std::string(
        "surfaces:\n"
        "  - mesh: sheet.obj\n"
        "    name: sheet\n"
        "    translation: [0.05, -0.02, 0]\n"
        "    rotation: {axis: [0, 0, 1], degrees: 30}\n"
        "    albedo: {texture: pattern.png}\n"
        "  - plane: {center: [0, 0, -0.001], normal: [0, 0, 1], size: 10.0}\n"
        "    name: floor\n"
        "    albedo: 0.3\n"
        "input: {encoding: srgb}\n");
    EnvImage sky = EnvImage::Zeros(8, 16, 3);
    for (float& v : sky.data) v = 1.0f;
    WriteEnvExr((d / "sky.exr").string(), sky);

    intrinsics_ = new CameraModel;
    intrinsics_->width = 640;
    intrinsics_->height = 480;
    intrinsics_->fx = 600;
    intrinsics_->fy = 603;
    intrinsics_->cx = 322.5;
    intrinsics_->cy = 236.0;
    PatternPlacement placement;
    placement.x = 0.05;
    placement.y = -0.02;
    placement.yaw_deg = 30;
    const Eigen::Vector3d centre = placement.ToWorld({0.1, 0.0625, 0});
    const Eigen::Vector2d middle(320, 240), shift(51, 29);
    const Eigen::Vector2d positions[5] = {middle, middle + shift, middle - shift,
                                          middle + Eigen::Vector2d(shift.x(), -shift.y()),
                                          middle + Eigen::Vector2d(-shift.x(), shift.y())};
    images_ = new std::vector<std::string>;
    for (int k = 0; k <= kViews; ++k) {
      CameraModel camera;
      if (k < kViews) {  // tilted from every side, rolled all the way round
        const double azimuth = (360.0 / kViews * k + 10) * kPi / 180, tilt = (k % 2 ? 50.0 : 30.0) * kPi / 180;
        const Eigen::Vector3d eye = centre + (0.5 + 0.04 * (k % 3)) * Eigen::Vector3d(std::sin(tilt) * std::cos(azimuth),
                                                                                    std::sin(tilt) * std::sin(azimuth),
                                                                                    std::cos(tilt));
        camera = PlaceCamera(*intrinsics_, eye, centre, std::fmod(73.0 * k, 360.0) - 180, positions[k % 5]);
      } else {  // the ground view, oblique
        camera = PlaceCamera(*intrinsics_, centre + Eigen::Vector3d(-0.12, -0.42, 0.36), centre, 0, middle);
        truth_ = new CameraModel(camera);
      }
      const fs::path scene = d / fmt::format("view{}.yaml", k);
      std::ofstream(scene) << CameraBlock(camera) << *surfaces_;
      const fs::path image = d / (k < kViews ? fmt::format("view{}.png", k) : std::string("ground.png"));
      auto [rc, text] = UmbraCaptured({"render", scene.string(), "--env", (d / "sky.exr").string(), "-o", image.string(),
                               "--spp", "4", "--max-bounces", "0", "--exposure", "0.9", "--photons-per-unit", "4000",
                               "--read-noise", "0.002", "--bits", "8", "--seed", std::to_string(k + 1), "-q"});
      ASSERT_EQ(rc, 0) << text;
      if (k < kViews)
        images_->push_back(image.string());
      else
        ground_ = new std::string(image.string());
    }
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  void SetUp() override {
    if (!ground_) GTEST_FAIL() << "set-up failed";
  }
  static std::vector<std::string> Calibrate(std::vector<std::string> args) {
    std::vector<std::string> all = {"calibrate"};
    all.insert(all.end(), args.begin(), args.end());
    return all;
  }
  static fs::path* dir_;
  static std::string* surfaces_;
  static CameraModel *intrinsics_, *truth_;
  static std::vector<std::string>* images_;
  static std::string* ground_;
};
fs::path* SetupCli::dir_ = nullptr;
std::string* SetupCli::surfaces_ = nullptr;
CameraModel* SetupCli::intrinsics_ = nullptr;
CameraModel* SetupCli::truth_ = nullptr;
std::vector<std::string>* SetupCli::images_ = nullptr;
std::string* SetupCli::ground_ = nullptr;

TEST_F(SetupCli, MakePatternStatesItsSizeAndRefusesAmbiguousBoards) {
  const fs::path& d = *dir_;
  auto [code, out] = UmbraCaptured({"calibrate", "--make-pattern", (d / "board.pdf").string(), "--squares", "10x7",
                            "--square-mm", "30"});
  ASSERT_EQ(code, 0) << out;
  EXPECT_THAT(out, HasSubstr("9x6 inner corners (10x7 squares of 30 mm)"));
  EXPECT_THAT(out, HasSubstr("330.0 x 240.0 mm"));
  EXPECT_THAT(out, HasSubstr("--pattern 9x6"));
  EXPECT_EQ(ReadText(d / "board.pdf").rfind("%PDF", 0), 0u);
  std::tie(code, out) = UmbraCaptured({"calibrate", "--make-pattern", (d / "pattern300.png").string()});
  ASSERT_EQ(code, 0) << out;
  EXPECT_THAT(out, HasSubstr("3246x2361 px at 299.72 dpi"));
  std::tie(code, out) = UmbraCaptured({"calibrate", "--make-pattern", (d / "bad.png").string(), "--pattern", "8x6"});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("ambiguous"));
  std::tie(code, out) = UmbraCaptured({"calibrate", "--make-pattern", (d / "bad.jpg").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("must end in .png or .pdf"));
}

TEST_F(SetupCli, CalibrateRecoversTheCameraAndWritesSceneFiles) {
  const fs::path& d = *dir_;
  const fs::path camera_yaml = d / "camera.yaml", template_yaml = d / "site.yaml", site = d / "out" / "site.yaml";
  fs::create_directories(d / "out");
  std::ofstream(template_yaml) << "# my site\n" << CameraBlock(*intrinsics_) << *surfaces_;
  std::vector<std::string> args = *images_;
  for (const char* a : {"--pattern", "9x6", "--square-mm", "25", "--placement", "0.05,-0.02,30"}) args.push_back(a);
  args.insert(args.end(), {"--ground", *ground_, "-o", camera_yaml.string(), "--scene", template_yaml.string(),
                           "--scene-out", site.string()});
  auto [code, out] = UmbraCaptured(Calibrate(args));
  ASSERT_EQ(code, 0) << out;
  std::printf("%s", out.c_str());
  EXPECT_THAT(out, HasSubstr("RMS reprojection error"));
  EXPECT_THAT(out, HasSubstr("view3.png"));
  EXPECT_THAT(out, HasSubstr("(ground)"));
  EXPECT_TRUE(fs::exists(d / "camera_ground.png")) << out;
  const CameraModel& t = *truth_;
  // The copy of the scene with the new camera loads (its relative mesh and
  // texture names rewritten for out/) and holds the true camera.
  const Scene scene = LoadScene(site.string());
  const CameraModel& c = scene.camera;
  std::printf("cli calibrate: fx %.3f fy %.3f cx %.3f cy %.3f; rotation error %.4f deg, centre error %.3f mm\n", c.fx,
              c.fy, c.cx, c.cy, AngleDeg(c.camera_from_world_rotation, t.camera_from_world_rotation),
              1000 * (c.CenterInWorld() - t.CenterInWorld()).norm());
  EXPECT_LT(std::abs(c.fx / t.fx - 1), 0.005);
  EXPECT_LT(std::abs(c.fy / t.fy - 1), 0.005);
  EXPECT_LT(std::abs(c.cx / t.cx - 1), 0.005);
  EXPECT_LT(std::abs(c.cy / t.cy - 1), 0.005);
  EXPECT_LT(AngleDeg(c.camera_from_world_rotation, t.camera_from_world_rotation), 0.2);
  EXPECT_LT((c.CenterInWorld() - t.CenterInWorld()).norm(), 0.002);
  EXPECT_EQ(scene.surfaces.size(), 2u);
  const std::string site_text = ReadText(site);
  EXPECT_THAT(site_text, HasSubstr("# my site"));
  EXPECT_THAT(site_text, HasSubstr("mesh: ../sheet.obj"));
  EXPECT_THAT(site_text, HasSubstr("texture: ../pattern.png"));
  // camera.yaml is the same camera block.
  const CameraModel k = ReadCameraIntrinsics(camera_yaml.string());
  EXPECT_DOUBLE_EQ(k.fx, c.fx);

  // Known intrinsics: from that file, or given as numbers; only the ground image.
  std::tie(code, out) = UmbraCaptured(Calibrate({"--intrinsics-from", camera_yaml.string(), "--ground", *ground_,
                                         "--placement", "0.05,-0.02,30", "-o", (d / "camera2.yaml").string()}));
  ASSERT_EQ(code, 0) << out;
  EXPECT_THAT(out, HasSubstr("known intrinsics"));
  std::tie(code, out) = UmbraCaptured(Calibrate({"--fx", "600", "--fy", "603", "--cx", "322.5", "--cy", "236", "--ground",
                                         *ground_, "--placement", "0.05,-0.02,30", "-o", (d / "camera3.yaml").string(),
                                         "--scene", template_yaml.string(), "--scene-out", (d / "site3.yaml").string()}));
  ASSERT_EQ(code, 0) << out;
  const Scene known = LoadScene((d / "site3.yaml").string());
  EXPECT_LT(AngleDeg(known.camera.camera_from_world_rotation, t.camera_from_world_rotation), 0.2);
  EXPECT_LT((known.camera.CenterInWorld() - t.CenterInWorld()).norm(), 0.002);
}

TEST_F(SetupCli, CalibrateRefusesBadInputsNamingTheImage) {
  const fs::path& d = *dir_;
  const std::string out_yaml = (d / "bad.yaml").string();
  const fs::path blank = d / "blank.png", small = d / "small.png";
  cv::imwrite(blank.string(), cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)));
  cv::Mat half;
  cv::resize(cv::imread((*images_)[1]), half, cv::Size(320, 240), 0, 0, cv::INTER_AREA);
  cv::imwrite(small.string(), half);
  const std::vector<std::string> common = {"--ground", *ground_, "-o", out_yaml};
  auto run = [&](std::vector<std::string> args) {
    args.insert(args.end(), common.begin(), common.end());
    return UmbraCaptured(Calibrate(args));
  };
  auto [code, out] = run({(*images_)[0], blank.string(), (*images_)[2]});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("blank.png: no 9x6 chessboard found"));
  std::tie(code, out) = run({(*images_)[0]});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("only 2 images of the pattern"));
  std::tie(code, out) = run({(*images_)[0], (*images_)[2], "--pattern", "7x4"});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("view0.png: no 7x4 chessboard found (one of 9x6 inner corners is visible"));
  EXPECT_THAT(out, HasSubstr("ground.png"));
  EXPECT_THAT(out, HasSubstr("3 of 3 images cannot be used"));
  std::tie(code, out) = run({(*images_)[0], small.string(), (*images_)[2]});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("small.png: image is 320x240 but"));
  std::tie(code, out) = run({(*images_)[0], "--fx", "600", "--fy", "600", "--cx", "320", "--cy", "240"});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("leave them out"));
  std::tie(code, out) = UmbraCaptured(Calibrate({(*images_)[0], (*images_)[2], "-o", out_yaml}));
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("--ground IMAGE is required"));
  EXPECT_FALSE(fs::exists(out_yaml));
}

TEST(SetupCliAlign, AlignPutsTheBunnyBackAndWritesTheSceneCopy) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  UMBRA_REQUIRE_ASSET(park, "hdri/park.exr");
  const fs::path d = testing::ScratchDir("setup_cli_align");
  fs::create_directories(d / "aligned");
  const std::string mesh = fs::relative(bunny, d).generic_string();
  auto scene_yaml = [&](double x, double y, double yaw) {
    return fmt::format(
        "camera:\n  width: 384\n  height: 384\n  fx: 1050.0\n  fy: 1050.0\n  cx: 191.5\n  cy: 191.5\n"
        "  R: [[1.0, 0.0, 0.0], [0.0, -0.64278761, -0.766044443], [0.0, 0.766044443, -0.64278761]]\n"
        "  t: [0.0, 0.068944, 1.257850885]\n"
        "surfaces:\n  - mesh: {}\n    name: bunny\n    translation: [{}, {}, 0]\n"
        "    rotation: {{axis: [0, 0, 1], degrees: {}}}\n    albedo: 0.7\n"
        "  - plane: {{center: [0, 0, 0], normal: [0, 0, 1], size: 40.0}}\n    name: ground\n    albedo: 0.8\n"
        "input: {{encoding: srgb}}\n",
        mesh, x, y, yaw);
  };
  std::ofstream(d / "truth.yaml") << scene_yaml(-0.01, 0.01, -15);
  std::ofstream(d / "guess.yaml") << scene_yaml(-0.01 - 0.022, 0.01 + 0.012, -15 - 10);
  const fs::path frame = d / "frame.png";
  auto [code, out] = UmbraCaptured({"render", (d / "truth.yaml").string(), "--env", park.string(), "-o", frame.string(),
                            "--spp", "16", "--max-bounces", "1", "--exposure", "0.6", "--photons-per-unit", "2000",
                            "--read-noise", "0.003", "--bits", "8", "-q"});
  ASSERT_EQ(code, 0) << out;
  const fs::path aligned = d / "aligned" / "scene.yaml";
  std::tie(code, out) =
      UmbraCaptured({"align", (d / "guess.yaml").string(), frame.string(), "--object", "bunny", "-o", aligned.string()});
  ASSERT_EQ(code, 0) << out;
  std::printf("%s", out.c_str());
  EXPECT_THAT(out, HasSubstr("aligned 'bunny' to"));
  EXPECT_THAT(out, HasSubstr("residual: contour to the nearest frame edge"));
  EXPECT_TRUE(fs::exists(d / "aligned" / "scene_align.png"));
  // The written placement is the true one.
  const YAML::Node root = YAML::LoadFile(aligned.string());
  const YAML::Node item = root["surfaces"][0];
  const Eigen::Vector3d translation(item["translation"][0].as<double>(), item["translation"][1].as<double>(),
                                    item["translation"][2].as<double>());
  const Eigen::Vector3d axis(item["rotation"]["axis"][0].as<double>(), item["rotation"]["axis"][1].as<double>(),
                             item["rotation"]["axis"][2].as<double>());
  const double degrees = item["rotation"]["degrees"].as<double>();
  std::printf("written: translation (%.5f, %.5f, %.5f), rotation %.4f deg about (%.4f, %.4f, %.4f)\n", translation.x(),
              translation.y(), translation.z(), degrees, axis.x(), axis.y(), axis.z());
  EXPECT_LT((translation - Eigen::Vector3d(-0.01, 0.01, 0)).norm(), 0.002);
  const Eigen::Matrix3d rotation = Eigen::AngleAxisd(degrees * kPi / 180, axis.normalized()).toRotationMatrix();
  EXPECT_LT(AngleDeg(rotation, Eigen::AngleAxisd(-15 * kPi / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix()), 0.5);
  EXPECT_EQ(item["mesh"].as<std::string>(), "../" + mesh);  // rewritten for the output folder
  EXPECT_NO_THROW(LoadScene(aligned.string()));

  // An unknown object is refused, naming the surfaces.
  std::tie(code, out) = UmbraCaptured({"align", (d / "guess.yaml").string(), frame.string(), "--object", "teapot", "-o",
                               (d / "x.yaml").string()});
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("no surface named 'teapot' (surfaces: 'bunny', 'ground')"));
  fs::remove_all(d);
}

}  // namespace
}  // namespace umbra
