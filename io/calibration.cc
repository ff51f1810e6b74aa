// Intrinsics and ground pose from chessboard views (OpenCV calib3d), the camera block of a scene file.
#include "io/calibration.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <numeric>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "estimator/path_tracer.h"
#include "io/atomic_file.h"
#include "io/calibration_internal.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {

using calibration_internal::CameraMatrix;
using calibration_internal::DistortionVector;
using calibration_internal::GreyFloat;
using calibration_internal::Join;
using calibration_internal::Num;
using calibration_internal::NumList;
using calibration_internal::ReadImage;
using calibration_internal::RotationZ;
using calibration_internal::ToBgr8;
using calibration_internal::WritePngAtomically;
namespace fs = std::filesystem;

// ------------------------------------------------------------ calibration

Eigen::Vector3d PatternPlacement::ToWorld(const Eigen::Vector3d& point_in_pattern) const {
  return RotationZ(yaw_deg * kPi / 180.0) * point_in_pattern + Eigen::Vector3d(x, y, z);
}

std::vector<std::string> CalibrationOptions::Check() const {
  std::vector<std::string> errors = pattern.Check();
  if (distortion_coefficients != 0 && distortion_coefficients != 4 && distortion_coefficients != 5 &&
      distortion_coefficients != 8)
    errors.push_back(fmt::format("distortion coefficients must be 0, 4, 5 or 8, got {}", distortion_coefficients));
  if (known_intrinsics)
    for (const std::string& e : known_intrinsics->Check()) errors.push_back("known intrinsics: " + e);
  if (!std::isfinite(placement.x) || !std::isfinite(placement.y) || !std::isfinite(placement.z) ||
      !std::isfinite(placement.yaw_deg))
    errors.push_back("pattern placement must be finite");
  if (min_images < 1) errors.push_back("min_images must be >= 1");
  return errors;
}

namespace {

std::vector<cv::Point3f> PatternPoints(const ChessboardSpec& spec) {
  std::vector<cv::Point3f> out;
  for (const Eigen::Vector3d& p : ChessboardCornersInPattern(spec))
    out.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  return out;
}

ImageError ErrorsOf(const std::string& source, const std::vector<cv::Point2f>& detected,
                    const std::vector<cv::Point2f>& projected) {
  ImageError e;
  e.source = source;
  double sum = 0;
  for (size_t k = 0; k < detected.size(); ++k) {
    const double d = cv::norm(detected[k] - projected[k]);
    sum += d * d;
    e.max_px = std::max(e.max_px, d);
  }
  e.rms_px = detected.empty() ? 0 : std::sqrt(sum / detected.size());
  return e;
}

bool SamePath(const std::string& a, const std::string& b) {
  std::error_code ea, eb;
  const fs::path pa = fs::weakly_canonical(a, ea), pb = fs::weakly_canonical(b, eb);
  return (!ea && !eb) ? pa == pb : a == b;
}

}  // namespace

CalibrationResult CalibrateFromImages(const std::vector<std::string>& images, const std::string& ground_image,
                                      const CalibrationOptions& options) {
  // Long: the steps (detect, intrinsics, ground pose, errors, warnings) share the views and read in order.
  if (const auto errors = options.Check(); !errors.empty()) throw std::invalid_argument(Join(errors, "; "));
  if (ground_image.empty()) throw std::invalid_argument("a ground image (the pattern lying on the ground) is needed");
  if (options.known_intrinsics && !images.empty())
    throw std::invalid_argument("known intrinsics are given, so calibration images are not used: leave them out");
  const ChessboardSpec& spec = options.pattern;

  // Every image used, ground image last (listed once).
  std::vector<std::string> paths;
  for (const std::string& p : images)
    if (!SamePath(p, ground_image) &&
        std::none_of(paths.begin(), paths.end(), [&](const std::string& q) { return SamePath(p, q); }))
      paths.push_back(p);
  paths.push_back(ground_image);

  // Read everything and report every bad image at once.
  std::vector<ChessboardDetection> detections;
  std::vector<std::string> problems;
  int width = options.known_intrinsics ? options.known_intrinsics->width : 0;
  int height = options.known_intrinsics ? options.known_intrinsics->height : 0;
  std::string size_source = options.known_intrinsics ? "the known intrinsics are" : "";
  for (const std::string& path : paths) {
    cv::Mat image;
    try {
      image = ReadImage(path);
    } catch (const std::runtime_error& e) {
      problems.push_back(e.what());
      continue;
    }
    if (width == 0) {
      width = image.cols;
      height = image.rows;
      size_source = path + " is";
    } else if (image.cols != width || image.rows != height) {
      problems.push_back(fmt::format("{}: image is {}x{} but {} {}x{} (all images must come from the same camera "
                                     "at the same resolution)",
                                     path, image.cols, image.rows, size_source, width, height));
      continue;
    }
    ChessboardDetection d;
    try {
      d = DetectChessboard(image, spec, path);
    } catch (const std::runtime_error& e) {
      problems.push_back(e.what());
      continue;
    }
    if (!d.found) {
      problems.push_back(path + ": " + d.problem + (SamePath(path, ground_image) ? " in the ground image" : ""));
      continue;
    }
    detections.push_back(std::move(d));
  }
  if (!problems.empty())
    throw std::runtime_error(fmt::format("{} of {} images cannot be used (remove them from the list or retake "
                                         "them):\n  {}",
                                         problems.size(), paths.size(), Join(problems, "\n  ")));

  CalibrationResult result;
  CameraModel& camera = result.camera;
  camera.width = width;
  camera.height = height;
  const std::vector<cv::Point3f> pattern_points = PatternPoints(spec);
  if (options.known_intrinsics) {
    const CameraModel& k = *options.known_intrinsics;
    camera.fx = k.fx;
    camera.fy = k.fy;
    camera.cx = k.cx;
    camera.cy = k.cy;
    camera.distortion = k.distortion;
  } else {
    if (static_cast<int>(detections.size()) < options.min_images)
      throw std::runtime_error(fmt::format(
          "only {} image{} of the pattern ({}): the intrinsics need at least {} views at different tilts (10 to 20 "
          "recommended), or give known intrinsics",
          detections.size(), detections.size() == 1 ? "" : "s", Join(paths, ", "), options.min_images));
    std::vector<std::vector<cv::Point3f>> object_points(detections.size(), pattern_points);
    std::vector<std::vector<cv::Point2f>> image_points;
    for (const ChessboardDetection& d : detections) image_points.push_back(d.corners);
    int flags = 0;
    switch (options.distortion_coefficients) {
      case 0: flags = cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3 | cv::CALIB_ZERO_TANGENT_DIST; break;
      case 4: flags = cv::CALIB_FIX_K3; break;
      case 8: flags = cv::CALIB_RATIONAL_MODEL; break;
      default: break;
    }
    cv::Mat K, D, std_intrinsics, std_extrinsics, per_view;
    std::vector<cv::Mat> rvecs, tvecs;
    result.rms_px = cv::calibrateCamera(object_points, image_points, cv::Size(width, height), K, D, rvecs, tvecs,
                                        std_intrinsics, std_extrinsics, per_view, flags,
                                        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-12));
    if (!std::isfinite(result.rms_px) || !cv::checkRange(K) || !cv::checkRange(D))
      throw std::runtime_error("cv::calibrateCamera did not converge (are the views too similar? tilt the pattern)");
    result.intrinsics_estimated = true;
    result.views = static_cast<int>(detections.size());
    camera.fx = K.at<double>(0, 0);
    camera.fy = K.at<double>(1, 1);
    camera.cx = K.at<double>(0, 2);
    camera.cy = K.at<double>(1, 2);
    const int nd = options.distortion_coefficients;
    for (int k = 0; k < nd; ++k) camera.distortion.push_back(D.at<double>(0, k));
    for (int k = 0; k < 4 + nd && k < std_intrinsics.rows; ++k)
      result.intrinsics_stddev.push_back(std_intrinsics.at<double>(k, 0));
    // Per-image errors with the final model.
    for (size_t v = 0; v + 1 < detections.size(); ++v) {
      std::vector<cv::Point2f> projected;
      cv::projectPoints(pattern_points, rvecs[v], tvecs[v], K, D, projected);
      result.per_image.push_back(ErrorsOf(detections[v].source, detections[v].corners, projected));
    }
    // Warnings: poorly constrained focal length, outlier views, poor coverage.
    if (!result.intrinsics_stddev.empty() && result.intrinsics_stddev[0] > 0.005 * camera.fx)
      result.warnings.push_back(fmt::format("fx is uncertain to {:.2f}% (1 sigma): add views with more tilt, in "
                                            "different directions",
                                            100 * result.intrinsics_stddev[0] / camera.fx));
    if (result.intrinsics_stddev.size() >= 4 &&
        (result.intrinsics_stddev[2] > 0.005 * width || result.intrinsics_stddev[3] > 0.005 * height))
      result.warnings.push_back(fmt::format(
          "the principal point is uncertain to ({:.2f}, {:.2f}) px (1 sigma): turn the pattern between views so that "
          "it is tilted about both image axes, not only towards and away from the camera",
          result.intrinsics_stddev[2], result.intrinsics_stddev[3]));
    std::vector<bool> cells(100, false);
    for (const ChessboardDetection& d : detections)
      for (const cv::Point2f& p : d.corners) {
        const int cx = std::clamp(static_cast<int>(p.x * 10 / width), 0, 9);
        const int cy = std::clamp(static_cast<int>(p.y * 10 / height), 0, 9);
        cells[cy * 10 + cx] = true;
      }
    const int covered = static_cast<int>(std::count(cells.begin(), cells.end(), true));
    if (covered < 50 && options.distortion_coefficients > 0)
      result.warnings.push_back(fmt::format(
          "the corners cover only {}% of the image: distortion near the edges is extrapolated (add views with the "
          "pattern near the image borders and corners)",
          covered));
  }

  // The pose from the ground image: camera_from_pattern by PnP, then
  // camera_from_world = camera_from_pattern * pattern_from_world.
  const ChessboardDetection& g = detections.back();
  const cv::Mat K = CameraMatrix(camera), D = DistortionVector(camera);
  cv::Mat rvec, tvec;
  if (!cv::solvePnP(pattern_points, g.corners, K, D, rvec, tvec, false, cv::SOLVEPNP_IPPE))
    throw std::runtime_error(ground_image + ": cv::solvePnP found no pose for the pattern");
  cv::solvePnPRefineLM(pattern_points, g.corners, K, D, rvec, tvec,
                       cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
  cv::Mat rmat;
  cv::Rodrigues(rvec, rmat);
  Eigen::Matrix3d camera_from_pattern_rotation;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) camera_from_pattern_rotation(r, c) = rmat.at<double>(r, c);
  const Eigen::Vector3d camera_from_pattern_translation(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  const Eigen::Vector3d camera_in_pattern = -camera_from_pattern_rotation.transpose() * camera_from_pattern_translation;
  if (!(camera_in_pattern.z() > 0))
    throw std::runtime_error(ground_image + ": the pattern appears to be seen from below (is the image mirrored?)");
  const PatternPlacement& pl = options.placement;
  const Eigen::Matrix3d world_from_pattern_rotation = RotationZ(pl.yaw_deg * kPi / 180.0);
  const Eigen::Vector3d world_from_pattern_translation(pl.x, pl.y, pl.z);
  camera.camera_from_world_rotation = camera_from_pattern_rotation * world_from_pattern_rotation.transpose();
  camera.camera_from_world_translation =
      camera_from_pattern_translation - camera.camera_from_world_rotation * world_from_pattern_translation;

  std::vector<cv::Point2f> projected;
  cv::projectPoints(pattern_points, rvec, tvec, K, D, projected);
  result.ground = ErrorsOf(ground_image, g.corners, projected);
  result.ground_detected = g.corners;
  result.ground_reprojected = projected;
  if (result.intrinsics_estimated) {
    result.per_image.push_back(result.ground);
    result.rms_px = std::sqrt(std::accumulate(result.per_image.begin(), result.per_image.end(), 0.0,
                                              [](double s, const ImageError& e) { return s + e.rms_px * e.rms_px; }) /
                              result.per_image.size());
    std::vector<double> rms;
    for (const ImageError& e : result.per_image) rms.push_back(e.rms_px);
    std::nth_element(rms.begin(), rms.begin() + rms.size() / 2, rms.end());
    const double median = rms[rms.size() / 2];
    for (const ImageError& e : result.per_image)
      if (e.rms_px > 3 * median && e.rms_px > 0.5)
        result.warnings.push_back(fmt::format("{}: RMS error {:.2f} px, over 3x the median {:.2f} px (blurred, "
                                              "or the pattern not flat?): consider dropping it",
                                              e.source, e.rms_px, median));
  } else {
    result.rms_px = result.ground.rms_px;
    result.per_image.push_back(result.ground);
  }
  if (result.ground.rms_px > 1.0)
    result.warnings.push_back(fmt::format("{}: the ground image's RMS error is {:.2f} px: check the intrinsics and "
                                          "that the pattern lies flat",
                                          ground_image, result.ground.rms_px));
  return result;
}

std::string CameraYaml(const CameraModel& camera, const std::vector<std::string>& comment) {
  std::string out;
  for (const std::string& line : comment) out += line.empty() ? "#\n" : "# " + line + "\n";
  out += "camera:\n";
  out += fmt::format("  width: {}\n  height: {}\n", camera.width, camera.height);
  out += fmt::format("  fx: {}\n  fy: {}\n  cx: {}\n  cy: {}\n", Num(camera.fx), Num(camera.fy), Num(camera.cx),
                     Num(camera.cy));
  if (!camera.distortion.empty()) out += "  distortion: " + NumList(camera.distortion) + "\n";
  const Eigen::Vector3d c = camera.CenterInWorld();
  out += fmt::format("  # world-to-camera (OpenCV axes); the camera centre is at ({:.4f}, {:.4f}, {:.4f}) m\n",
                     c.x(), c.y(), c.z());
  const Eigen::Matrix3d& r = camera.camera_from_world_rotation;
  for (int i = 0; i < 3; ++i)
    out += fmt::format("{}{}{}\n", i == 0 ? "  R: [" : "      ",
                       NumList({r(i, 0), r(i, 1), r(i, 2)}), i == 2 ? "]" : ",");
  const Eigen::Vector3d& t = camera.camera_from_world_translation;
  out += "  t: " + NumList({t.x(), t.y(), t.z()}) + "\n";
  return out;
}

CameraModel ReadCameraIntrinsics(const std::string& path) {
  const YamlDocument doc = LoadYamlDocument(path, "camera file");
  if (doc.empty()) throw ConfigError(path, 1, "", "the file is empty (it needs a camera: block)");
  const YamlMap top(doc.Root(), {"camera", "model", "surfaces", "regularization", "input"});
  const YamlMap m(top.Require("camera"),
                  {"width", "height", "fx", "fy", "cx", "cy", "distortion", "rvec", "tvec", "R", "t", "camera_from_world"});
  CameraModel camera;
  camera.width = m.Require("width").Int(1, 100000);
  camera.height = m.Require("height").Int(1, 100000);
  camera.fx = m.Require("fx").Number();
  camera.fy = m.Require("fy").Number();
  camera.cx = m.Require("cx").Number();
  camera.cy = m.Require("cy").Number();
  if (const auto d = m.Get("distortion")) camera.distortion = d->Numbers();
  if (const auto errors = camera.Check(); !errors.empty())
    throw ConfigError(path, m.self().key_line, "camera", Join(errors, "; "));
  return camera;
}

void WriteCalibrationOverlay(const std::string& path, const std::string& ground_image, const CalibrationResult& result,
                             const ChessboardSpec& spec, const PatternPlacement& placement) {
  cv::Mat canvas = ToBgr8(ReadImage(ground_image));
  const int thick = std::max(1, canvas.cols / 800);
  const double mark = std::max(3.0, canvas.cols / 250.0);
  for (const cv::Point2f& p : result.ground_detected)
    cv::circle(canvas, p, static_cast<int>(std::lround(mark)), cv::Scalar(0, 200, 0), thick, cv::LINE_AA);
  for (const cv::Point2f& p : result.ground_reprojected) {
    cv::line(canvas, p + cv::Point2f(-mark, 0), p + cv::Point2f(mark, 0), cv::Scalar(0, 0, 255), thick, cv::LINE_AA);
    cv::line(canvas, p + cv::Point2f(0, -mark), p + cv::Point2f(0, mark), cv::Scalar(0, 0, 255), thick, cv::LINE_AA);
  }
  // World axes at the pattern origin.
  const CameraModel& cam = result.camera;
  const cv::Mat K = CameraMatrix(cam), D = DistortionVector(cam);
  cv::Mat rmat(3, 3, CV_64F), tvec(3, 1, CV_64F), rvec;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) rmat.at<double>(r, c) = cam.camera_from_world_rotation(r, c);
    tvec.at<double>(r) = cam.camera_from_world_translation[r];
  }
  cv::Rodrigues(rmat, rvec);
  const double len = 2 * spec.square_m;
  const Eigen::Vector3d o = placement.ToWorld(Eigen::Vector3d::Zero());
  const double yaw = placement.yaw_deg * kPi / 180.0;
  const Eigen::Vector3d axes[3] = {{std::cos(yaw), std::sin(yaw), 0}, {-std::sin(yaw), std::cos(yaw), 0}, {0, 0, 1}};
  std::vector<cv::Point3d> pts = {{o.x(), o.y(), o.z()}};
  for (const Eigen::Vector3d& a : axes) pts.emplace_back(o.x() + len * a.x(), o.y() + len * a.y(), o.z() + len * a.z());
  std::vector<cv::Point2d> img;
  cv::projectPoints(pts, rvec, tvec, K, D, img);
  const cv::Scalar colours[3] = {cv::Scalar(0, 0, 255), cv::Scalar(0, 200, 0), cv::Scalar(255, 0, 0)};
  for (int a = 0; a < 3; ++a) cv::line(canvas, img[0], img[a + 1], colours[a], 2 * thick, cv::LINE_AA);
  const std::string text = fmt::format("green: detected, red: reprojected; RMS {:.3f} px, max {:.3f} px",
                                       result.ground.rms_px, result.ground.max_px);
  const double font = std::max(0.4, canvas.cols / 1600.0);
  cv::putText(canvas, text, cv::Point(8, static_cast<int>(24 * font / 0.5)), cv::FONT_HERSHEY_SIMPLEX, font,
              cv::Scalar(0, 0, 0), 3 * thick, cv::LINE_AA);
  cv::putText(canvas, text, cv::Point(8, static_cast<int>(24 * font / 0.5)), cv::FONT_HERSHEY_SIMPLEX, font,
              cv::Scalar(255, 255, 255), thick, cv::LINE_AA);
  WritePngAtomically(path, canvas);
}

}  // namespace umbra
