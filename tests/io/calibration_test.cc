// Calibration (io/calibration.h) on frames made by the independent path
// tracer: a chessboard texture (the very image `umbra calibrate
// --make-pattern` prints) on a plane, seen by known cameras, must give back
// those cameras, with and without lens distortion; bad inputs are refused
// naming the image.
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

// The printed pattern as a textured plane placed in the world: paper white
// 0.85, ink 0.04 (linear albedo), lying on z = placement.z.
Mesh PatternMesh(const PatternImage& p, const PatternPlacement& placement) {
  auto texture = std::make_shared<Texture>();
  texture->width = p.image.cols;
  texture->height = p.image.rows;
  texture->texels.resize(static_cast<size_t>(p.image.cols) * p.image.rows);
  for (int r = 0; r < p.image.rows; ++r)
    for (int c = 0; c < p.image.cols; ++c)
      texture->texels[static_cast<size_t>(r) * p.image.cols + c].setConstant(p.image.at<std::uint8_t>(r, c) ? 0.85f : 0.04f);
  Albedo albedo;
  albedo.texture = texture;
  // Pixel edge (x, y) of the image is at pattern (x - ox, oy - y) * metres_per_px.
  const double left = -p.origin_px.x() * p.metres_per_px, top = p.origin_px.y() * p.metres_per_px;
  const Eigen::Vector3d centre(left + p.width_m() / 2, top - p.height_m() / 2, 0);
  Mesh mesh = MakePlane(centre, Eigen::Vector3d::UnitZ(), p.width_m(), p.height_m(), albedo, "pattern");
  for (Eigen::Vector3f& v : mesh.positions) v = placement.ToWorld(v.cast<double>()).cast<float>();
  return mesh;
}

// A camera with the given intrinsics at `eye`, turned so that `target`
// appears at image point `at` (pixels), rolled about its optical axis.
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

// Renders the scene's camera and a camera sensor (shot and read noise,
// 8-bit sRGB) into an 8-bit grey PNG.
void RenderToPng(const Scene& scene, const EnvironmentLight& env, int spp, int bounces, double exposure,
                 std::uint64_t seed, const fs::path& path) {
  RenderOptions render;
  render.samples_per_pixel = spp;
  render.max_bounces = bounces;
  render.seed = seed;
  const Eigen::MatrixXf linear = RenderImage(scene, env, render);
  SensorOptions sensor;
  sensor.exposure = exposure;
  sensor.photons_per_unit = 4000;
  sensor.read_noise = 0.002;
  sensor.bits = 8;
  sensor.seed = seed;
  const Eigen::MatrixXf frame = ApplySensor(linear, scene.camera.width, scene.camera.height, scene.camera, sensor);
  cv::Mat image(scene.camera.height, scene.camera.width, CV_8UC1);
  for (int v = 0; v < image.rows; ++v)
    for (int u = 0; u < image.cols; ++u)
      image.at<std::uint8_t>(v, u) =
          static_cast<std::uint8_t>(std::lround(255 * frame(static_cast<Eigen::Index>(v) * image.cols + u, 0)));
  ASSERT_TRUE(cv::imwrite(path.string(), image)) << path;
}

// Where `camera` (with its distortion) sees world points, pixels.
std::vector<cv::Point2d> ProjectWith(const CameraModel& camera, const std::vector<Eigen::Vector3d>& world) {
  cv::Mat rmat(3, 3, CV_64F), tvec(3, 1, CV_64F), rvec;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) rmat.at<double>(r, c) = camera.camera_from_world_rotation(r, c);
    tvec.at<double>(r) = camera.camera_from_world_translation[r];
  }
  cv::Rodrigues(rmat, rvec);
  const cv::Mat K = (cv::Mat_<double>(3, 3) << camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  std::vector<cv::Point3d> points;
  for (const Eigen::Vector3d& p : world) points.emplace_back(p.x(), p.y(), p.z());
  std::vector<cv::Point2d> out;
  cv::projectPoints(points, rvec, tvec, K, camera.distortion, out);
  return out;
}

// Largest distance, pixels, between what the estimated camera predicts for
// the pattern's world corners and where the true camera sees them.
double WorstPrediction(const CameraModel& estimate, const CameraModel& truth, const ChessboardSpec& spec,
                       const PatternPlacement& placement) {
  std::vector<Eigen::Vector3d> world;
  for (const Eigen::Vector3d& p : ChessboardCornersInPattern(spec)) world.push_back(placement.ToWorld(p));
  const std::vector<cv::Point2d> a = ProjectWith(estimate, world), b = ProjectWith(truth, world);
  double worst = 0;
  for (size_t k = 0; k < a.size(); ++k) worst = std::max(worst, cv::norm(a[k] - b[k]));
  return worst;
}

// ------------------------------------------------------------ calibration on rendered views

constexpr int kViews = 12;

struct RenderedViews {
  fs::path dir;
  ChessboardSpec spec;
  PatternPlacement placement;
  CameraModel truth;  // the ground view's camera
  std::vector<CameraModel> cameras;  // the other views' cameras
  std::vector<std::string> images;
  std::string ground;
};

// kViews tilted views of the pattern (placed at `placement`) plus the ground
// view, with the intrinsics (and distortion) of `intrinsics`.
struct ViewPlan {
  int views = 12;
  double distance = 0.45;    // metres from the pattern centre (+0.04 m every third view)
  double tilt_low = 30, tilt_high = 50;  // degrees from vertical, alternating
  double shift_x = 0.08, shift_y = 0.06;  // pattern centre offset in the image, fractions of width/height
};

RenderedViews RenderViews(const std::string& name, const CameraModel& intrinsics, const ViewPlan& plan = {}) {
  RenderedViews v;
  v.dir = testing::ScratchDir(name);
  v.spec.square_m = 0.025;  // 9x6
  v.placement.x = 0.05;
  v.placement.y = -0.02;
  v.placement.yaw_deg = 30;
  // 40 px per square: texels of 0.6 mm, finer than the views' pixels.
  const PatternImage pattern = MakeChessboardImage(v.spec, 40 * 25.4 / 25, 0.0125);
  WritePatternPng((v.dir / "pattern.png").string(), pattern);
  Scene scene;
  scene.source = name;
  scene.surfaces.push_back(PatternMesh(pattern, v.placement));
  Albedo floor;
  floor.constant.setConstant(0.3f);
  scene.surfaces.push_back(MakePlane({0, 0, -0.001}, {0, 0, 1}, 10, 10, floor, "floor"));
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Constant(1.0f));
  const Eigen::Vector3d centre = v.placement.ToWorld({4 * v.spec.square_m, 2.5 * v.spec.square_m, 0});
  // Views tilted 30 or 50 degrees from every side and rolled all the way
  // round (tilts about both image axes: without them the principal point is
  // poorly determined), the pattern in the middle and in each quadrant.
  const Eigen::Vector2d middle(intrinsics.width / 2.0, intrinsics.height / 2.0);
  const Eigen::Vector2d quadrant(plan.shift_x * intrinsics.width, plan.shift_y * intrinsics.height);
  const Eigen::Vector2d positions[5] = {middle, middle + quadrant, middle - quadrant,
                                        middle + Eigen::Vector2d(quadrant.x(), -quadrant.y()),
                                        middle + Eigen::Vector2d(-quadrant.x(), quadrant.y())};
  const Eigen::Vector3d paper[4] = {
      v.placement.ToWorld({-1.5 * v.spec.square_m, -1.5 * v.spec.square_m, 0}),
      v.placement.ToWorld({9.5 * v.spec.square_m, -1.5 * v.spec.square_m, 0}),
      v.placement.ToWorld({9.5 * v.spec.square_m, 6.5 * v.spec.square_m, 0}),
      v.placement.ToWorld({-1.5 * v.spec.square_m, 6.5 * v.spec.square_m, 0})};
  for (int k = 0; k < plan.views; ++k) {
    const double azimuth = (360.0 / plan.views * k + 10) * kPi / 180;
    const double tilt = (k % 2 ? plan.tilt_high : plan.tilt_low) * kPi / 180;
    // Back off until the whole sheet is in view.
    bool inside = false;
    for (int attempt = 0; attempt < 8 && !inside; ++attempt) {
      const double distance = plan.distance + 0.04 * (k % 3) + 0.04 * attempt;
      const Eigen::Vector3d eye =
          centre + distance * Eigen::Vector3d(std::sin(tilt) * std::cos(azimuth), std::sin(tilt) * std::sin(azimuth),
                                              std::cos(tilt));
      scene.camera = PlaceCamera(intrinsics, eye, centre, std::fmod(73.0 * k, 360.0) - 180, positions[k % 5]);
      inside = true;
      for (const Eigen::Vector3d& corner : paper) {
        double u, w;
        CameraModel pinhole = scene.camera;
        pinhole.distortion.clear();
        inside = inside && pinhole.Project(corner, &u, &w) && u > 4 && w > 4 && u < intrinsics.width - 5 &&
                 w < intrinsics.height - 5;
      }
    }
    EXPECT_TRUE(inside) << "view " << k << ": the paper leaves the image";
    v.cameras.push_back(scene.camera);
    const fs::path path = v.dir / ("view" + std::to_string(k) + ".png");
    RenderToPng(scene, env, 4, 0, 0.9, 100 + k, path);
    v.images.push_back(path.string());
  }
  // The ground view: oblique, as a camera watching an object on the table.
  scene.camera = PlaceCamera(intrinsics, centre + Eigen::Vector3d(-0.12, -0.42, 0.36), centre, 0, middle);
  v.truth = scene.camera;
  v.ground = (v.dir / "ground.png").string();
  RenderToPng(scene, env, 4, 0, 0.9, 99, v.ground);
  return v;
}

CameraModel TestIntrinsics() {
  CameraModel c;
  c.width = 640;
  c.height = 480;
  c.fx = 600;
  c.fy = 603;
  c.cx = 322.5;
  c.cy = 236.0;
  return c;
}

class Calibration : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { views_ = new RenderedViews(RenderViews("calibration", TestIntrinsics())); }
  static void TearDownTestSuite() {
    fs::remove_all(views_->dir);
    delete views_;
  }
  static RenderedViews* views_;
};
RenderedViews* Calibration::views_ = nullptr;

TEST_F(Calibration, RecoversIntrinsicsAndPoseFromRenderedViews) {
  const RenderedViews& v = *views_;
  CalibrationOptions options;
  options.pattern = v.spec;
  options.placement = v.placement;
  const CalibrationResult r = CalibrateFromImages(v.images, v.ground, options);
  const CameraModel& c = r.camera;
  const CameraModel& t = v.truth;
  std::printf("fx %.3f fy %.3f cx %.3f cy %.3f (true %.1f %.1f %.1f %.1f); RMS %.4f px over %d views\n", c.fx, c.fy,
              c.cx, c.cy, t.fx, t.fy, t.cx, t.cy, r.rms_px, r.views);
  EXPECT_EQ(r.views, kViews + 1);
  EXPECT_LT(std::abs(c.fx / t.fx - 1), 0.005);
  EXPECT_LT(std::abs(c.fy / t.fy - 1), 0.005);
  EXPECT_LT(std::abs(c.cx / t.cx - 1), 0.005);
  EXPECT_LT(std::abs(c.cy / t.cy - 1), 0.005);
  EXPECT_LT(r.rms_px, 0.3);
  ASSERT_EQ(r.per_image.size(), static_cast<size_t>(kViews + 1));
  EXPECT_EQ(r.per_image.back().source, v.ground);
  for (const ImageError& e : r.per_image) EXPECT_LT(e.rms_px, 0.3) << e.source;
  const double angle = AngleDeg(c.camera_from_world_rotation, t.camera_from_world_rotation);
  const double dt = (c.camera_from_world_translation - t.camera_from_world_translation).norm();
  const double dc = (c.CenterInWorld() - t.CenterInWorld()).norm();
  std::printf("pose: rotation error %.4f deg, translation error %.3f mm, camera centre error %.3f mm; ground RMS %.4f px\n",
              angle, dt * 1000, dc * 1000, r.ground.rms_px);
  EXPECT_LT(angle, 0.2);
  EXPECT_LT(dt, 0.002);
  EXPECT_LT(dc, 0.002);
  EXPECT_LT(r.ground.rms_px, 0.3);
  const double predicted = WorstPrediction(c, t, v.spec, v.placement);
  std::printf("estimated camera vs true camera on the ground view's corners: max %.4f px\n", predicted);
  EXPECT_LT(predicted, 0.3);
  for (const std::string& w : r.warnings)  // only the coverage note: the sheet stays well inside these views
    EXPECT_NE(w.find("the corners cover only"), std::string::npos) << w;

  // The camera block round-trips through a scene file.
  const fs::path scene = v.dir / "scene.yaml";
  std::ofstream(scene) << CameraYaml(c, {"test"})
                       << "surfaces:\n  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4.0}\n";
  const Scene loaded = LoadScene(scene.string());
  EXPECT_NEAR(loaded.camera.fx, c.fx, 1e-6);
  EXPECT_NEAR(loaded.camera.cy, c.cy, 1e-6);
  EXPECT_EQ(loaded.camera.distortion.size(), c.distortion.size());
  EXPECT_LT((loaded.camera.camera_from_world_rotation - c.camera_from_world_rotation).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_LT((loaded.camera.camera_from_world_translation - c.camera_from_world_translation).norm(), 1e-8);
  const CameraModel k = ReadCameraIntrinsics(scene.string());
  EXPECT_EQ(k.width, 640);
  EXPECT_NEAR(k.fx, c.fx, 1e-6);

  // Known intrinsics: the pose from the ground image alone.
  CalibrationOptions known = options;
  known.known_intrinsics = t;
  const CalibrationResult rk = CalibrateFromImages({}, v.ground, known);
  EXPECT_FALSE(rk.intrinsics_estimated);
  EXPECT_LT(AngleDeg(rk.camera.camera_from_world_rotation, t.camera_from_world_rotation), 0.2);
  EXPECT_LT((rk.camera.CenterInWorld() - t.CenterInWorld()).norm(), 0.002);
  EXPECT_LT(rk.ground.rms_px, 0.3);

  // The overlay is written and has the ground image's size.
  const fs::path overlay = v.dir / "overlay.png";
  WriteCalibrationOverlay(overlay.string(), v.ground, r, v.spec, v.placement);
  EXPECT_EQ(cv::imread(overlay.string()).size(), cv::Size(640, 480));
}

TEST_F(Calibration, BadInputsAreRefusedNamingTheImage) {
  const RenderedViews& v = *views_;
  CalibrationOptions options;
  options.pattern = v.spec;
  options.placement = v.placement;
  auto message = [&](const std::vector<std::string>& images, const std::string& ground, const CalibrationOptions& o) {
    try {
      CalibrateFromImages(images, ground, o);
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  // No pattern in view.
  const fs::path blank = v.dir / "blank.png";
  cv::imwrite(blank.string(), cv::Mat(480, 640, CV_8UC1, cv::Scalar(90)));
  std::string m = message({v.images[0], blank.string(), v.images[1]}, v.ground, options);
  EXPECT_NE(m.find("blank.png: no 9x6 chessboard found"), std::string::npos) << m;
  // Too few images.
  m = message({v.images[0]}, v.ground, options);
  EXPECT_NE(m.find("only 2 images"), std::string::npos) << m;
  EXPECT_NE(m.find("at least 3 views"), std::string::npos) << m;
  // Wrong pattern size: says which one is visible.
  CalibrationOptions wrong = options;
  wrong.pattern.cols = 8;
  wrong.pattern.rows = 5;
  m = message({v.images[0], v.images[1]}, v.ground, wrong);
  EXPECT_NE(m.find("view0.png: no 8x5 chessboard found"), std::string::npos) << m;
  EXPECT_NE(m.find("one of 9x6 inner corners is visible"), std::string::npos) << m;
  EXPECT_NE(m.find("ground.png"), std::string::npos) << m;
  // A smaller size than the board's is not taken for part of it, in any image.
  ChessboardSpec part = v.spec;
  part.cols = 7;
  part.rows = 4;
  for (const std::string& image : {v.images[0], v.images[1], v.images[2], v.ground}) {
    const ChessboardDetection d = DetectChessboard(cv::imread(image, cv::IMREAD_UNCHANGED), part, image);
    EXPECT_FALSE(d.found) << image;
    std::printf("%s: %s\n", fs::path(image).filename().c_str(), d.problem.c_str());
    EXPECT_TRUE(d.problem.rfind("no 7x4 chessboard found", 0) == 0 ||
                d.problem.rfind("the 7x4 corners found are part of a larger chessboard", 0) == 0)
        << d.problem;
  }
  // An image of another resolution.
  const fs::path small = v.dir / "small.png";
  cv::Mat img = cv::imread(v.images[2], cv::IMREAD_UNCHANGED), half;
  cv::resize(img, half, cv::Size(320, 240), 0, 0, cv::INTER_AREA);
  cv::imwrite(small.string(), half);
  m = message({v.images[0], small.string(), v.images[1]}, v.ground, options);
  EXPECT_NE(m.find("small.png: image is 320x240 but"), std::string::npos) << m;
  // Unreadable, and known intrinsics of another size.
  m = message({v.images[0], (v.dir / "missing.png").string(), v.images[1]}, v.ground, options);
  EXPECT_NE(m.find("missing.png: no such file"), std::string::npos) << m;
  CalibrationOptions known = options;
  known.known_intrinsics = TestIntrinsics().Rescaled(320, 240);
  m = message({}, v.ground, known);
  EXPECT_NE(m.find("ground.png: image is 640x480 but the known intrinsics are 320x240"), std::string::npos) << m;
}

// The chain renderer -> sensor -> detector is unbiased: the detected corners
// sit where the true cameras project the pattern's world corners.
TEST_F(Calibration, DetectedCornersMatchTheTrueProjections) {
  const RenderedViews& v = *views_;
  std::vector<Eigen::Vector3d> world;
  for (const Eigen::Vector3d& p : ChessboardCornersInPattern(v.spec)) world.push_back(v.placement.ToWorld(p));
  std::vector<std::string> all = v.images;
  all.push_back(v.ground);
  std::vector<CameraModel> cameras = v.cameras;
  cameras.push_back(v.truth);
  for (size_t i = 0; i < all.size(); ++i) {
    const ChessboardDetection d = DetectChessboard(cv::imread(all[i], cv::IMREAD_UNCHANGED), v.spec, all[i]);
    ASSERT_TRUE(d.found) << all[i] << ": " << d.problem;
    const std::vector<cv::Point2d> truth = ProjectWith(cameras[i], world);
    cv::Point2d mean(0, 0);
    double worst = 0;
    for (size_t k = 0; k < truth.size(); ++k) {
      mean += (cv::Point2d(d.corners[k]) - truth[k]) / static_cast<double>(truth.size());
      worst = std::max(worst, cv::norm(cv::Point2d(d.corners[k]) - truth[k]));
    }
    EXPECT_LT(cv::norm(mean), 0.05) << all[i];
    EXPECT_LT(worst, 0.3) << all[i];
  }
}

TEST(CalibrationDistorted, DistortionIsRecoveredWellEnoughToUndistortTheCorners) {
  CameraModel intrinsics = TestIntrinsics();
  intrinsics.distortion = {-0.26, 0.085, 0.0008, -0.0006, -0.012};
  const RenderedViews v = RenderViews("calibration_distorted", intrinsics);
  CalibrationOptions options;
  options.pattern = v.spec;
  options.placement = v.placement;
  const CalibrationResult r = CalibrateFromImages(v.images, v.ground, options);
  const CameraModel& c = r.camera;
  std::printf("fx %.3f fy %.3f cx %.3f cy %.3f; k = %.4f %.4f %.5f %.5f %.4f; RMS %.4f px\n", c.fx, c.fy, c.cx, c.cy,
              c.distortion[0], c.distortion[1], c.distortion[2], c.distortion[3], c.distortion[4], r.rms_px);
  EXPECT_LT(r.rms_px, 0.3);
  EXPECT_LT(std::abs(c.fx / intrinsics.fx - 1), 0.005);
  EXPECT_LT(std::abs(c.fy / intrinsics.fy - 1), 0.005);
  EXPECT_LT(std::abs(c.cx / intrinsics.cx - 1), 0.005);
  EXPECT_LT(std::abs(c.cy / intrinsics.cy - 1), 0.005);
  // Every view's detected corners, undistorted with the estimate, lie on a
  // pinhole image of the plane: a homography fits them to a fraction of a pixel.
  const cv::Mat K = (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
  std::vector<cv::Point2f> grid;
  for (const Eigen::Vector3d& p : ChessboardCornersInPattern(v.spec))
    grid.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  double worst = 0, sum = 0;
  long n = 0;
  std::vector<std::string> all = v.images;
  all.push_back(v.ground);
  for (const std::string& image : all) {
    const ChessboardDetection d = DetectChessboard(cv::imread(image, cv::IMREAD_UNCHANGED), v.spec, image);
    ASSERT_TRUE(d.found) << image;
    std::vector<cv::Point2f> undistorted;
    cv::undistortPoints(d.corners, undistorted, K, c.distortion, cv::noArray(), K);
    const cv::Mat h = cv::findHomography(grid, undistorted, 0);
    std::vector<cv::Point2f> fitted;
    cv::perspectiveTransform(grid, fitted, h);
    for (size_t k = 0; k < fitted.size(); ++k) {
      const double e = cv::norm(fitted[k] - undistorted[k]);
      worst = std::max(worst, e);
      sum += e * e;
      ++n;
    }
  }
  std::printf("undistorted corners of all %zu views against a pinhole image of the plane: RMS %.4f px, max %.4f px\n",
              all.size(), std::sqrt(sum / n), worst);
  EXPECT_LT(worst, 0.3);
  // What the scene's camera predicts for the ground view's corners.
  const double predicted = WorstPrediction(c, v.truth, v.spec, v.placement);
  std::printf("estimated camera vs true camera on the ground view's corners: max %.4f px\n", predicted);
  EXPECT_LT(predicted, 0.3);
  const double angle = AngleDeg(c.camera_from_world_rotation, v.truth.camera_from_world_rotation);
  const double dc = (c.CenterInWorld() - v.truth.CenterInWorld()).norm();
  std::printf("pose: rotation error %.4f deg, camera centre error %.3f mm\n", angle, dc * 1000);
  EXPECT_LT(angle, 0.2);
  EXPECT_LT(dc, 0.002);
  fs::remove_all(v.dir);
}


}  // namespace
}  // namespace umbra
