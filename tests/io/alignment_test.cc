// Alignment (io/calibration.h: AlignObject) on a frame made by the
// independent path tracer: the bunny, rendered under a real HDRI with sensor
// noise, must be put back where it stands from a guess centimetres and
// degrees off, through lens distortion too; bad requests are refused.
#include "io/calibration.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>

#include "estimator/conventions.h"
#include "estimator/path_tracer.h"
#include "estimator/sensor.h"
#include "io/exr_io.h"
#include "io/scene_file.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

using testing::ReadText;

namespace fs = std::filesystem;

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / kPi;
}

// ------------------------------------------------------------ alignment

// The demo's geometry (a 0.2 m bunny seen from 1.26 m at 40 degrees
// elevation), at 384x384 pixels.
std::string AlignSceneYaml(const fs::path& bunny, double x, double y, double yaw_deg) {
  return fmt::format(
      "# alignment test scene\n"
      "camera:\n  width: 384\n  height: 384\n  fx: 1050.0\n  fy: 1050.0\n  cx: 191.5\n  cy: 191.5\n"
      "  R: [[1.0, 0.0, 0.0], [0.0, -0.64278761, -0.766044443], [0.0, 0.766044443, -0.64278761]]\n"
      "  t: [0.0, 0.068944, 1.257850885]\n"
      "surfaces:\n"
      "  - mesh: {}\n"
      "    name: bunny\n"
      "    # placed by hand\n"
      "    translation: [{}, {}, 0]\n"
      "    rotation: {{axis: [0, 0, 1], degrees: {}}}\n"
      "    albedo: 0.7\n"
      "  - plane: {{center: [0, 0, 0], normal: [0, 0, 1], size: 40.0}}\n"
      "    name: ground\n"
      "    albedo: 0.8\n"
      "input: {{encoding: srgb}}\n",
      bunny.string(), x, y, yaw_deg);
}

// world_from_file of the test's bunny: translation * rotation about +Z.
Eigen::Matrix4d PlacementFromYaml(double x, double y, double yaw_deg) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(yaw_deg * kPi / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(x, y, 0);
  return m;
}

// The bunny at (0.01, -0.005) rotated 20 degrees, path traced under a real
// HDRI (one interreflection), then shot noise, read noise and 8-bit sRGB.
class Alignment : public ::testing::Test {
 protected:
  static constexpr double kX = 0.01, kY = -0.005, kYaw = 20;
  static void SetUpTestSuite() {
    std::string skip;
    bunny_ = testing::AssetPath("bunny.ply", &skip);
    const fs::path hdri = testing::AssetPath("hdri/park.exr", &skip);
    if (bunny_.empty() || hdri.empty()) return;
    dir_ = testing::ScratchDir("align");
    const fs::path truth_yaml = dir_ / "truth.yaml";
    std::ofstream(truth_yaml) << AlignSceneYaml(bunny_, kX, kY, kYaw);
    const Scene truth = LoadScene(truth_yaml.string());
    EnvImage sky = ReadExr(hdri.string());
    for (float& value : sky.data) value = std::isfinite(value) ? std::max(value, 0.0f) : 0.0f;
    const EnvironmentLight env(sky.height, sky.width, sky.channels, sky.data);
    RenderOptions render;
    render.samples_per_pixel = 16;
    render.max_bounces = 1;
    const Eigen::MatrixXf linear = RenderImage(truth, env, render);
    std::vector<float> values(linear.data(), linear.data() + linear.size());
    std::nth_element(values.begin(), values.begin() + values.size() * 99 / 100, values.end());
    SensorOptions sensor;
    sensor.exposure = 0.8 / values[values.size() * 99 / 100];
    sensor.photons_per_unit = 2000;  // 1.6% shot noise at mid grey
    sensor.read_noise = 0.003;
    sensor.bits = 8;
    const Eigen::MatrixXf encoded = ApplySensor(linear, 384, 384, truth.camera, sensor);
    frame_ = cv::Mat(384, 384, CV_8UC3);
    for (int v = 0; v < 384; ++v)
      for (int u = 0; u < 384; ++u)
        for (int c = 0; c < 3; ++c)  // OpenCV's BGR
          frame_.at<cv::Vec3b>(v, u)[2 - c] = static_cast<std::uint8_t>(std::lround(255 * encoded(v * 384 + u, c)));
  }
  static void TearDownTestSuite() {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  void SetUp() override {
    if (frame_.empty()) GTEST_SKIP() << "assets missing (run scripts/setup.sh)";
  }
  // Aligns from a guess `dx, dy, dyaw` off (and `scale` in the scene file)
  // and returns the errors of the corrected placement.
  struct Outcome {
    AlignResult result;
    double position_error_m = 0, angle_error_deg = 0, scale = 1;
  };
  static Outcome AlignFrom(double dx, double dy, double dyaw, double scale, bool fit_scale) {
    const fs::path guess_yaml = dir_ / "guess.yaml";
    std::string yaml = AlignSceneYaml(bunny_, kX + dx, kY + dy, kYaw + dyaw);
    if (scale != 1) yaml.replace(yaml.find("    albedo: 0.7"), 0, fmt::format("    scale: {}\n", scale));
    std::ofstream(guess_yaml) << yaml;
    AlignOptions options;
    options.object = "bunny";
    options.fit_scale = fit_scale;
    Outcome o;
    o.result = AlignObject(LoadScene(guess_yaml.string()), frame_, options);
    Eigen::Matrix4d guess = PlacementFromYaml(kX + dx, kY + dy, kYaw + dyaw);
    guess.topLeftCorner<3, 3>() *= scale;
    const Eigen::Matrix4d aligned = DeltaTransform(o.result.delta, o.result.pivot_in_world) * guess;
    const Eigen::Matrix4d expected = PlacementFromYaml(kX, kY, kYaw);
    o.scale = aligned.topLeftCorner<3, 3>().col(0).norm();
    o.position_error_m = (aligned.topRightCorner<3, 1>() - expected.topRightCorner<3, 1>()).norm();
    o.angle_error_deg = AngleDeg(aligned.topLeftCorner<3, 3>() / o.scale, expected.topLeftCorner<3, 3>());
    const AlignResult& r = o.result;
    std::printf("align from (%+.0f mm, %+.0f mm, %+.0f deg, scale %.3f): error %.3f mm, %.3f deg, scale %.4f; "
                "contrast %.4f -> %.4f; residual mean %.2f px, p90 %.2f px; %d silhouettes in %.1f s\n",
                dx * 1000, dy * 1000, dyaw, scale, o.position_error_m * 1000, o.angle_error_deg, o.scale,
                r.contrast_before, r.contrast_after, r.residual_mean_px, r.residual_p90_px, r.evaluations,
                r.seconds);
    return o;
  }
  static fs::path bunny_, dir_;
  static cv::Mat frame_;
};
fs::path Alignment::bunny_, Alignment::dir_;
cv::Mat Alignment::frame_;

TEST_F(Alignment, ConvergesFromCentimetresAndDegreesOff) {
  for (const auto& [dx, dy, dyaw] : {std::array<double, 3>{0.02, -0.015, 10}, std::array<double, 3>{-0.025, -0.01, -10},
                                     std::array<double, 3>{0.0, 0.03, 8}}) {
    const Outcome o = AlignFrom(dx, dy, dyaw, 1.0, false);
    EXPECT_LT(o.position_error_m, 0.002) << dx << " " << dy << " " << dyaw;
    EXPECT_LT(o.angle_error_deg, 0.5) << dx << " " << dy << " " << dyaw;
    EXPECT_GT(o.result.contrast_after, 2 * o.result.contrast_before);
    EXPECT_LT(o.result.residual_mean_px, 1.0);
    EXPECT_GT(o.result.contour_pixels, 300);
  }
}

TEST_F(Alignment, FitsAUniformScale) {
  const Outcome o = AlignFrom(0.015, 0.01, -6, 1.05, true);
  EXPECT_NEAR(o.scale, 1.0, 0.005);
  EXPECT_LT(o.position_error_m, 0.002);
  EXPECT_LT(o.angle_error_deg, 0.5);
}

// A distorted lens: the frame is undistorted before matching, and the
// silhouettes for the overlay are mapped back into the frame's own pixels.
TEST_F(Alignment, WorksThroughLensDistortion) {
  auto with_distortion = [](std::string yaml) {
    yaml.replace(yaml.find("  R: ["), 0, "  distortion: [-0.22, 0.06, 0.0005, -0.0004, 0.0]\n");
    return yaml;
  };
  const fs::path truth_yaml = dir_ / "distorted_truth.yaml", guess_yaml = dir_ / "distorted_guess.yaml";
  std::ofstream(truth_yaml) << with_distortion(AlignSceneYaml(bunny_, kX, kY, kYaw));
  std::ofstream(guess_yaml) << with_distortion(AlignSceneYaml(bunny_, kX - 0.02, kY + 0.02, kYaw + 10));
  const Scene truth = LoadScene(truth_yaml.string());
  RenderOptions render;
  render.samples_per_pixel = 16;
  render.max_bounces = 0;
  const Eigen::MatrixXf linear = RenderImage(truth, EnvironmentLight::Constant(Eigen::Vector3f::Constant(1.0f)), render);
  SensorOptions sensor;
  sensor.exposure = 0.9;
  sensor.photons_per_unit = 2000;
  sensor.read_noise = 0.003;
  sensor.bits = 8;
  const Eigen::MatrixXf encoded = ApplySensor(linear, 384, 384, truth.camera, sensor);
  cv::Mat frame(384, 384, CV_8UC1);
  for (int v = 0; v < 384; ++v)
    for (int u = 0; u < 384; ++u) frame.at<std::uint8_t>(v, u) = static_cast<std::uint8_t>(std::lround(255 * encoded(v * 384 + u, 0)));
  AlignOptions options;
  const AlignResult r = AlignObject(LoadScene(guess_yaml.string()), frame, options);
  const Eigen::Matrix4d aligned = DeltaTransform(r.delta, r.pivot_in_world) * PlacementFromYaml(kX - 0.02, kY + 0.02, kYaw + 10);
  const Eigen::Matrix4d expected = PlacementFromYaml(kX, kY, kYaw);
  const double position_error = (aligned.topRightCorner<3, 1>() - expected.topRightCorner<3, 1>()).norm();
  const double angle_error = AngleDeg(aligned.topLeftCorner<3, 3>(), expected.topLeftCorner<3, 3>());
  std::printf("distorted lens: error %.3f mm, %.3f deg; residual mean %.2f px\n", position_error * 1000, angle_error,
              r.residual_mean_px);
  EXPECT_LT(position_error, 0.002);
  EXPECT_LT(angle_error, 0.5);
  // The aligned contour, in the distorted frame's pixels, sits on its edges.
  cv::Mat edges;
  cv::Canny(frame, edges, 20, 40);
  cv::Mat distance;
  cv::distanceTransform(edges == 0, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  double mean = 0;
  for (const cv::Point& p : r.contour_after) mean += distance.at<float>(p) / r.contour_after.size();
  EXPECT_LT(mean, 1.5);
}

TEST_F(Alignment, RefusesAnUnknownObjectAndAFrameOfAnotherShape) {
  const fs::path yaml = dir_ / "refuse.yaml";
  std::ofstream(yaml) << AlignSceneYaml(bunny_, kX, kY, kYaw);
  const Scene scene = LoadScene(yaml.string());
  AlignOptions options;
  options.object = "rabbit";
  try {
    AlignObject(scene, frame_, options);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no surface named 'rabbit' (surfaces: 'bunny', 'ground')"), std::string::npos)
        << e.what();
  }
  options.object = "";  // the only mesh: fine
  cv::Mat wide;
  cv::resize(frame_, wide, cv::Size(384, 288));
  try {
    AlignObject(scene, wide, options);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("the frame is 384x288 but the camera is 384x384"), std::string::npos)
        << e.what();
  }
}


}  // namespace
}  // namespace umbra
