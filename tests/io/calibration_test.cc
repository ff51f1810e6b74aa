// Calibration and alignment (io/calibration.h) on frames made by the
// independent path tracer: a chessboard texture (the very image `umbra
// calibrate --make-pattern` prints) on a plane, seen by known cameras, must
// give back those cameras; the bunny, rendered under a real HDRI with sensor
// noise, must be put back where it stands from a guess centimetres and
// degrees off. Also the pattern's frame (origin and axes fixed by the
// colours, whatever order the detector returns), the files written, and the
// refusals that name the bad image.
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

// ------------------------------------------------------------ the pattern

TEST(Pattern, ImageAndPdfHaveTheStatedPhysicalSize) {
  const fs::path dir = testing::ScratchDir("pattern");
  ChessboardSpec spec;  // 9x6, 25 mm
  const PatternImage p = MakeChessboardImage(spec, 300, 0.0125);
  EXPECT_EQ(p.px_per_square, 295);
  EXPECT_NEAR(p.metres_per_px * p.px_per_square, 0.025, 1e-15);
  EXPECT_EQ(p.image.cols, 2 * p.margin_px + 10 * 295);
  EXPECT_EQ(p.image.rows, 2 * p.margin_px + 7 * 295);
  // Colours: the square diagonally inside the origin is black, its
  // neighbour along X white; the corner square at the origin's outside black.
  const int ox = static_cast<int>(p.origin_px.x()), oy = static_cast<int>(p.origin_px.y());
  EXPECT_EQ(p.image.at<std::uint8_t>(oy - 10, ox + 10), 0);
  EXPECT_EQ(p.image.at<std::uint8_t>(oy - 10, ox - 10), 255);
  EXPECT_EQ(p.image.at<std::uint8_t>(oy + 10, ox - 10), 0);
  EXPECT_EQ(p.image.at<std::uint8_t>(oy - 10, ox + 295 + 10), 255);

  const fs::path png = dir / "pattern.png";
  WritePatternPng(png.string(), p);
  const std::string bytes = ReadText(png);
  const size_t phys = bytes.find("pHYs");
  ASSERT_NE(phys, std::string::npos);
  auto be32 = [&](size_t at) {
    return (static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at])) << 24) |
           (static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at + 1])) << 16) |
           (static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at + 2])) << 8) |
           static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at + 3]));
  };
  EXPECT_EQ(be32(phys + 4), 11800u);  // 295 px / 25 mm
  EXPECT_EQ(bytes[phys + 12], 1);     // unit: metre
  const cv::Mat back = cv::imread(png.string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.size(), p.image.size());
  EXPECT_EQ(cv::norm(back, p.image, cv::NORM_INF), 0);

  const fs::path pdf = dir / "pattern.pdf";
  WritePatternPdf(pdf.string(), spec, 0.0125);
  const std::string text = ReadText(pdf);
  EXPECT_EQ(text.rfind("%PDF-1.4", 0), 0u);
  // 275 x 200 mm in points.
  EXPECT_NE(text.find("/MediaBox [0 0 779.5276 566.9291]"), std::string::npos) << text.substr(0, 400);
  EXPECT_NE(text.find("%%EOF"), std::string::npos);
  fs::remove_all(dir);
}

TEST(Pattern, AmbiguousAndBadSizesAreRefused) {
  ChessboardSpec spec;
  spec.cols = 8;
  spec.rows = 6;
  ASSERT_EQ(spec.Check().size(), 1u);
  EXPECT_NE(spec.Check()[0].find("ambiguous"), std::string::npos);
  EXPECT_THROW(MakeChessboardImage(spec, 300, 0.01), std::invalid_argument);
  EXPECT_THROW(ParseGridSize("9by6", "--pattern"), std::invalid_argument);
  EXPECT_EQ(ParseGridSize("9x6", "--pattern"), (std::array<int, 2>{9, 6}));
}

// The detector's corner order follows the pattern, not the image: the same
// physical corner gets the same index when the print is turned around.
TEST(Pattern, DetectionOrderIsFixedByTheColours) {
  ChessboardSpec spec;
  spec.cols = 7;
  spec.rows = 4;
  spec.square_m = 0.02;
  const PatternImage p = MakeChessboardImage(spec, 40 * 25.4 / 20, 0.02);  // 40 px per square
  ASSERT_EQ(p.px_per_square, 40);
  const double s = p.px_per_square;
  // Corner (i, j) in pixel-centre coordinates of the unrotated print.
  auto expected = [&](int i, int j) {
    return cv::Point2d(p.origin_px.x() + j * s - 0.5, p.origin_px.y() - i * s - 0.5);
  };
  for (int turn = 0; turn < 4; ++turn) {
    cv::Mat image = p.image.clone();
    const int w = p.image.cols, h = p.image.rows;
    // Where a pixel-centre point of the print lands after `turn` quarter turns clockwise.
    auto turned = [&](cv::Point2d q) {
      for (int k = 0; k < turn; ++k) {
        const int hk = k % 2 == 0 ? h : w;
        q = cv::Point2d(hk - 1 - q.y, q.x);
      }
      return q;
    };
    for (int k = 0; k < turn; ++k) cv::rotate(image, image, cv::ROTATE_90_CLOCKWISE);
    cv::Mat blurred;
    cv::GaussianBlur(image, blurred, cv::Size(0, 0), 1.0);
    const ChessboardDetection d = DetectChessboard(blurred, spec, "turn" + std::to_string(turn));
    ASSERT_TRUE(d.found) << d.problem;
    double worst = 0;
    for (int i = 0; i < spec.rows; ++i)
      for (int j = 0; j < spec.cols; ++j) {
        const cv::Point2d e = turned(expected(i, j));
        const cv::Point2f& got = d.corners[static_cast<size_t>(i) * spec.cols + j];
        worst = std::max(worst, std::hypot(got.x - e.x, got.y - e.y));
      }
    EXPECT_LT(worst, 0.05) << "quarter turns " << turn;
  }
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

// ------------------------------------------------------------ scene file edits

TEST(SceneEdits, AlignedCopyComposesThePlacementAndKeepsTheRest) {
  const fs::path dir = testing::ScratchDir("scene_edits");
  fs::create_directories(dir / "in" / "meshes");
  fs::create_directories(dir / "out");
  // A small tetrahedron mesh next to the scene.
  std::ofstream(dir / "in" / "meshes" / "tet.obj") << "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\n"
                                                     "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
  const std::string original =
      "# my site\n"
      "camera:\n  width: 64\n  height: 48\n  fx: 60.0\n  fy: 60.0\n  cx: 31.5\n  cy: 23.5\n"
      "  R: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]\n  t: [0, 0, 2]\n"
      "surfaces:\n"
      "  - mesh: meshes/tet.obj  # the object\n"
      "    name: tet\n"
      "    rotation: {axis: [0, 0, 1], degrees: 30}\n"
      "    scale: 2.0\n"
      "    albedo: 0.5\n"
      "\n"
      "  # the table\n"
      "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4.0}\n"
      "    name: table\n"
      "model: {width: 32, height: 24}\n";
  const fs::path in = dir / "in" / "scene.yaml", out = dir / "out" / "aligned.yaml";
  std::ofstream(in) << original;
  const Scene before = LoadScene(in.string());
  PlanarDelta delta;
  delta.dx = 0.012;
  delta.dy = -0.034;
  delta.theta_deg = 7.5;
  delta.scale = 1.02;
  const Eigen::Vector3d pivot(0.05, 0.02, 0.0);
  WriteAlignedScene(in.string(), out.string(), "tet", delta, pivot);
  const std::string text = ReadText(out);
  EXPECT_NE(text.find("# my site"), std::string::npos) << text;
  EXPECT_NE(text.find("# the table"), std::string::npos) << text;
  EXPECT_NE(text.find("  - mesh: ../in/meshes/tet.obj  # the object"), std::string::npos) << text;
  EXPECT_NE(text.find("    name: tet\n    translation: ["), std::string::npos) << text;
  EXPECT_NE(text.find("    scale: 2.04\n    albedo: 0.5"), std::string::npos) << text;
  const Scene after = LoadScene(out.string());
  ASSERT_EQ(after.surfaces.size(), 2u);
  const Eigen::Matrix4d d = DeltaTransform(delta, pivot);
  for (size_t k = 0; k < before.surfaces[0].positions.size(); ++k) {
    const Eigen::Vector3d moved =
        d.topLeftCorner<3, 3>() * before.surfaces[0].positions[k].cast<double>() + d.topRightCorner<3, 1>();
    EXPECT_LT((after.surfaces[0].positions[k].cast<double>() - moved).norm(), 1e-6) << k;
  }
  EXPECT_EQ(after.surfaces[1].positions, before.surfaces[1].positions);
  EXPECT_EQ(after.model.width, 32);

  // The camera block replaced in a copy; everything else as it was.
  CameraModel camera = before.camera;
  camera.fx = 61.25;
  camera.distortion = {0.01, -0.002, 0, 0};
  const fs::path with_camera = dir / "out" / "camera.yaml";
  WriteSceneWithCamera(in.string(), with_camera.string(), camera, {"calibrated"});
  const std::string t2 = ReadText(with_camera);
  EXPECT_EQ(t2.rfind("# my site\n# calibrated\ncamera:\n  width: 64\n", 0), 0u) << t2;
  EXPECT_NE(t2.find("  - mesh: ../in/meshes/tet.obj  # the object\n    name: tet\n    rotation:"), std::string::npos)
      << t2;
  const Scene recalibrated = LoadScene(with_camera.string());
  EXPECT_DOUBLE_EQ(recalibrated.camera.fx, 61.25);
  EXPECT_EQ(recalibrated.camera.distortion.size(), 4u);

  // A flow-style object cannot be edited in place: said so, naming the line.
  std::ofstream(dir / "in" / "flow.yaml") << "camera: {width: 64, height: 48, fx: 60.0, fy: 60.0, cx: 31.5, cy: 23.5, "
                                             "rvec: [3.14159265, 0, 0], tvec: [0, 0, 2]}\n"
                                             "surfaces:\n  - {mesh: meshes/tet.obj, name: tet}\n";
  try {
    WriteAlignedScene((dir / "in" / "flow.yaml").string(), (dir / "in" / "flow_out.yaml").string(), "tet", delta, pivot);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("flow.yaml:3: surfaces[0]: written in flow style"), std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace umbra
