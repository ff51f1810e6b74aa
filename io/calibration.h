// Setting up a real site: the camera's intrinsics and pose from a printed
// chessboard (OpenCV calib3d), and the object's placement on the ground from
// its silhouette in a frame (our own ray caster, estimator/embree_scene.h).
// Used by `umbra calibrate` and `umbra align` (cli/setup_commands.h);
// conventions: estimator/conventions.h (world Z up, metres; world-to-camera
// extrinsics, OpenCV axes; pixel centres at integers). Implemented by
// io/chessboard.cc (pattern, detection), io/calibration.cc (intrinsics, pose,
// camera YAML), io/alignment.cc and io/scene_edit.cc (scene-file edits).
//
// The pattern frame. A chessboard of `cols` x `rows` inner corners has
// (cols + 1) x (rows + 1) squares. Its frame has X along the side with `cols`
// corners, Y along the other, Z out of the printed face (up when it lies on
// the ground), and its origin at an inner corner: corner (i, j) (row i < rows,
// column j < cols) is at (j s, i s, 0), s the square size. The frame is fixed
// by the colours, never by the order a detector happens to return: the square
// [k, k+1] x [l, l+1] (in squares) is black when k + l is even, so the square
// diagonally inside the origin (between corners (0,0) and (1,1)) is black.
// Seen from above as printed by MakeChessboardImage, X points right, Y up,
// and the origin is the inner corner at the bottom-left. That is unambiguous
// only when one of cols, rows is odd and the other even (e.g. 9x6); other
// sizes are refused.
//
// Errors are std::runtime_error (bad images, pattern not found, degenerate
// input), std::invalid_argument (bad options) or ConfigError (YAML files),
// each naming the image or file. Functions are thread-compatible.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "estimator/pose_fit.h"
#include "estimator/scene.h"

namespace umbra {

// ------------------------------------------------------------ the pattern

struct ChessboardSpec {
  int cols = 9;             // inner corners along the pattern's X axis, >= 3
  int rows = 6;             // inner corners along Y, >= 3; cols and rows of different parity
  double square_m = 0.025;  // side of one square, metres, > 0
  // Lists every violation (empty = fine).
  std::vector<std::string> Check() const;
  // "9x6 inner corners (10x7 squares of 25.0 mm)".
  std::string Describe() const;
};

// Parses "COLSxROWS" (e.g. "9x6") into two positive integers; throws
// std::invalid_argument naming `what` otherwise.
std::array<int, 2> ParseGridSize(const std::string& text, const std::string& what);

// Corner (i, j) at index i * cols + j: (j s, i s, 0) in the pattern frame, metres.
std::vector<Eigen::Vector3d> ChessboardCornersInPattern(const ChessboardSpec& spec);

// A printable raster of the pattern.
struct PatternImage {
  cv::Mat image;              // CV_8UC1, 0 = black, 255 = white paper
  int px_per_square = 0;      // pixels per square side
  int margin_px = 0;          // white border on every side, pixels
  double metres_per_px = 0;   // square_m / px_per_square: the print size that keeps squares exact
  // The pattern origin in image coordinates with pixel (0, 0) covering
  // [0, 1] x [0, 1] (x right, y down): (margin + s, margin + rows s), s = px_per_square.
  Eigen::Vector2d origin_px = Eigen::Vector2d::Zero();
  double width_m() const { return image.cols * metres_per_px; }
  double height_m() const { return image.rows * metres_per_px; }
};

// The chessboard at `dpi` (pixels per inch; the square is rounded to a whole
// number of pixels, metres_per_px keeps it exact) with a white margin of
// `margin_m` on every side (a quiet zone the detectors need; about half a
// square or more). Throws std::invalid_argument on bad values or an image
// above 20000 pixels a side.
PatternImage MakeChessboardImage(const ChessboardSpec& spec, double dpi, double margin_m);

// Writes the pattern as an 8-bit grey PNG whose pHYs chunk holds its exact
// resolution (1 / metres_per_px), so that printing it at its own size
// ("actual size", 100%) reproduces the squares. Atomic (PATH.tmp + rename).
void WritePatternPng(const std::string& path, const PatternImage& pattern);
// Writes the same pattern as a one-page vector PDF whose page is exactly the
// pattern with its margin (squares exact at 100% scale). Atomic.
void WritePatternPdf(const std::string& path, const ChessboardSpec& spec, double margin_m);

// ------------------------------------------------------------ detection

struct ChessboardDetection {
  std::string source;                 // image path, for messages
  int width = 0, height = 0;          // image size, pixels
  bool found = false;
  // Sub-pixel corners in the pattern frame's order (index i * cols + j), pixels.
  std::vector<cv::Point2f> corners;
  std::string problem;                // why not found (with a hint when another size is visible)
};

// Finds the chessboard (cv::findChessboardCornersSB, then
// cv::findChessboardCorners if that fails; a board of another size visible
// is reported as such, a hint at a wrong pattern size), refines it with
// cv::cornerSubPix on the full-precision grey image and orders the corners
// into the pattern frame (mirror and 180-degree ambiguities resolved by the
// square colours). `image`: 8- or 16-bit, 1, 3 (BGR) or 4 channels.
ChessboardDetection DetectChessboard(const cv::Mat& image, const ChessboardSpec& spec, const std::string& source);

// ------------------------------------------------------------ calibration

// Where the pattern lies for the ground image: point_in_world =
// Rz(yaw) * point_in_pattern + (x, y, z).
struct PatternPlacement {
  double x = 0, y = 0;   // world position of the pattern origin, metres
  double z = 0;          // height of the printed face (0: on the ground plane), metres
  double yaw_deg = 0;    // rotation of the pattern's X axis from world +X towards +Y, degrees
  Eigen::Vector3d ToWorld(const Eigen::Vector3d& point_in_pattern) const;
};

struct CalibrationOptions {
  ChessboardSpec pattern;
  // Distortion coefficients to estimate: 0 (none), 4 (k1 k2 p1 p2), 5 (+ k3)
  // or 8 (OpenCV's rational model k1..k6). Ignored with known intrinsics.
  int distortion_coefficients = 5;
  // Known intrinsics (width, height, fx, fy, cx, cy, distortion; extrinsics
  // ignored): if set, no intrinsic calibration is done and only the ground
  // image is used.
  std::optional<CameraModel> known_intrinsics;
  PatternPlacement placement;
  int min_images = 3;  // views needed for intrinsics, >= 1
  std::vector<std::string> Check() const;
};

struct ImageError {
  std::string source;
  double rms_px = 0;  // RMS reprojection error over the image's corners
  double max_px = 0;  // largest corner error
};

struct CalibrationResult {
  CameraModel camera;             // intrinsics + world-to-camera pose from the ground image
  bool intrinsics_estimated = false;
  int views = 0;                  // images used for the intrinsics (ground image included)
  double rms_px = 0;              // RMS reprojection error over all views and corners (intrinsics fit)
  std::vector<ImageError> per_image;  // every image used, ground image last
  // Standard deviations of fx, fy, cx, cy, then the distortion coefficients
  // (OpenCV's estimate from the Jacobian); empty with known intrinsics.
  std::vector<double> intrinsics_stddev;
  ImageError ground;              // the ground image after solvePnP + LM refinement
  std::vector<cv::Point2f> ground_detected;     // detected corners in the ground image
  std::vector<cv::Point2f> ground_reprojected;  // world corners projected with the result
  std::vector<std::string> warnings;            // worth telling the user (outlier views, poor coverage)
};

// Intrinsics and distortion from `images` (cv::calibrateCamera; the ground
// image joins them unless already listed) or options.known_intrinsics, then
// the pose from `ground_image` (cv::solvePnP IPPE + solvePnPRefineLM) with
// the pattern's world corners given by options.placement. Throws
// std::invalid_argument for bad options and std::runtime_error naming the
// images that cannot be read, differ in size from the first (or from the
// known intrinsics), or do not show the pattern, and when there are fewer
// than options.min_images views.
CalibrationResult CalibrateFromImages(const std::vector<std::string>& images, const std::string& ground_image,
                                      const CalibrationOptions& options);

// The `camera:` block of a scene file (io/scene_file.h schema: width,
// height, fx, fy, cx, cy, distortion, R, t), preceded by `comment` lines
// (each prefixed with "# "). Ends with a newline.
std::string CameraYaml(const CameraModel& camera, const std::vector<std::string>& comment = {});

// Intrinsics (width, height, fx, fy, cx, cy, distortion) from the `camera:`
// block of a file: a camera.yaml written by `umbra calibrate` or a scene file
// (its other sections are not read). Throws ConfigError.
CameraModel ReadCameraIntrinsics(const std::string& path);

// The ground image with the detected corners (green circles), the
// reprojected ones (red crosses), the world axes at the pattern origin
// (X red, Y green, Z blue; 2 squares long) and the RMS error. PNG, atomic.
void WriteCalibrationOverlay(const std::string& path, const std::string& ground_image,
                             const CalibrationResult& result, const ChessboardSpec& spec,
                             const PatternPlacement& placement);

// ------------------------------------------------------------ alignment

// PlanarDelta (a change of an object's placement on the ground) and
// DeltaTransform: estimator/pose_fit.h.

struct AlignOptions {
  std::string object;          // surface name; empty = the scene's only mesh surface
  bool fit_scale = false;      // also fit a uniform scale
  double search_m = 0.04;      // coarse search half-width in X and Y around the scene's placement, metres, > 0
  double search_deg = 15;      // coarse search half-width in rotation, degrees, >= 0
  double step_m = 0.01;        // coarse grid step in X and Y, metres, > 0
  double step_deg = 5;         // coarse grid step in rotation, degrees, > 0
  double max_scale_change = 0.15;  // |scale - 1| allowed with fit_scale, (0, 0.5]
  std::vector<std::string> Check() const;
};

struct AlignResult {
  int object = -1;                 // index into scene.surfaces
  Eigen::Vector3d pivot_in_world = Eigen::Vector3d::Zero();
  PlanarDelta delta;               // the correction found (apply to the scene's placement)
  // Mean frame contrast across the predicted silhouette contour (the cost the
  // search maximises; grey levels of the encoded frame, 0..1), at the scene's
  // placement and after alignment, full resolution.
  double contrast_before = 0, contrast_after = 0;
  // Distance from the aligned silhouette's contour pixels to the nearest
  // frame edge pixel (Canny), pixels: mean and 90th percentile (both sets
  // are whole pixels, so a perfect fit reads about 0.3 to 0.6 and 1).
  double residual_mean_px = 0, residual_p90_px = 0;
  int contour_pixels = 0;
  int evaluations = 0;             // silhouettes rendered
  double seconds = 0;
  // Contour points (full-resolution pixels) before and after, for overlays.
  std::vector<cv::Point> contour_before, contour_after;
};

// Refines the named object's placement (x, y, rotation about Z; scale with
// fit_scale) so that its silhouette, ray cast from the scene's camera
// (occlusion by the other surfaces included), lies on the edges of `frame`:
// coarse grid search on a blurred, downsampled pyramid level, then
// Nelder-Mead down to full resolution on the mean contrast across the
// contour (|grad frame . grad silhouette| over |grad silhouette|, both
// Gaussian-smoothed). `frame`: 8/16-bit grey or BGR(A) at the camera's
// resolution or its aspect ratio (undistorted first when the camera has
// distortion). Throws std::invalid_argument for bad options, an unknown
// object (listing the surfaces) or a frame of another aspect ratio, and
// std::runtime_error when the object is not in view.
AlignResult AlignObject(const Scene& scene, const cv::Mat& frame, const AlignOptions& options);

// Writes a copy of the scene file `scene_in` to `scene_out` in which the
// surface `object` has its placement composed with `delta` (a `transform:`
// stays a 4x4 matrix; otherwise translation, rotation {axis, degrees} and
// scale are written), keeping every other line and comment. Relative file
// names (mesh, texture, mask) are rewritten for scene_out's folder. Throws
// ConfigError for a file the edit cannot handle (e.g. a flow-style surface).
void WriteAlignedScene(const std::string& scene_in, const std::string& scene_out, const std::string& object,
                       const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world);

// Writes a copy of the scene file `scene_in` to `scene_out` with its
// `camera:` block replaced by `camera` (comments elsewhere kept, relative
// file names rewritten for scene_out's folder). Throws ConfigError.
void WriteSceneWithCamera(const std::string& scene_in, const std::string& scene_out, const CameraModel& camera,
                          const std::vector<std::string>& comment = {});

// The frame with the silhouette contour before (red) and after (green) alignment. PNG, atomic.
void WriteAlignOverlay(const std::string& path, const cv::Mat& frame, const AlignResult& result);

}  // namespace umbra
