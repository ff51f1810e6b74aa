// The printed pattern (raster, PNG with pHYs, PDF) and its detection in an image.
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
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "estimator/path_tracer.h"
#include "io/atomic_file.h"
#include "io/image_codec.h"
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

namespace {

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
  std::vector<std::uint8_t> png = EncodePng(pattern.image, path);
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

}  // namespace umbra
