// The report's PNG plotter (OpenCV): scatter and line series on linear or
// log axes, with a Pareto front, point labels, reference lines and a legend.
// Every plot is 960x640 pixels, white background, the plot area inset by the
// margins below. Stateless; safe to call from any thread.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

namespace umbra::report {

struct Series {
  std::string name;
  std::vector<double> x, y;  // data units; points that are not finite (or <= 0 on a log axis) are skipped
  int color = 0;   // index into the palette
  int marker = 0;  // 0 circle, 1 square, 2 triangle, 3 diamond, 4 cross, 5 plus
  bool line = true;
};

struct PlotSpec {
  std::string title, xlabel, ylabel;
  bool logx = true, logy = true;
  std::vector<Series> series;
  std::vector<std::pair<double, double>> front;       // ringed: on the front (within the tolerance)
  std::vector<std::pair<double, double>> front_line;  // a black step line: the strict front
  std::vector<std::pair<std::pair<double, double>, std::string>> labels;  // text next to points
  std::vector<std::pair<double, std::string>> vlines, hlines;            // reference lines
};

// The image and plot-area geometry (pixels) and the padded data range of a
// spec: where a data point lands. Axis ranges cover every drawable point and
// reference line, padded by 6% (of the decades, on a log axis); with nothing
// drawable they are [0, 1] (linear) or [1, 10] (log).
struct PlotLayout {
  static constexpr int kWidth = 960, kHeight = 640, kLeft = 90, kRight = 230, kTop = 50, kBottom = 70;
  static constexpr int kPlotWidth = kWidth - kLeft - kRight, kPlotHeight = kHeight - kTop - kBottom;
  bool logx = true, logy = true;
  double xlo = 0, xhi = 1, ylo = 0, yhi = 1;  // data units

  int X(double x) const;  // pixel column of data x
  int Y(double y) const;  // pixel row of data y (rows grow downwards)
  // Whether (x, y) can be drawn: finite, and > 0 on a log axis.
  bool Drawable(double x, double y) const;
};

PlotLayout LayoutFor(const PlotSpec& spec);

// The plot as a kHeight x kWidth CV_8UC3 (BGR) image.
cv::Mat RenderPlot(const PlotSpec& spec);

// RenderPlot, PNG-encoded and written atomically to `path`. Throws
// std::runtime_error naming the path if it cannot be encoded or written.
void WritePlot(const PlotSpec& spec, const std::string& path);

}  // namespace umbra::report
