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
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/path_tracer.h"
#include "io/atomic_file.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

std::string Join(const std::vector<std::string>& items, const std::string& separator) {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : separator) + s;
  return out;
}

// Rotation about +Z by `radians` (counter-clockwise seen from above).
Eigen::Matrix3d RotationZ(double radians) { return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

// Grey image as float in [0, 1] (full precision of 8- and 16-bit inputs).
cv::Mat GreyFloat(const cv::Mat& image, const std::string& source) {
  double full_scale = 0;
  if (image.depth() == CV_8U) {
    full_scale = 255.0;
  } else if (image.depth() == CV_16U) {
    full_scale = 65535.0;
  } else {
    throw std::runtime_error(source + ": unsupported pixel depth (8- or 16-bit images only)");
  }
  cv::Mat grey;
  if (image.channels() == 1) {
    grey = image;
  } else if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  } else {
    throw std::runtime_error(source + ": unsupported channel count " + std::to_string(image.channels()));
  }
  cv::Mat out;
  grey.convertTo(out, CV_32F, 1.0 / full_scale);
  return out;
}

cv::Mat ToBgr8(const cv::Mat& image) {
  cv::Mat eight;
  if (image.depth() == CV_16U)
    image.convertTo(eight, CV_8U, 1.0 / 257.0);
  else if (image.depth() == CV_32F)
    image.convertTo(eight, CV_8U, 255.0);
  else
    eight = image;
  cv::Mat bgr;
  if (eight.channels() == 1)
    cv::cvtColor(eight, bgr, cv::COLOR_GRAY2BGR);
  else if (eight.channels() == 4)
    cv::cvtColor(eight, bgr, cv::COLOR_BGRA2BGR);
  else
    bgr = eight.clone();
  return bgr;
}

void WritePngAtomically(const std::string& path, const cv::Mat& image) {
  std::vector<unsigned char> bytes;
  if (!cv::imencode(".png", image, bytes)) throw std::runtime_error(path + ": cannot encode the PNG");
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

cv::Mat ReadImage(const std::string& path) {
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": no such file");
  cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) throw std::runtime_error(path + ": cannot read the image");
  return image;
}

// CRC-32 (ISO 3309, as PNG chunks use).
std::uint32_t Crc32(const unsigned char* data, std::size_t n, std::uint32_t crc = 0xFFFFFFFFu) {
  for (std::size_t i = 0; i < n; ++i) {
    crc ^= data[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return crc;
}

void PutBigEndian32(std::uint32_t v, std::vector<unsigned char>* out) {
  for (int shift = 24; shift >= 0; shift -= 8) out->push_back(static_cast<unsigned char>(v >> shift));
}

}  // namespace

// ------------------------------------------------------------ the pattern

std::vector<std::string> ChessboardSpec::Check() const {
  std::vector<std::string> errors;
  if (cols < 3 || rows < 3 || cols > 200 || rows > 200)
    errors.push_back(fmt::format("pattern {}x{}: needs 3 to 200 inner corners each way", cols, rows));
  else if ((cols + rows) % 2 == 0)
    errors.push_back(fmt::format(
        "pattern {}x{}: its orientation would be ambiguous (a board with both counts odd or both even looks the "
        "same turned by 180 degrees); use one odd and one even count of inner corners, e.g. 9x6",
        cols, rows));
  if (!(square_m > 0) || !std::isfinite(square_m)) errors.push_back("square size must be positive (metres)");
  return errors;
}

std::string ChessboardSpec::Describe() const {
  return fmt::format("{}x{} inner corners ({}x{} squares of {:.4g} mm)", cols, rows, cols + 1, rows + 1,
                     square_m * 1000);
}

std::array<int, 2> ParseGridSize(const std::string& text, const std::string& what) {
  static const std::regex re(R"(^\s*(\d{1,4})\s*[xX]\s*(\d{1,4})\s*$)");
  std::smatch m;
  if (!std::regex_match(text, m, re))
    throw std::invalid_argument(what + ": expected COLSxROWS such as 9x6, got '" + text + "'");
  return {std::stoi(m[1].str()), std::stoi(m[2].str())};
}

std::vector<Eigen::Vector3d> ChessboardCornersInPattern(const ChessboardSpec& spec) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(static_cast<size_t>(spec.cols) * spec.rows);
  for (int i = 0; i < spec.rows; ++i)
    for (int j = 0; j < spec.cols; ++j) points.emplace_back(j * spec.square_m, i * spec.square_m, 0.0);
  return points;
}

PatternImage MakeChessboardImage(const ChessboardSpec& spec, double dpi, double margin_m) {
  if (const auto errors = spec.Check(); !errors.empty()) throw std::invalid_argument(Join(errors, "; "));
  if (!(dpi > 0) || !std::isfinite(dpi)) throw std::invalid_argument("dpi must be positive");
  if (!(margin_m >= 0) || !std::isfinite(margin_m)) throw std::invalid_argument("margin must be >= 0 (metres)");
  PatternImage p;
  p.px_per_square = static_cast<int>(std::lround(spec.square_m / 0.0254 * dpi));
  if (p.px_per_square < 4)
    throw std::invalid_argument(fmt::format("{} dpi gives {} pixels per {:.4g} mm square: use at least 4 (raise --dpi)",
                                            dpi, p.px_per_square, spec.square_m * 1000));
  p.metres_per_px = spec.square_m / p.px_per_square;
  p.margin_px = static_cast<int>(std::lround(margin_m / p.metres_per_px));
  const long width = 2L * p.margin_px + static_cast<long>(spec.cols + 1) * p.px_per_square;
  const long height = 2L * p.margin_px + static_cast<long>(spec.rows + 1) * p.px_per_square;
  if (width > 20000 || height > 20000)
    throw std::invalid_argument(fmt::format("the pattern would be {}x{} pixels: lower --dpi", width, height));
  p.image = cv::Mat(static_cast<int>(height), static_cast<int>(width), CV_8UC1, cv::Scalar(255));
  const int s = p.px_per_square, m = p.margin_px;
  // Square [k, k+1] x [l, l+1] (pattern X right, Y up) is black when k + l is
  // even; image rows grow downwards, so Y = rows - (r - m) / s.
  for (int k = -1; k < spec.cols; ++k)
    for (int l = -1; l < spec.rows; ++l)
      if (((k + l) % 2 + 2) % 2 == 0)
        p.image(cv::Rect(m + (k + 1) * s, m + (spec.rows - l - 1) * s, s, s)).setTo(0);
  p.origin_px = Eigen::Vector2d(m + s, m + static_cast<double>(spec.rows) * s);
  return p;
}

void WritePatternPng(const std::string& path, const PatternImage& pattern) {
  std::vector<unsigned char> png;
  if (!cv::imencode(".png", pattern.image, png)) throw std::runtime_error(path + ": cannot encode the PNG");
  // Insert a pHYs chunk (pixels per metre, unit 1 = metre) right after IHDR:
  // 8 signature bytes + IHDR (4 length + 4 type + 13 data + 4 CRC).
  constexpr std::size_t kAfterIhdr = 8 + 4 + 4 + 13 + 4;
  if (png.size() < kAfterIhdr) throw std::runtime_error(path + ": unexpected PNG encoding");
  const auto ppm = static_cast<std::uint32_t>(std::lround(1.0 / pattern.metres_per_px));
  std::vector<unsigned char> chunk;
  PutBigEndian32(9, &chunk);
  for (char c : std::string("pHYs")) chunk.push_back(static_cast<unsigned char>(c));
  PutBigEndian32(ppm, &chunk);
  PutBigEndian32(ppm, &chunk);
  chunk.push_back(1);
  PutBigEndian32(Crc32(chunk.data() + 4, chunk.size() - 4) ^ 0xFFFFFFFFu, &chunk);
  png.insert(png.begin() + kAfterIhdr, chunk.begin(), chunk.end());
  WriteFileAtomically(path, png.data(), png.size());
}

void WritePatternPdf(const std::string& path, const ChessboardSpec& spec, double margin_m) {
  if (const auto errors = spec.Check(); !errors.empty()) throw std::invalid_argument(Join(errors, "; "));
  if (!(margin_m >= 0) || !std::isfinite(margin_m)) throw std::invalid_argument("margin must be >= 0 (metres)");
  constexpr double kPointsPerMetre = 72.0 / 0.0254;
  const double s = spec.square_m * kPointsPerMetre, m = margin_m * kPointsPerMetre;
  const double width = 2 * m + (spec.cols + 1) * s, height = 2 * m + (spec.rows + 1) * s;
  // PDF user space has y up, like the pattern's Y: square [k, k+1] x [l, l+1]
  // starts at (m + (k + 1) s, m + (l + 1) s).
  std::string content = "0 g\n";
  for (int k = -1; k < spec.cols; ++k)
    for (int l = -1; l < spec.rows; ++l)
      if (((k + l) % 2 + 2) % 2 == 0)
        content += fmt::format("{:.4f} {:.4f} {:.4f} {:.4f} re\n", m + (k + 1) * s, m + (l + 1) * s, s, s);
  content += "f\n";
  std::vector<std::string> objects = {
      "<< /Type /Catalog /Pages 2 0 R >>",
      "<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
      fmt::format("<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {:.4f} {:.4f}] /Contents 4 0 R /Resources << >> >>",
                  width, height),
      fmt::format("<< /Length {} >>\nstream\n{}endstream", content.size(), content),
      fmt::format("<< /Title (umbra chessboard {}) /Creator (umbra calibrate --make-pattern) >>", spec.Describe()),
  };
  std::string pdf = "%PDF-1.4\n";
  std::vector<std::size_t> offsets;
  for (size_t i = 0; i < objects.size(); ++i) {
    offsets.push_back(pdf.size());
    pdf += fmt::format("{} 0 obj\n{}\nendobj\n", i + 1, objects[i]);
  }
  const std::size_t xref = pdf.size();
  pdf += fmt::format("xref\n0 {}\n0000000000 65535 f \n", objects.size() + 1);
  for (std::size_t off : offsets) pdf += fmt::format("{:010d} 00000 n \n", off);
  pdf += fmt::format("trailer\n<< /Size {} /Root 1 0 R /Info 5 0 R >>\nstartxref\n{}\n%%EOF\n", objects.size() + 1,
                     xref);
  WriteFileAtomically(path, pdf.data(), pdf.size());
}

// ------------------------------------------------------------ detection

namespace {

float Bilinear(const cv::Mat& grey, double x, double y) {
  x = std::clamp(x, 0.0, grey.cols - 1.001);
  y = std::clamp(y, 0.0, grey.rows - 1.001);
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float* r0 = grey.ptr<float>(y0);
  const float* r1 = grey.ptr<float>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

// Homography from grid coordinates (X = j, Y = i, in squares) to the image.
cv::Mat GridHomography(const std::vector<cv::Point2f>& corners, int cols, int rows) {
  std::vector<cv::Point2f> grid;
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) grid.emplace_back(static_cast<float>(j), static_cast<float>(i));
  return cv::findHomography(grid, corners, 0);
}

cv::Point2d Apply(const cv::Mat& h, double x, double y) {
  const double w = h.at<double>(2, 0) * x + h.at<double>(2, 1) * y + h.at<double>(2, 2);
  return {(h.at<double>(0, 0) * x + h.at<double>(0, 1) * y + h.at<double>(0, 2)) / w,
          (h.at<double>(1, 0) * x + h.at<double>(1, 1) * y + h.at<double>(1, 2)) / w};
}

// Puts detected corners into the pattern frame's order (calibration.h):
// first the handedness (Z out of the print towards the camera: on screen,
// X turns to Y counter-clockwise, a negative Jacobian determinant in image
// coordinates with v down), then the 180-degree turn from the colours.
bool CanonicalOrder(const cv::Mat& grey, int cols, int rows, std::vector<cv::Point2f>* corners) {
  auto at = [&](int i, int j) -> cv::Point2f& { return (*corners)[static_cast<size_t>(i) * cols + j]; };
  cv::Mat h = GridHomography(*corners, cols, rows);
  if (h.empty()) return false;
  const double cx = (cols - 1) / 2.0, cy = (rows - 1) / 2.0;
  const cv::Point2d o = Apply(h, cx, cy), ex = Apply(h, cx + 0.5, cy), ey = Apply(h, cx, cy + 0.5);
  const double det = (ex.x - o.x) * (ey.y - o.y) - (ex.y - o.y) * (ey.x - o.x);
  if (det > 0) {  // mirrored: reverse the rows
    for (int i = 0; i < rows / 2; ++i)
      for (int j = 0; j < cols; ++j) std::swap(at(i, j), at(rows - 1 - i, j));
    h = GridHomography(*corners, cols, rows);
    if (h.empty()) return false;
  }
  // Inner square (k, l) spans [k, k+1] x [l, l+1]; black when k + l is even.
  double even = 0, odd = 0;
  int n_even = 0, n_odd = 0;
  for (int l = 0; l + 1 < rows; ++l)
    for (int k = 0; k + 1 < cols; ++k) {
      double sum = 0;
      for (double a : {-0.2, 0.0, 0.2})
        for (double b : {-0.2, 0.0, 0.2}) {
          const cv::Point2d p = Apply(h, k + 0.5 + a, l + 0.5 + b);
          sum += Bilinear(grey, p.x, p.y);
        }
      ((k + l) % 2 == 0 ? even : odd) += sum / 9;
      ++((k + l) % 2 == 0 ? n_even : n_odd);
    }
  if (even / std::max(n_even, 1) > odd / std::max(n_odd, 1)) std::reverse(corners->begin(), corners->end());
  return true;
}

// True if the checkerboard continues beyond the detected corners on some
// side: the squares just outside the board's outer ring of squares still
// alternate in the board's own pattern (a real board ends in its white
// border instead). Orientation-independent: it compares the parity contrast
// outside with the one inside the detected grid.
bool ExtendsBeyond(const cv::Mat& grey, int cols, int rows, const std::vector<cv::Point2f>& corners) {
  const cv::Mat h = GridHomography(corners, cols, rows);
  if (h.empty()) return false;
  // Mean grey of square [k, k+1] x [l, l+1] (grid units), or NaN outside the image.
  auto square = [&](int k, int l) {
    double sum = 0;
    for (double a : {-0.2, 0.0, 0.2})
      for (double b : {-0.2, 0.0, 0.2}) {
        const cv::Point2d p = Apply(h, k + 0.5 + a, l + 0.5 + b);
        if (!(p.x >= 0 && p.y >= 0 && p.x <= grey.cols - 1 && p.y <= grey.rows - 1))
          return std::numeric_limits<double>::quiet_NaN();
        sum += Bilinear(grey, p.x, p.y);
      }
    return sum / 9;
  };
  // Parity contrast: mean of one colour minus the other (sign from k + l).
  auto contrast = [&](const std::vector<std::pair<int, int>>& squares) {
    double even = 0, odd = 0;
    int n_even = 0, n_odd = 0;
    for (const auto& [k, l] : squares) {
      const double v = square(k, l);
      if (!std::isfinite(v)) continue;
      if ((k + l) % 2 == 0) {
        even += v;
        ++n_even;
      } else {
        odd += v;
        ++n_odd;
      }
    }
    if (n_even < 2 || n_odd < 2) return 0.0;
    return odd / n_odd - even / n_even;
  };
  std::vector<std::pair<int, int>> inner;
  for (int k = 0; k + 1 < cols; ++k)
    for (int l = 0; l + 1 < rows; ++l) inner.emplace_back(k, l);
  const double reference = std::abs(contrast(inner));
  std::vector<std::pair<int, int>> sides[4];
  for (int l = -1; l < rows; ++l) sides[0].emplace_back(-2, l), sides[1].emplace_back(cols, l);
  for (int k = -1; k < cols; ++k) sides[2].emplace_back(k, -2), sides[3].emplace_back(k, rows);
  const double sign = contrast(inner) >= 0 ? 1.0 : -1.0;
  for (const auto& side : sides)
    if (sign * contrast(side) > 0.5 * reference) return true;
  return false;
}

}  // namespace

ChessboardDetection DetectChessboard(const cv::Mat& image, const ChessboardSpec& spec, const std::string& source) {
  if (const auto errors = spec.Check(); !errors.empty()) throw std::invalid_argument(Join(errors, "; "));
  ChessboardDetection d;
  d.source = source;
  d.width = image.cols;
  d.height = image.rows;
  const cv::Mat grey = GreyFloat(image, source);
  cv::Mat grey8;
  grey.convertTo(grey8, CV_8U, 255.0);
  const cv::Size size(spec.cols, spec.rows);
  std::vector<cv::Point2f> corners;
  // The sector-based detector first (fast, and it fails fast).
  bool found = cv::findChessboardCornersSB(grey8, size, corners, 0);
  if (!found) {
    // Is a chessboard of another size visible? Then --pattern is wrong.
    std::vector<cv::Point2f> any;
    cv::Mat meta;
    const bool some_board = cv::findChessboardCornersSB(grey8, cv::Size(3, 3), any, cv::CALIB_CB_LARGER, meta);
    if (some_board && !meta.empty()) {
      const int big = std::max(meta.cols, meta.rows), small = std::min(meta.cols, meta.rows);
      // (A bare 3x3 is the seed itself, not evidence of a board's size.)
      if (big > 3 && (big != std::max(spec.cols, spec.rows) || small != std::min(spec.cols, spec.rows))) {
        d.problem = fmt::format("no {}x{} chessboard found (one of {}x{} inner corners is visible: is --pattern "
                                "right, and is the whole board in view?)",
                                spec.cols, spec.rows, big, small);
        return d;
      }
    }
    found = cv::findChessboardCornersSB(grey8, size, corners, cv::CALIB_CB_EXHAUSTIVE);
    // The classic detector last, and only where the sector-based one sees no
    // board at all: on a board of another size it searches for seconds.
    if (!found && !some_board)
      found = cv::findChessboardCorners(grey8, size, corners,
                                        cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
  }
  if (!found || corners.size() != static_cast<size_t>(spec.cols) * spec.rows) {
    d.problem = fmt::format("no {}x{} chessboard found (the whole board with its white border must be in view)",
                            spec.cols, spec.rows);
    return d;
  }
  if (ExtendsBeyond(grey, spec.cols, spec.rows, corners)) {
    // The detectors also find part of a larger board: refuse that, or a
    // wrong --pattern would pass silently with wrong geometry.
    d.problem = fmt::format("the {}x{} corners found are part of a larger chessboard: is --pattern right (count "
                            "the inner corners, where four squares meet)?",
                            spec.cols, spec.rows);
    return d;
  }
  // cornerSubPix window: well inside one square.
  double min_spacing = std::numeric_limits<double>::infinity();
  for (int i = 0; i < spec.rows; ++i)
    for (int j = 0; j < spec.cols; ++j) {
      const cv::Point2f& p = corners[static_cast<size_t>(i) * spec.cols + j];
      if (j + 1 < spec.cols) min_spacing = std::min(min_spacing, cv::norm(p - corners[static_cast<size_t>(i) * spec.cols + j + 1]));
      if (i + 1 < spec.rows) min_spacing = std::min(min_spacing, cv::norm(p - corners[static_cast<size_t>(i + 1) * spec.cols + j]));
    }
  if (!(min_spacing >= 6)) {
    d.problem = fmt::format("the chessboard's squares are only {:.1f} pixels wide (need 6 or more: move closer)",
                            min_spacing);
    return d;
  }
  const int half = std::clamp(static_cast<int>(min_spacing * 0.35), 2, 11);
  cv::cornerSubPix(grey, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
  if (!CanonicalOrder(grey, spec.cols, spec.rows, &corners)) {
    d.problem = "the detected corners do not form a grid";
    return d;
  }
  d.corners = std::move(corners);
  d.found = true;
  return d;
}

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

cv::Mat CameraMatrix(const CameraModel& c) {
  return (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
}

cv::Mat DistortionVector(const CameraModel& c) {
  if (c.distortion.empty()) return cv::Mat::zeros(1, 4, CV_64F);
  cv::Mat d(1, static_cast<int>(c.distortion.size()), CV_64F);
  for (size_t k = 0; k < c.distortion.size(); ++k) d.at<double>(0, static_cast<int>(k)) = c.distortion[k];
  return d;
}

bool SamePath(const std::string& a, const std::string& b) {
  std::error_code ea, eb;
  const fs::path pa = fs::weakly_canonical(a, ea), pb = fs::weakly_canonical(b, eb);
  return (!ea && !eb) ? pa == pb : a == b;
}

}  // namespace

CalibrationResult CalibrateFromImages(const std::vector<std::string>& images, const std::string& ground_image,
                                      const CalibrationOptions& options) {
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

namespace {

std::string Num(double v) { return fmt::format("{:.10g}", v == 0 ? 0.0 : v); }

std::string NumList(const std::vector<double>& v) {
  std::vector<std::string> items;
  for (double x : v) items.push_back(Num(x));
  return "[" + Join(items, ", ") + "]";
}

}  // namespace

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

Eigen::Matrix4d DeltaTransform(const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world) {
  const Eigen::Matrix3d a = delta.scale * RotationZ(delta.theta_deg * kPi / 180.0);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = a;
  m.topRightCorner<3, 1>() = pivot_in_world + Eigen::Vector3d(delta.dx, delta.dy, 0) - a * pivot_in_world;
  return m;
}

namespace {

// Ray casts one object's silhouette as the object is moved by a PlanarDelta,
// without rebuilding its BVH: each world ray is taken into the object's
// scene-file placement by the inverse similarity instead. The other
// surfaces are kept in a second scene so that they can hide the object.
class SilhouetteCaster {
 public:
  SilhouetteCaster(const Scene& scene, int object) {
    object_meshes_.push_back(scene.surfaces[object]);
    for (size_t i = 0; i < scene.surfaces.size(); ++i)
      if (static_cast<int>(i) != object) static_meshes_.push_back(scene.surfaces[i]);
    object_scene_ = std::make_unique<EmbreeScene>(object_meshes_);
    if (!static_meshes_.empty()) static_scene_ = std::make_unique<EmbreeScene>(static_meshes_);
    const std::vector<Eigen::Vector3f>& v = object_meshes_[0].positions;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    double zmin = std::numeric_limits<double>::infinity(), zmax = -zmin;
    for (const Eigen::Vector3f& p : v) {
      sum += p.cast<double>();
      zmin = std::min(zmin, static_cast<double>(p.z()));
      zmax = std::max(zmax, static_cast<double>(p.z()));
    }
    pivot_ = Eigen::Vector3d(sum.x() / v.size(), sum.y() / v.size(), zmin);
    for (const Eigen::Vector3f& p : v)
      radius_ = std::max(radius_, (p.cast<double>() - pivot_).head<2>().norm());
    height_ = zmax - zmin;
  }

  struct Pose {
    Eigen::Matrix3d rotation_inverse;  // Rz(-theta)
    Eigen::Vector3d shift;             // (dx, dy, 0)
    double scale = 1;
  };
  Pose PoseOf(const PlanarDelta& d) const {
    return {RotationZ(-d.theta_deg * kPi / 180.0), Eigen::Vector3d(d.dx, d.dy, 0), d.scale};
  }

  // True if the ray (unit `dir`) meets the moved object before anything else.
  bool Sees(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const Pose& pose) const {
    const Eigen::Vector3d local_origin = pose.rotation_inverse * (origin - pivot_ - pose.shift) / pose.scale + pivot_;
    const Eigen::Vector3d local_dir = pose.rotation_inverse * dir;
    const SurfaceHit hit = object_scene_->Intersect(local_origin, local_dir);
    if (!hit.hit) return false;
    if (!static_scene_) return true;
    const double t = hit.distance * pose.scale;  // the similarity scales distances
    const SurfaceHit other = static_scene_->Intersect(origin, dir);
    return !(other.hit && other.distance < t * (1 - 1e-7));
  }

  const Eigen::Vector3d& pivot() const { return pivot_; }
  double radius() const { return radius_; }
  double height() const { return height_; }

 private:
  std::vector<Mesh> object_meshes_, static_meshes_;  // EmbreeScene keeps references: declared first
  std::unique_ptr<EmbreeScene> object_scene_, static_scene_;
  Eigen::Vector3d pivot_ = Eigen::Vector3d::Zero();
  double radius_ = 0, height_ = 0;
};

struct AlignLevel {
  int factor = 1;           // level pixels are factor x factor frame pixels
  CameraModel camera;       // pinhole at this level
  cv::Mat grad_x, grad_y;   // Gaussian-smoothed frame gradients, CV_32F, grey levels per pixel
  double sigma = 1;         // smoothing, level pixels
  double metres_per_px = 0; // at the object's depth
};

// Coverage of each ROI pixel by the moved object, [roi.height x roi.width]
// CV_32F in [0, 1]: one ray through each pixel centre, then ss x ss
// stratified rays in the pixels next to a change (the contour band).
cv::Mat Coverage(const SilhouetteCaster& caster, const CameraModel& camera, const cv::Rect& roi, int ss,
                 const PlanarDelta& delta, std::atomic<long>* rays) {
  const SilhouetteCaster::Pose pose = caster.PoseOf(delta);
  const Eigen::Vector3d eye = camera.CenterInWorld();
  const Eigen::Matrix3d world_from_camera = camera.camera_from_world_rotation.transpose();
  auto sees = [&](double u, double v) {
    const Eigen::Vector3d dir =
        (world_from_camera * Eigen::Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0)).normalized();
    return caster.Sees(eye, dir, pose);
  };
  cv::Mat centre(roi.size(), CV_8U);
  tbb::parallel_for(tbb::blocked_range<int>(0, roi.height), [&](const tbb::blocked_range<int>& r) {
    for (int y = r.begin(); y < r.end(); ++y) {
      std::uint8_t* row = centre.ptr<std::uint8_t>(y);
      for (int x = 0; x < roi.width; ++x) row[x] = sees(roi.x + x, roi.y + y) ? 1 : 0;
    }
  });
  long traced = static_cast<long>(roi.area());
  cv::Mat coverage(roi.size(), CV_32F);
  std::atomic<long> extra{0};
  tbb::parallel_for(tbb::blocked_range<int>(0, roi.height), [&](const tbb::blocked_range<int>& r) {
    long local = 0;
    for (int y = r.begin(); y < r.end(); ++y) {
      float* out = coverage.ptr<float>(y);
      for (int x = 0; x < roi.width; ++x) {
        const std::uint8_t c = centre.at<std::uint8_t>(y, x);
        bool edge = false;
        for (int dy = -1; dy <= 1 && !edge; ++dy)
          for (int dx = -1; dx <= 1 && !edge; ++dx) {
            const int yy = std::clamp(y + dy, 0, roi.height - 1), xx = std::clamp(x + dx, 0, roi.width - 1);
            edge = centre.at<std::uint8_t>(yy, xx) != c;
          }
        if (!edge) {
          out[x] = c;
          continue;
        }
        int hits = 0;
        for (int a = 0; a < ss; ++a)
          for (int b = 0; b < ss; ++b)
            hits += sees(roi.x + x + (b + 0.5) / ss - 0.5, roi.y + y + (a + 0.5) / ss - 0.5) ? 1 : 0;
        local += ss * ss;
        out[x] = static_cast<float>(hits) / (ss * ss);
      }
    }
    extra += local;
  });
  if (rays) *rays += traced + extra.load();
  return coverage;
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
// from `centre` (any rotation, scale up to 1 + max_scale), padded.
cv::Rect RegionOfInterest(const SilhouetteCaster& caster, const CameraModel& camera, const PlanarDelta& centre,
                          double radius_m, double max_scale, int pad) {
  const Eigen::Vector3d p = caster.pivot() + Eigen::Vector3d(centre.dx, centre.dy, 0);
  const double r = caster.radius() * centre.scale * (1 + max_scale) + radius_m;
  const double h = caster.height() * centre.scale * (1 + max_scale);
  double u0 = std::numeric_limits<double>::infinity(), v0 = u0, u1 = -u0, v1 = -u0;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d q = p + Eigen::Vector3d(corner & 1 ? r : -r, corner & 2 ? r : -r, corner & 4 ? h : 0);
    double u, v;
    if (!camera.Project(q, &u, &v)) return cv::Rect(0, 0, camera.width, camera.height);
    u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
  }
  const cv::Rect box(static_cast<int>(std::floor(u0)) - pad, static_cast<int>(std::floor(v0)) - pad,
                     static_cast<int>(std::ceil(u1 - u0)) + 2 * pad + 1, static_cast<int>(std::ceil(v1 - v0)) + 2 * pad + 1);
  return box & cv::Rect(0, 0, camera.width, camera.height);
}

struct Minimum {
  Eigen::VectorXd x;
  double f = 0;
  int evaluations = 0;
};

// Nelder-Mead (reflection 1, expansion 2, contraction 1/2, shrink 1/2),
// stopping when the simplex is smaller than tol_x in every coordinate or
// after max_evaluations.
template <typename F>
Minimum NelderMead(F f, const Eigen::VectorXd& x0, double step, double tol_x, int max_evaluations) {
  const int n = static_cast<int>(x0.size());
  std::vector<Eigen::VectorXd> xs(n + 1, x0);
  std::vector<double> fs(n + 1);
  Minimum m;
  for (int i = 0; i < n; ++i) xs[i + 1][i] += step;
  for (int i = 0; i <= n; ++i) fs[i] = f(xs[i]);
  m.evaluations = n + 1;
  std::vector<int> order(n + 1);
  while (m.evaluations < max_evaluations) {
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return fs[a] < fs[b]; });
    const int best = order[0], worst = order[n], second = order[n - 1];
    double size = 0;
    for (int i = 0; i <= n; ++i) size = std::max(size, (xs[i] - xs[best]).cwiseAbs().maxCoeff());
    if (size < tol_x) break;
    Eigen::VectorXd centroid = Eigen::VectorXd::Zero(n);
    for (int i = 0; i <= n; ++i)
      if (i != worst) centroid += xs[i];
    centroid /= n;
    const Eigen::VectorXd xr = centroid + (centroid - xs[worst]);
    const double fr = f(xr);
    ++m.evaluations;
    if (fr < fs[best]) {
      const Eigen::VectorXd xe = centroid + 2 * (centroid - xs[worst]);
      const double fe = f(xe);
      ++m.evaluations;
      if (fe < fr) {
        xs[worst] = xe, fs[worst] = fe;
      } else {
        xs[worst] = xr, fs[worst] = fr;
      }
    } else if (fr < fs[second]) {
      xs[worst] = xr, fs[worst] = fr;
    } else {
      const bool outside = fr < fs[worst];
      const Eigen::VectorXd xc = outside ? Eigen::VectorXd(centroid + 0.5 * (xr - centroid))
                                         : Eigen::VectorXd(centroid + 0.5 * (xs[worst] - centroid));
      const double fc = f(xc);
      ++m.evaluations;
      if (fc < (outside ? fr : fs[worst])) {
        xs[worst] = xc, fs[worst] = fc;
      } else {
        for (int i = 0; i <= n; ++i)
          if (i != best) {
            xs[i] = xs[best] + 0.5 * (xs[i] - xs[best]);
            fs[i] = f(xs[i]);
            ++m.evaluations;
          }
      }
    }
  }
  const int best = static_cast<int>(std::min_element(fs.begin(), fs.end()) - fs.begin());
  m.x = xs[best];
  m.f = fs[best];
  return m;
}

int FindObject(const Scene& scene, const std::string& name) {
  std::vector<std::string> names;
  std::vector<int> meshes;
  for (size_t i = 0; i < scene.surfaces.size(); ++i) {
    names.push_back("'" + scene.surfaces[i].name + "'");
    if (scene.surfaces[i].positions.size() > 4) meshes.push_back(static_cast<int>(i));
  }
  if (name.empty()) {
    if (meshes.size() == 1) return meshes[0];
    throw std::invalid_argument(fmt::format("{}: name the object to align (surfaces: {})", scene.source, Join(names, ", ")));
  }
  for (size_t i = 0; i < scene.surfaces.size(); ++i)
    if (scene.surfaces[i].name == name) return static_cast<int>(i);
  throw std::invalid_argument(
      fmt::format("{}: no surface named '{}' (surfaces: {})", scene.source, name, Join(names, ", ")));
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
    const Minimum m = NelderMead(f, to_params(s.delta, u), step, 0.05, 40 * n_params);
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
    const Minimum m = NelderMead(f, to_params(best, u), 1.0, 0.01, 50 * n_params);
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

// ------------------------------------------------------------ scene file edits

namespace {

// A scene file as lines, edited in place so that everything not touched
// (comments, layout, other sections) stays as the user wrote it.
struct SceneText {
  std::string file;
  std::vector<std::string> lines;
  YAML::Node root;

  static SceneText Load(const std::string& path) {
    const YamlDocument doc = LoadYamlDocument(path, "scene file");
    SceneText s;
    s.file = path;
    s.root = doc.root;
    std::stringstream in(doc.text);
    for (std::string line; std::getline(in, line);) s.lines.push_back(line);
    return s;
  }
  std::string Text() const {
    std::string out;
    for (const std::string& l : lines) out += l + "\n";
    return out;
  }
};

// Column of the first character, -1 for a blank or comment-only line.
int IndentOf(const std::string& line) {
  const size_t i = line.find_first_not_of(' ');
  if (i == std::string::npos || line[i] == '#' || line[i] == '\r') return -1;
  return static_cast<int>(i);
}

// The entries of a block-style map in the text: each key's first line and
// the line after its value (trailing blank and comment lines excluded).
struct MapLayout {
  int column = 0;
  std::vector<std::tuple<std::string, int, int>> keys;  // key, first line, end line (exclusive)
};

MapLayout LayoutOf(const SceneText& text, const YAML::Node& map, const std::string& what) {
  if (!map.IsMap()) throw ConfigError(text.file, map.Mark().line + 1, what, "expected a map");
  if (map.Style() == YAML::EmitterStyle::Flow)
    throw ConfigError(text.file, map.Mark().line + 1, what,
                      "written in flow style ({...}): write it in block style (one key per line) so that umbra can "
                      "edit it");
  MapLayout layout;
  std::vector<std::pair<std::string, int>> keys;
  int column = -1;
  for (auto it = map.begin(); it != map.end(); ++it) {
    const YAML::Mark mark = it->first.Mark();
    if (column < 0) column = mark.column;
    if (mark.column != column || mark.line < 0)
      throw ConfigError(text.file, mark.line + 1, what, "cannot locate the map's keys in the text");
    keys.emplace_back(it->first.as<std::string>(), mark.line);
  }
  layout.column = std::max(column, 0);
  std::sort(keys.begin(), keys.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
  const int n_lines = static_cast<int>(text.lines.size());
  for (size_t k = 0; k < keys.size(); ++k) {
    int end;
    if (k + 1 < keys.size()) {
      end = keys[k + 1].second;
    } else {  // the map ends at the first line indented less than its keys
      end = keys[k].second + 1;
      while (end < n_lines) {
        const std::string& l = text.lines[end];
        const int indent = IndentOf(l);
        if (indent >= 0 && (indent < layout.column || l.rfind("---", 0) == 0 || l.rfind("...", 0) == 0)) break;
        if (indent == layout.column && l[indent] != '-') break;
        ++end;
      }
    }
    while (end - 1 > keys[k].second && IndentOf(text.lines[end - 1]) < 0) --end;
    layout.keys.emplace_back(keys[k].first, keys[k].second, end);
  }
  return layout;
}

// Removes the entries `remove` of the map and writes `entries` (lines
// relative to the map's indentation) where the first removed one was, or
// after the last entry.
void ReplaceEntries(SceneText* text, const MapLayout& layout, const std::vector<std::string>& remove,
                    const std::vector<std::string>& entries) {
  std::vector<bool> drop(text->lines.size(), false);
  int insert_at = -1;
  for (const auto& [key, first, end] : layout.keys)
    if (std::find(remove.begin(), remove.end(), key) != remove.end()) {
      for (int l = first; l < end; ++l) drop[l] = true;
      if (insert_at < 0 || first < insert_at) insert_at = first;
    }
  std::string first_prefix(layout.column, ' ');
  if (insert_at < 0) {
    insert_at = layout.keys.empty() ? static_cast<int>(text->lines.size()) : std::get<2>(layout.keys.back());
  } else {
    // The first entry of a list item shares the line with its "- ".
    first_prefix = text->lines[insert_at].substr(0, layout.column);
  }
  std::vector<std::string> out;
  for (int l = 0; l <= static_cast<int>(text->lines.size()); ++l) {
    if (l == insert_at)
      for (size_t e = 0; e < entries.size(); ++e)
        out.push_back((e == 0 ? first_prefix : std::string(layout.column, ' ')) + entries[e]);
    if (l < static_cast<int>(text->lines.size()) && !drop[l]) out.push_back(text->lines[l]);
  }
  text->lines = std::move(out);
}

// Rewrites a relative file name at a scalar node so that it still names the
// same file from `out_dir`.
void RebaseScalar(SceneText* text, const YAML::Node& node, bool in_flow, const fs::path& in_dir,
                  const fs::path& out_dir) {
  if (!node.IsScalar()) return;
  const std::string value = node.as<std::string>();
  if (value.empty() || fs::path(value).is_absolute()) return;
  const YAML::Mark mark = node.Mark();
  if (mark.line < 0 || mark.line >= static_cast<int>(text->lines.size())) return;
  std::string& line = text->lines[mark.line];
  const size_t begin = static_cast<size_t>(mark.column);
  if (begin >= line.size()) return;
  size_t end = begin;
  if (line[begin] == '"' || line[begin] == '\'') {
    const char q = line[begin];
    end = begin + 1;
    while (end < line.size() && !(line[end] == q && line[end - 1] != '\\')) ++end;
    ++end;
  } else {
    end = line.size();
    const size_t comment = line.find(" #", begin);
    if (comment != std::string::npos) end = comment;
    if (in_flow) end = std::min(end, line.find_first_of(",}]", begin));
    while (end > begin && line[end - 1] == ' ') --end;
  }
  std::error_code ec;
  const fs::path target = fs::weakly_canonical(in_dir / value, ec);
  std::string rebased = fs::relative(ec ? in_dir / value : target, out_dir, ec).generic_string();
  if (ec || rebased.empty()) rebased = (in_dir / value).generic_string();
  static const std::regex plain(R"(^[A-Za-z0-9_./+-]+$)");
  if (!std::regex_match(rebased, plain)) {
    std::string quoted = "\"";
    for (char c : rebased) quoted += (c == '"' || c == '\\') ? std::string("\\") + c : std::string(1, c);
    rebased = quoted + "\"";
  }
  line.replace(begin, end - begin, rebased);
}

void RebaseFileNames(SceneText* text, const std::string& scene_in, const std::string& scene_out) {
  const fs::path in_dir = fs::absolute(scene_in).parent_path();
  const fs::path out_dir = fs::absolute(scene_out).parent_path();
  std::error_code e1, e2;
  if (fs::weakly_canonical(in_dir, e1) == fs::weakly_canonical(out_dir, e2) && !e1 && !e2) return;
  const YAML::Node& root = text->root;
  if (root["model"] && root["model"].IsMap() && root["model"]["mask"])
    RebaseScalar(text, root["model"]["mask"], root["model"].Style() == YAML::EmitterStyle::Flow, in_dir, out_dir);
  if (root["surfaces"] && root["surfaces"].IsSequence())
    for (const YAML::Node& s : root["surfaces"]) {
      if (!s.IsMap()) continue;
      const bool flow = s.Style() == YAML::EmitterStyle::Flow;
      if (s["mesh"]) RebaseScalar(text, s["mesh"], flow, in_dir, out_dir);
      const YAML::Node albedo = s["albedo"];
      if (albedo && albedo.IsMap() && albedo["texture"])
        RebaseScalar(text, albedo["texture"], flow || albedo.Style() == YAML::EmitterStyle::Flow, in_dir, out_dir);
    }
}

std::vector<double> FlatNumbers(const YAML::Node& node) {
  std::vector<double> out;
  if (node.IsScalar()) {
    out.push_back(node.as<double>());
  } else if (node.IsSequence()) {
    for (const YAML::Node& n : node) {
      const std::vector<double> inner = FlatNumbers(n);
      out.insert(out.end(), inner.begin(), inner.end());
    }
  }
  return out;
}

void WriteText(const std::string& path, const SceneText& text) {
  const std::string out = text.Text();
  WriteFileAtomically(path, out.data(), out.size());
}

}  // namespace

void WriteAlignedScene(const std::string& scene_in, const std::string& scene_out, const std::string& object,
                       const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world) {
  const Scene scene = LoadScene(scene_in);  // validates the file and the object's name
  const int index = FindObject(scene, object);
  SceneText text = SceneText::Load(scene_in);
  const YAML::Node item = text.root["surfaces"][index];
  const std::string key = fmt::format("surfaces[{}]", index);
  if (!item["mesh"])
    throw ConfigError(scene_in, item.Mark().line + 1, key, "only mesh surfaces can be aligned (planes stay as given)");
  const Eigen::Matrix4d d = DeltaTransform(delta, pivot_in_world);
  std::vector<std::string> entries;
  auto row = [](const Eigen::RowVectorXd& v) {
    std::vector<double> x(v.data(), v.data() + v.size());
    return NumList(x);
  };
  if (item["transform"]) {
    const std::vector<double> t = FlatNumbers(item["transform"]);
    if (t.size() != 16) throw ConfigError(scene_in, item["transform"].Mark().line + 1, key + ".transform", "expected 4x4");
    Eigen::Matrix4d old;
    for (int i = 0; i < 16; ++i) old(i / 4, i % 4) = t[i];
    const Eigen::Matrix4d now = d * old;
    entries.push_back("transform: [" + row(now.row(0)) + ", " + row(now.row(1)) + ", " + row(now.row(2)) + ", " +
                      row(now.row(3)) + "]");
  } else {
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    if (item["translation"]) {
      const std::vector<double> t = FlatNumbers(item["translation"]);
      translation = Eigen::Vector3d(t.at(0), t.at(1), t.at(2));
    }
    if (const YAML::Node r = item["rotation"]) {
      if (r.IsMap()) {
        const std::vector<double> axis = FlatNumbers(r["axis"]);
        rotation = Eigen::AngleAxisd(r["degrees"].as<double>() * kPi / 180.0,
                                     Eigen::Vector3d(axis.at(0), axis.at(1), axis.at(2)).normalized())
                       .toRotationMatrix();
      } else {
        const std::vector<double> m = FlatNumbers(r);
        for (int i = 0; i < 9; ++i) rotation(i / 3, i % 3) = m.at(i);
        const Eigen::JacobiSVD<Eigen::Matrix3d> svd(rotation, Eigen::ComputeFullU | Eigen::ComputeFullV);
        rotation = svd.matrixU() * svd.matrixV().transpose();
      }
    }
    const Eigen::Vector3d new_translation = d.topLeftCorner<3, 3>() * translation + d.topRightCorner<3, 1>();
    const Eigen::AngleAxisd aa(RotationZ(delta.theta_deg * kPi / 180.0) * rotation);
    Eigen::Vector3d axis = aa.axis();
    double degrees = aa.angle() * 180.0 / kPi;
    if (std::abs(degrees) < 1e-12) axis = Eigen::Vector3d::UnitZ(), degrees = 0;
    Eigen::Index largest = 0;
    axis.cwiseAbs().maxCoeff(&largest);
    if (axis[largest] < 0) axis = -axis, degrees = -degrees;
    entries.push_back("translation: " + NumList({new_translation.x(), new_translation.y(), new_translation.z()}));
    entries.push_back("rotation: {axis: " + NumList({axis.x(), axis.y(), axis.z()}) + ", degrees: " + Num(degrees) + "}");
    if (const YAML::Node s = item["scale"]) {
      std::vector<double> v = FlatNumbers(s);
      for (double& x : v) x *= delta.scale;
      entries.push_back("scale: " + (s.IsSequence() ? NumList(v) : Num(v.at(0))));
    } else if (delta.scale != 1) {
      entries.push_back("scale: " + Num(delta.scale));
    }
  }
  RebaseFileNames(&text, scene_in, scene_out);
  ReplaceEntries(&text, LayoutOf(text, item, key), {"transform", "translation", "rotation", "scale"}, entries);
  WriteText(scene_out, text);
}

void WriteSceneWithCamera(const std::string& scene_in, const std::string& scene_out, const CameraModel& camera,
                          const std::vector<std::string>& comment) {
  SceneText text = SceneText::Load(scene_in);
  if (!text.root.IsMap() || !text.root["camera"])
    throw ConfigError(scene_in, 1, "camera", "the scene file has no camera: block to replace");
  std::vector<std::string> entries;
  std::stringstream block(CameraYaml(camera, comment));
  for (std::string line; std::getline(block, line);) entries.push_back(line);
  RebaseFileNames(&text, scene_in, scene_out);
  ReplaceEntries(&text, LayoutOf(text, text.root, "camera"), {"camera"}, entries);
  WriteText(scene_out, text);
}

}  // namespace umbra
