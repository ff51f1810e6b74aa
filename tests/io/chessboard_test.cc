// The printed pattern and its detection (io/calibration.h): the image and
// PDF have the stated physical size, ambiguous sizes are refused, and the
// pattern's frame (origin and axes) is fixed by the colours, whatever order
// the detector returns.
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

}  // namespace
}  // namespace umbra
