// An object's placement fitted to its silhouette in a frame: the image side
// (pyramid, gradients, contrast, edges; OpenCV) around the ray-cast geometry
// and the simplex search of estimator/pose_fit.h and estimator/nelder_mead.h.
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
#include "estimator/nelder_mead.h"
#include "estimator/pose_fit.h"
#include "estimator/path_tracer.h"
#include "io/atomic_file.h"
#include "io/calibration_internal.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {

using calibration_internal::CameraMatrix;
using calibration_internal::DistortionVector;
using calibration_internal::FindObject;
using calibration_internal::GreyFloat;
using calibration_internal::Join;
using calibration_internal::Num;
using calibration_internal::NumList;
using calibration_internal::ReadImage;
using calibration_internal::RotationZ;
using calibration_internal::ToBgr8;
using calibration_internal::WritePngAtomically;
namespace fs = std::filesystem;

// ------------------------------------------------------------ alignment

std::vector<std::string> AlignOptions::Check() const {
  std::vector<std::string> errors;
  if (!(search_m > 0) || !std::isfinite(search_m)) errors.push_back("align search_m must be positive (metres)");
  if (!(search_deg >= 0) || !std::isfinite(search_deg)) errors.push_back("align search_deg must be >= 0 (degrees)");
  if (!(step_m > 0) || !std::isfinite(step_m)) errors.push_back("align step_m must be positive (metres)");
  if (!(step_deg > 0) || !std::isfinite(step_deg)) errors.push_back("align step_deg must be positive (degrees)");
  if (search_m / std::max(step_m, 1e-12) > 50 || search_deg / std::max(step_deg, 1e-12) > 90)
    errors.push_back("align coarse grid too fine: at most 50 steps each way in X/Y and 90 in rotation");
  if (!(max_scale_change > 0 && max_scale_change <= 0.5)) errors.push_back("align max_scale_change must be in (0, 0.5]");
  return errors;
}

namespace {

struct AlignLevel {
  int factor = 1;           // level pixels are factor x factor frame pixels
  CameraModel camera;       // pinhole at this level
  cv::Mat grad_x, grad_y;   // Gaussian-smoothed frame gradients, CV_32F, grey levels per pixel
  double sigma = 1;         // smoothing, level pixels
  double metres_per_px = 0; // at the object's depth
};

// Coverage of each ROI pixel by the moved object as CV_32F in [0, 1]
// (estimator/pose_fit.h: SilhouetteCoverage).
cv::Mat Coverage(const SilhouetteCaster& caster, const CameraModel& camera, const cv::Rect& roi, int ss,
                 const PlanarDelta& delta, std::atomic<long>* rays) {
  std::vector<float> values =
      SilhouetteCoverage(caster, camera, PixelRect{roi.x, roi.y, roi.width, roi.height}, ss, delta, rays);
  return cv::Mat(roi.height, roi.width, CV_32F, values.data()).clone();
}

// Mean frame contrast across the silhouette's contour:
// sum |grad I . grad M| / sum |grad M|, both smoothed by the level's sigma.
double ContourContrast(const AlignLevel& level, const cv::Mat& coverage, const cv::Rect& roi) {
  cv::Mat smooth, mx, my;
  cv::GaussianBlur(coverage, smooth, cv::Size(0, 0), level.sigma, level.sigma, cv::BORDER_REPLICATE);
  cv::Sobel(smooth, mx, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(smooth, my, CV_32F, 0, 1, 3, 1.0 / 8);
  const cv::Mat gx = level.grad_x(roi), gy = level.grad_y(roi);
  double num = 0, den = 0;
  for (int y = 0; y < roi.height; ++y) {
    const float *ax = mx.ptr<float>(y), *ay = my.ptr<float>(y), *bx = gx.ptr<float>(y), *by = gy.ptr<float>(y);
    for (int x = 0; x < roi.width; ++x) {
      num += std::abs(ax[x] * bx[x] + ay[x] * by[x]);
      den += std::sqrt(ax[x] * ax[x] + ay[x] * ay[x]);
    }
  }
  return den > 1e-9 ? num / den : 0.0;
}

// Pixels of `camera` that the object can cover when moved by up to radius_m
// from `centre` (estimator/pose_fit.h: SilhouetteBounds).
cv::Rect RegionOfInterest(const SilhouetteCaster& caster, const CameraModel& camera, const PlanarDelta& centre,
                          double radius_m, double max_scale, int pad) {
  const PixelRect r = SilhouetteBounds(caster, camera, centre, radius_m, max_scale, pad);
  return cv::Rect(r.x, r.y, r.width, r.height);
}

std::vector<cv::Point> ContourOf(const cv::Mat& coverage, const cv::Rect& roi) {
  cv::Mat binary = coverage > 0.5f;
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(binary, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  std::vector<cv::Point> out;
  for (const auto& c : contours)
    for (const cv::Point& p : c) out.push_back(p + roi.tl());
  return out;
}

}  // namespace

AlignResult AlignObject(const Scene& scene, const cv::Mat& frame, const AlignOptions& options) {
  // Long: one search read top to bottom (pyramid, grid, simplex per level, report) whose lambdas share its state.
  if (const auto errors = options.Check(); !errors.empty()) throw std::invalid_argument(Join(errors, "; "));
  const auto start = std::chrono::steady_clock::now();
  AlignResult result;
  result.object = FindObject(scene, options.object);
  const CameraModel& native = scene.camera;
  const std::string frame_name = "frame";
  if (frame.empty()) throw std::invalid_argument("the frame is empty");
  const double aspect_frame = static_cast<double>(frame.cols) / frame.rows;
  const double aspect_camera = static_cast<double>(native.width) / native.height;
  if (std::abs(aspect_frame / aspect_camera - 1) > 0.005)
    throw std::invalid_argument(fmt::format("the frame is {}x{} but the camera is {}x{} (aspect {:.4f} vs {:.4f})",
                                            frame.cols, frame.rows, native.width, native.height, aspect_frame,
                                            aspect_camera));
  // The camera at the frame's resolution (distortion kept: it lives in
  // normalised coordinates), then the frame undistorted to the same K.
  CameraModel at_frame = native;
  {
    const std::vector<double> distortion = native.distortion;
    at_frame = native.Rescaled(frame.cols, frame.rows);
    at_frame.distortion = distortion;
  }
  cv::Mat grey = GreyFloat(frame, frame_name);
  if (!at_frame.distortion.empty()) {
    cv::Mat undistorted;
    cv::undistort(grey, undistorted, CameraMatrix(at_frame), DistortionVector(at_frame));
    grey = undistorted;
  }
  CameraModel pinhole = at_frame;
  pinhole.distortion.clear();

  const SilhouetteCaster caster(scene, result.object);
  result.pivot_in_world = caster.pivot();
  const Eigen::Vector3d pivot_in_camera =
      pinhole.camera_from_world_rotation * caster.pivot() + pinhole.camera_from_world_translation;
  if (!(pivot_in_camera.z() > 0))
    throw std::runtime_error(fmt::format("'{}' is behind the camera", scene.surfaces[result.object].name));
  const double depth = pivot_in_camera.z();
  const double object_px = 2 * caster.radius() / (depth / pinhole.fx);
  const int coarse = std::clamp(static_cast<int>(std::lround(std::log2(std::max(object_px, 1.0) / 64.0))), 0, 4);

  std::vector<AlignLevel> levels(coarse + 1);
  for (int l = 0; l <= coarse; ++l) {
    AlignLevel& L = levels[l];
    L.factor = 1 << l;
    const int w = std::max(16, static_cast<int>(std::lround(static_cast<double>(grey.cols) / L.factor)));
    const int h = std::max(16, static_cast<int>(std::lround(static_cast<double>(grey.rows) / L.factor)));
    cv::Mat image;
    if (l == 0)
      image = grey;
    else
      cv::resize(grey, image, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    L.camera = l == 0 ? pinhole : pinhole.Rescaled(w, h);
    L.metres_per_px = depth / L.camera.fx;
    L.sigma = l == coarse && coarse > 0 ? std::max(1.0, 0.5 * options.step_m / L.metres_per_px) : 1.0;
    cv::Mat smooth;
    cv::GaussianBlur(image, smooth, cv::Size(0, 0), L.sigma, L.sigma, cv::BORDER_REPLICATE);
    cv::Sobel(smooth, L.grad_x, CV_32F, 1, 0, 3, 1.0 / 8);
    cv::Sobel(smooth, L.grad_y, CV_32F, 0, 1, 3, 1.0 / 8);
  }

  std::atomic<long> rays{0};
  const int n_params = options.fit_scale ? 4 : 3;
  const double r = std::max(caster.radius(), 1e-6);
  const double max_scale = options.fit_scale ? options.max_scale_change : 0.0;
  // Parameters in level pixels at the object: x, y, arc length of the
  // rotation at the object's radius, and log scale times that radius.
  auto to_delta = [&](const Eigen::VectorXd& p, double u) {
    PlanarDelta d;
    d.dx = p[0] * u;
    d.dy = p[1] * u;
    d.theta_deg = p[2] * u / r * 180.0 / kPi;
    d.scale = n_params > 3 ? std::exp(p[3] * u / r) : 1.0;
    return d;
  };
  auto to_params = [&](const PlanarDelta& d, double u) {
    Eigen::VectorXd p(n_params);
    p[0] = d.dx / u;
    p[1] = d.dy / u;
    p[2] = d.theta_deg * kPi / 180.0 * r / u;
    if (n_params > 3) p[3] = std::log(d.scale) * r / u;
    return p;
  };
  auto in_bounds = [&](const PlanarDelta& d) {
    return std::abs(d.dx) <= options.search_m + 2 * options.step_m &&
           std::abs(d.dy) <= options.search_m + 2 * options.step_m &&
           std::abs(d.theta_deg) <= options.search_deg + 2 * options.step_deg &&
           std::abs(d.scale - 1) <= max_scale + 1e-12;
  };
  auto contrast_at = [&](const AlignLevel& L, const PlanarDelta& d, const cv::Rect& roi, cv::Mat* coverage_out) {
    ++result.evaluations;
    cv::Mat coverage = Coverage(caster, L.camera, roi, 4, d, &rays);
    const double c = ContourContrast(L, coverage, roi);
    if (coverage_out) *coverage_out = coverage;
    return c;
  };
  auto pad_for = [](const AlignLevel& L) { return static_cast<int>(std::ceil(3 * L.sigma)) + 4; };

  // Coarse grid on the smoothest level.
  const AlignLevel& C = levels[coarse];
  const cv::Rect coarse_roi =
      RegionOfInterest(caster, C.camera, PlanarDelta{}, options.search_m * std::sqrt(2.0) + options.step_m, max_scale,
                       pad_for(C));
  if (coarse_roi.area() == 0)
    throw std::runtime_error(fmt::format("'{}' is not in the camera's view", scene.surfaces[result.object].name));
  struct Candidate {
    PlanarDelta delta;
    double contrast;
  };
  std::vector<Candidate> grid;
  const int nxy = static_cast<int>(std::floor(options.search_m / options.step_m + 1e-9));
  const int nrot = static_cast<int>(std::floor(options.search_deg / options.step_deg + 1e-9));
  for (int i = -nxy; i <= nxy; ++i)
    for (int j = -nxy; j <= nxy; ++j)
      for (int k = -nrot; k <= nrot; ++k) {
        PlanarDelta d;
        d.dx = i * options.step_m;
        d.dy = j * options.step_m;
        d.theta_deg = k * options.step_deg;
        grid.push_back({d, contrast_at(C, d, coarse_roi, nullptr)});
      }
  std::sort(grid.begin(), grid.end(), [](const Candidate& a, const Candidate& b) { return a.contrast > b.contrast; });
  std::vector<Candidate> seeds;
  for (const Candidate& c : grid) {
    if (seeds.size() >= 4) break;
    const bool near = std::any_of(seeds.begin(), seeds.end(), [&](const Candidate& s) {
      return std::abs(s.delta.dx - c.delta.dx) < 1.5 * options.step_m &&
             std::abs(s.delta.dy - c.delta.dy) < 1.5 * options.step_m &&
             std::abs(s.delta.theta_deg - c.delta.theta_deg) < 1.5 * options.step_deg;
    });
    if (!near) seeds.push_back(c);
  }

  // Nelder-Mead from each seed on the coarse level, then the best one down the pyramid.
  PlanarDelta best;
  double best_f = std::numeric_limits<double>::infinity();
  for (const Candidate& s : seeds) {
    const double u = C.metres_per_px;
    auto f = [&](const Eigen::VectorXd& p) {
      const PlanarDelta d = to_delta(p, u);
      return in_bounds(d) ? -contrast_at(C, d, coarse_roi, nullptr) : 1.0;
    };
    const double step = std::max(1.0, 0.5 * options.step_m / u);
    const NelderMeadMinimum m = MinimizeNelderMead(f, to_params(s.delta, u), step, 0.05, 40 * n_params);
    if (m.f < best_f) {
      best_f = m.f;
      best = to_delta(m.x, u);
    }
  }
  for (int l = coarse - 1; l >= 0; --l) {
    const AlignLevel& L = levels[l];
    const double u = L.metres_per_px;
    const double radius = std::max(4 * levels[l + 1].metres_per_px, 0.25 * options.step_m);
    const cv::Rect roi = RegionOfInterest(caster, L.camera, best, radius, max_scale, pad_for(L));
    auto f = [&](const Eigen::VectorXd& p) {
      const PlanarDelta d = to_delta(p, u);
      return in_bounds(d) ? -contrast_at(L, d, roi, nullptr) : 1.0;
    };
    const NelderMeadMinimum m = MinimizeNelderMead(f, to_params(best, u), 1.0, 0.01, 50 * n_params);
    best = to_delta(m.x, u);
  }
  result.delta = best;

  // Report at full resolution.
  const AlignLevel& F = levels[0];
  cv::Mat before, after;
  const cv::Rect roi_before = RegionOfInterest(caster, F.camera, PlanarDelta{}, 0.0, 0.0, pad_for(F));
  const cv::Rect roi_after = RegionOfInterest(caster, F.camera, best, 0.0, 0.0, pad_for(F));
  result.contrast_before = contrast_at(F, PlanarDelta{}, roi_before, &before);
  result.contrast_after = contrast_at(F, best, roi_after, &after);
  const std::vector<cv::Point> contour_after = ContourOf(after, roi_after);
  std::vector<cv::Point> contour_before = ContourOf(before, roi_before);
  result.contour_pixels = static_cast<int>(contour_after.size());
  if (!contour_after.empty()) {
    // Frame edges (Canny on the smoothed gradients, thresholds relative to
    // the contrast along the contour) and their distance to the contour.
    std::vector<float> magnitudes;
    for (const cv::Point& p : contour_after)
      magnitudes.push_back(std::hypot(F.grad_x.at<float>(p), F.grad_y.at<float>(p)));
    std::nth_element(magnitudes.begin(), magnitudes.begin() + magnitudes.size() / 2, magnitudes.end());
    const double scale = 1000.0 / std::max(1e-6f, magnitudes[magnitudes.size() / 2]);
    cv::Mat dx, dy, edges, distance;
    F.grad_x(roi_after).convertTo(dx, CV_16S, scale);
    F.grad_y(roi_after).convertTo(dy, CV_16S, scale);
    cv::Canny(dx, dy, edges, 150, 300, true);
    cv::distanceTransform(edges == 0, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    std::vector<float> d;
    for (const cv::Point& p : contour_after) d.push_back(distance.at<float>(p - roi_after.tl()));
    std::sort(d.begin(), d.end());
    result.residual_mean_px = std::accumulate(d.begin(), d.end(), 0.0) / d.size();
    result.residual_p90_px = d[std::min(d.size() - 1, d.size() * 9 / 10)];
  }
  // Contours back in the frame's own (possibly distorted) pixels.
  auto to_frame = [&](const std::vector<cv::Point>& pts) {
    std::vector<cv::Point> out;
    for (const cv::Point& p : pts) {
      if (at_frame.distortion.empty()) {
        out.push_back(p);
        continue;
      }
      const Eigen::Vector2d xy((p.x - pinhole.cx) / pinhole.fx, (p.y - pinhole.cy) / pinhole.fy);
      const Eigen::Vector2d uv = DistortNormalized(at_frame, xy);
      out.emplace_back(static_cast<int>(std::lround(uv.x())), static_cast<int>(std::lround(uv.y())));
    }
    return out;
  };
  result.contour_before = to_frame(contour_before);
  result.contour_after = to_frame(contour_after);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

void WriteAlignOverlay(const std::string& path, const cv::Mat& frame, const AlignResult& result) {
  cv::Mat canvas = ToBgr8(frame);
  const int thick = std::max(1, canvas.cols / 900);
  for (const cv::Point& p : result.contour_before) cv::circle(canvas, p, thick, cv::Scalar(0, 0, 255), -1);
  for (const cv::Point& p : result.contour_after) cv::circle(canvas, p, thick, cv::Scalar(0, 220, 0), -1);
  const std::string lines[2] = {
      "red: scene placement, green: aligned",
      fmt::format("dx {:+.1f} mm, dy {:+.1f} mm, {:+.2f} deg{}", result.delta.dx * 1000, result.delta.dy * 1000,
                  result.delta.theta_deg,
                  result.delta.scale != 1 ? fmt::format(", scale {:.4f}", result.delta.scale) : std::string())};
  const double font = std::max(0.35, canvas.cols / 1800.0);
  for (int i = 0; i < 2; ++i) {
    const cv::Point at(6, static_cast<int>((20 + 18 * i) * font / 0.4));
    cv::putText(canvas, lines[i], at, cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(0, 0, 0), 3 * thick, cv::LINE_AA);
    cv::putText(canvas, lines[i], at, cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(255, 255, 255), thick, cv::LINE_AA);
  }
  WritePngAtomically(path, canvas);
}

}  // namespace umbra
