// The report's plotter (cli/report/plots.h): the PNG has the fixed size,
// lines land where the layout puts their data on linear and log axes,
// reference lines are drawn, and NaN, non-positive (on log axes) and empty
// series are skipped without crashing.
#include "cli/report/plots.h"

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "tests/support/test_support.h"

namespace umbra::report {
namespace {

namespace fs = std::filesystem;

// Max per-channel distance between the pixel at (x, y) and a BGR colour.
int Distance(const cv::Mat& img, int x, int y, cv::Vec3b bgr) {
  const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
  int d = 0;
  for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(static_cast<int>(p[c]) - static_cast<int>(bgr[c])));
  return d;
}

const cv::Vec3b kWhite(255, 255, 255), kFirstColour(180, 119, 31);  // palette entry 0

PlotSpec Diagonal(bool log_axes) {
  PlotSpec p;
  p.title = "diagonal";
  p.logx = p.logy = log_axes;
  Series s;
  s.name = "y = x";
  s.x = log_axes ? std::vector<double>{1, 100} : std::vector<double>{0, 1};
  s.y = s.x;
  p.series.push_back(s);
  return p;
}

TEST(Plots, WritesAPngOfTheFixedSize) {
  const fs::path dir = testing::ScratchDir("report_plots");
  const fs::path path = dir / "plot.png";
  WritePlot(Diagonal(false), path.string());
  const cv::Mat img = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, PlotLayout::kWidth);
  EXPECT_EQ(img.rows, PlotLayout::kHeight);
  EXPECT_EQ(img.cols, 960);
  EXPECT_EQ(img.rows, 640);
  fs::remove_all(dir);
}

TEST(Plots, LinearLineIsDrawnThroughItsData) {
  const PlotSpec p = Diagonal(false);
  const PlotLayout l = LayoutFor(p);
  // [0, 1] padded by 6% of the span on each side.
  EXPECT_NEAR(l.xlo, -0.06, 1e-12);
  EXPECT_NEAR(l.xhi, 1.06, 1e-12);
  EXPECT_NEAR(l.ylo, -0.06, 1e-12);
  // The middle of the data is the middle of the plot area.
  EXPECT_EQ(l.X(0.5), PlotLayout::kLeft + PlotLayout::kPlotWidth / 2);
  EXPECT_EQ(l.Y(0.5), PlotLayout::kTop + PlotLayout::kPlotHeight / 2);
  const cv::Mat img = RenderPlot(p);
  for (double t : {0.3, 0.5, 0.7}) EXPECT_LT(Distance(img, l.X(t), l.Y(t), kFirstColour), 40) << t;
  // Off the line (and off the grid, which is at multiples of 0.2): background.
  EXPECT_EQ(Distance(img, l.X(0.5), l.Y(0.9), kWhite), 0);
  EXPECT_EQ(Distance(img, l.X(0.9), l.Y(0.3), kWhite), 0);
}

TEST(Plots, LogAxesPlaceDecadesEvenly) {
  const PlotSpec p = Diagonal(true);
  const PlotLayout l = LayoutFor(p);
  // The geometric middle (10) is the middle of the plot; the arithmetic one (50.5) is not.
  EXPECT_EQ(l.X(10), PlotLayout::kLeft + PlotLayout::kPlotWidth / 2);
  EXPECT_EQ(l.Y(10), PlotLayout::kTop + PlotLayout::kPlotHeight / 2);
  EXPECT_GT(l.X(50.5), l.X(10) + PlotLayout::kPlotWidth / 4);
  const cv::Mat img = RenderPlot(p);
  for (double t : {3.0, 30.0}) EXPECT_LT(Distance(img, l.X(t), l.Y(t), kFirstColour), 40) << t;
  EXPECT_EQ(Distance(img, l.X(30), l.Y(3), kWhite), 0);
  // Points at x <= 0 cannot be placed on a log axis: they leave the range alone.
  PlotSpec with_bad = p;
  with_bad.series[0].x.insert(with_bad.series[0].x.end(), {0, -1});
  with_bad.series[0].y.insert(with_bad.series[0].y.end(), {50, 1000});
  const PlotLayout lb = LayoutFor(with_bad);
  EXPECT_EQ(lb.ylo, l.ylo);
  EXPECT_EQ(lb.yhi, l.yhi);
  EXPECT_EQ(RenderPlot(with_bad).size(), img.size());
}

TEST(Plots, ReferenceLineIsDashedAtItsValue) {
  PlotSpec p = Diagonal(false);
  p.vlines.push_back({0.3, "floor"});
  const PlotLayout l = LayoutFor(p);
  const cv::Mat img = RenderPlot(p);
  // The first dash starts at the top of the plot area.
  EXPECT_LT(Distance(img, l.X(0.3), PlotLayout::kTop + 2, cv::Vec3b(0, 0, 160)), 10);
}

TEST(Plots, NanAndEmptySeriesAreSkipped) {
  PlotSpec p;
  p.logx = p.logy = false;
  Series gap;  // the NaN breaks the line: no segment crosses the middle
  gap.x = {0, 0.5, 1};
  gap.y = {0, NAN, 1};
  Series empty;
  empty.name = "empty";
  p.series = {gap, empty};
  const PlotLayout l = LayoutFor(p);
  EXPECT_NEAR(l.xlo, -0.06, 1e-12);
  EXPECT_NEAR(l.yhi, 1.06, 1e-12);
  const cv::Mat img = RenderPlot(p);
  EXPECT_EQ(img.size(), cv::Size(960, 640));
  EXPECT_EQ(Distance(img, l.X(0.5), l.Y(0.5), kWhite), 0);
  EXPECT_LT(Distance(img, l.X(0), l.Y(0), kFirstColour), 40);  // the markers of the finite points
  EXPECT_LT(Distance(img, l.X(1), l.Y(1), kFirstColour), 40);

  // Nothing drawable at all: the default ranges, and still a plot.
  PlotSpec nothing;
  Series all_nan;
  all_nan.x = {NAN, INFINITY};
  all_nan.y = {1, NAN};
  nothing.series = {all_nan, empty};
  nothing.front = {{NAN, 1}};
  nothing.labels = {{{NAN, NAN}, "lost"}};
  nothing.vlines = {{-1, "non-positive on a log axis"}};
  const PlotLayout ln = LayoutFor(nothing);
  EXPECT_LT(ln.xlo, 1);
  EXPECT_GT(ln.xhi, 10);
  EXPECT_EQ(RenderPlot(nothing).size(), cv::Size(960, 640));
}

}  // namespace
}  // namespace umbra::report
