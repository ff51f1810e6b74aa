// The plotter draws in a fixed order (grid, frame, reference lines, front,
// series, labels, legend, titles) so later layers stay readable on top.
#include "cli/report/plots.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>

#include "io/atomic_file.h"
#include "io/image_codec.h"

namespace umbra::report {
namespace {

const cv::Scalar kPalette[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},  {189, 103, 148},
                               {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};

void DrawMarker(cv::Mat& img, cv::Point p, int marker, const cv::Scalar& color) {
  const int r = 5;
  switch (marker % 6) {
    case 0: cv::circle(img, p, r, color, cv::FILLED, cv::LINE_AA); break;
    case 1: cv::rectangle(img, {p.x - r, p.y - r}, {p.x + r, p.y + r}, color, cv::FILLED); break;
    case 2: {
      std::vector<cv::Point> t{{p.x, p.y - r - 1}, {p.x - r, p.y + r}, {p.x + r, p.y + r}};
      cv::fillConvexPoly(img, t, color, cv::LINE_AA);
      break;
    }
    case 3: {
      std::vector<cv::Point> d{{p.x, p.y - r - 1}, {p.x + r + 1, p.y}, {p.x, p.y + r + 1}, {p.x - r - 1, p.y}};
      cv::fillConvexPoly(img, d, color, cv::LINE_AA);
      break;
    }
    case 4:
      cv::line(img, {p.x - r, p.y - r}, {p.x + r, p.y + r}, color, 2, cv::LINE_AA);
      cv::line(img, {p.x - r, p.y + r}, {p.x + r, p.y - r}, color, 2, cv::LINE_AA);
      break;
    default:
      cv::line(img, {p.x - r, p.y}, {p.x + r, p.y}, color, 2, cv::LINE_AA);
      cv::line(img, {p.x, p.y - r}, {p.x, p.y + r}, color, 2, cv::LINE_AA);
  }
}

std::string TickLabel(double v) {
  if (v == 0) return "0";
  const double a = std::fabs(v);
  if (a >= 1e-2 && a < 1e4) return fmt::format("{:g}", v);
  return fmt::format("{:.0e}", v);
}

// Tick positions for [lo, hi] (data units).
std::vector<double> Ticks(double lo, double hi, bool log_axis) {
  std::vector<double> ticks;
  if (log_axis) {
    const int a = static_cast<int>(std::floor(std::log10(lo))), b = static_cast<int>(std::ceil(std::log10(hi)));
    if (hi / lo < 8) return Ticks(lo, hi, false);  // within a decade: plain steps read better
    const bool minor = b - a <= 2;
    for (int e = a; e <= b; ++e)
      for (double m : minor ? std::vector<double>{1, 2, 5} : std::vector<double>{1}) {
        const double t = m * std::pow(10.0, e);
        if (t >= lo * 0.999 && t <= hi * 1.001) ticks.push_back(t);
      }
    return ticks;
  }
  const double span = hi - lo;
  const double raw = span / 6, mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double step = raw / mag < 2 ? 2 * mag : raw / mag < 5 ? 5 * mag : 10 * mag;
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * span; t += step) ticks.push_back(t);
  return ticks;
}


using L = PlotLayout;
const cv::Scalar kGrid(225, 225, 225), kInk(40, 40, 40), kReference(0, 0, 160), kBlack(0, 0, 0);

void DrawGridAndFrame(cv::Mat& img, const PlotLayout& l) {
  const int pw = L::kPlotWidth, ph = L::kPlotHeight;
  for (double t : Ticks(l.xlo, l.xhi, l.logx)) {
    cv::line(img, {l.X(t), L::kTop}, {l.X(t), L::kTop + ph}, kGrid, 1);
    const std::string s = TickLabel(t);
    cv::putText(img, s, {l.X(t) - 4 * static_cast<int>(s.size()), L::kTop + ph + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.42,
                kInk, 1, cv::LINE_AA);
  }
  for (double t : Ticks(l.ylo, l.yhi, l.logy)) {
    cv::line(img, {L::kLeft, l.Y(t)}, {L::kLeft + pw, l.Y(t)}, kGrid, 1);
    const std::string s = TickLabel(t);
    cv::putText(img, s, {L::kLeft - 8 - 8 * static_cast<int>(s.size()), l.Y(t) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42,
                kInk, 1, cv::LINE_AA);
  }
  cv::rectangle(img, {L::kLeft, L::kTop}, {L::kLeft + pw, L::kTop + ph}, kInk, 1);
}

// Dashed reference lines with their names.
void DrawReferenceLines(cv::Mat& img, const PlotSpec& spec, const PlotLayout& l) {
  const int pw = L::kPlotWidth, ph = L::kPlotHeight, left = L::kLeft, top = L::kTop;
  for (const auto& [v, name] : spec.vlines) {
    if (!(std::isfinite(v) && (!spec.logx || v > 0))) continue;
    for (int y = top; y < top + ph; y += 8) cv::line(img, {l.X(v), y}, {l.X(v), std::min(y + 4, top + ph)}, kReference, 1);
    cv::putText(img, name, {l.X(v) + 4, top + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.4, kReference, 1, cv::LINE_AA);
  }
  for (const auto& [v, name] : spec.hlines) {
    if (!(std::isfinite(v) && (!spec.logy || v > 0))) continue;
    for (int x = left; x < left + pw; x += 8)
      cv::line(img, {x, l.Y(v)}, {std::min(x + 4, left + pw), l.Y(v)}, kReference, 1);
    cv::putText(img, name, {left + 6, l.Y(v) - 5}, cv::FONT_HERSHEY_SIMPLEX, 0.4, kReference, 1, cv::LINE_AA);
  }
}

// The Pareto front: a step line through the non-dominated points, ringed.
void DrawFront(cv::Mat& img, const PlotSpec& spec, const PlotLayout& l) {
  if (!spec.front_line.empty()) {
    std::vector<std::pair<double, double>> f = spec.front_line;
    std::sort(f.begin(), f.end());
    for (std::size_t i = 0; i + 1 < f.size(); ++i) {
      if (!l.Drawable(f[i].first, f[i].second) || !l.Drawable(f[i + 1].first, f[i + 1].second)) continue;
      const cv::Point a{l.X(f[i].first), l.Y(f[i].second)}, b{l.X(f[i + 1].first), l.Y(f[i].second)},
          c{l.X(f[i + 1].first), l.Y(f[i + 1].second)};
      cv::line(img, a, b, kBlack, 1, cv::LINE_AA);
      cv::line(img, b, c, kBlack, 1, cv::LINE_AA);
    }
  }
  for (const auto& [x, y] : spec.front)
    if (l.Drawable(x, y)) cv::circle(img, {l.X(x), l.Y(y)}, 10, kBlack, 1, cv::LINE_AA);
}

void DrawSeriesAndLabels(cv::Mat& img, const PlotSpec& spec, const PlotLayout& l) {
  for (const Series& s : spec.series) {
    const cv::Scalar color = kPalette[s.color % 10];
    if (s.line)
      for (std::size_t i = 0; i + 1 < s.x.size(); ++i)
        if (l.Drawable(s.x[i], s.y[i]) && l.Drawable(s.x[i + 1], s.y[i + 1]))
          cv::line(img, {l.X(s.x[i]), l.Y(s.y[i])}, {l.X(s.x[i + 1]), l.Y(s.y[i + 1])}, color, 2, cv::LINE_AA);
    for (std::size_t i = 0; i < s.x.size(); ++i)
      if (l.Drawable(s.x[i], s.y[i])) DrawMarker(img, {l.X(s.x[i]), l.Y(s.y[i])}, s.marker, color);
  }
  for (const auto& [p, text] : spec.labels)
    if (l.Drawable(p.first, p.second)) {
      int baseline = 0;
      const int tw = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, 0.36, 1, &baseline).width;
      // Stay inside the plot: the label goes left of a point near the right edge.
      const int x = l.X(p.first) + 7 + tw > L::kLeft + L::kPlotWidth ? l.X(p.first) - 7 - tw : l.X(p.first) + 7;
      cv::putText(img, text, {x, l.Y(p.second) - 7}, cv::FONT_HERSHEY_SIMPLEX, 0.36, kInk, 1, cv::LINE_AA);
    }
}

// Legend (right of the plot), title and axis labels.
void DrawLegendAndTitles(cv::Mat& img, const PlotSpec& spec) {
  const int left = L::kLeft, top = L::kTop, pw = L::kPlotWidth, ph = L::kPlotHeight;
  int ly = top + 10;
  for (const Series& s : spec.series) {
    const cv::Scalar color = kPalette[s.color % 10];
    if (s.line) cv::line(img, {left + pw + 14, ly}, {left + pw + 40, ly}, color, 2, cv::LINE_AA);
    DrawMarker(img, {left + pw + 27, ly}, s.marker, color);
    cv::putText(img, s.name, {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, kInk, 1, cv::LINE_AA);
    ly += 20;
  }
  if (!spec.front.empty()) {
    cv::circle(img, {left + pw + 27, ly}, 9, kBlack, 1, cv::LINE_AA);
    cv::putText(img, "Pareto front (1%)", {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, kInk, 1,
                cv::LINE_AA);
    ly += 20;
    cv::line(img, {left + pw + 14, ly}, {left + pw + 40, ly}, kBlack, 1, cv::LINE_AA);
    cv::putText(img, "strict front", {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, kInk, 1, cv::LINE_AA);
  }
  cv::putText(img, spec.title, {left, top - 18}, cv::FONT_HERSHEY_SIMPLEX, 0.55, kInk, 1, cv::LINE_AA);
  cv::putText(img, spec.xlabel, {left + pw / 2 - 4 * static_cast<int>(spec.xlabel.size()), L::kHeight - 22},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, kInk, 1, cv::LINE_AA);
  cv::Mat ylabel(24, ph, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(ylabel, spec.ylabel, {std::max(0, ph / 2 - 4 * static_cast<int>(spec.ylabel.size())), 17},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, kInk, 1, cv::LINE_AA);
  cv::rotate(ylabel, ylabel, cv::ROTATE_90_COUNTERCLOCKWISE);
  ylabel.copyTo(img(cv::Rect(8, top, 24, ph)));
}

void Pad(double* lo, double* hi, bool log_axis) {
  if (log_axis) {
    if (*hi <= *lo * 1.0001) *lo /= 2, *hi *= 2;
    const double f = std::pow(*hi / *lo, 0.06);
    *lo /= f, *hi *= f;
  } else {
    if (*hi <= *lo) *lo -= 0.5, *hi += 0.5;
    const double d = 0.06 * (*hi - *lo);
    *lo -= d, *hi += d;
  }
}

}  // namespace

int PlotLayout::X(double x) const {
  const double f = logx ? std::log(x / xlo) / std::log(xhi / xlo) : (x - xlo) / (xhi - xlo);
  return kLeft + static_cast<int>(std::lround(f * kPlotWidth));
}

int PlotLayout::Y(double y) const {
  const double f = logy ? std::log(y / ylo) / std::log(yhi / ylo) : (y - ylo) / (yhi - ylo);
  return kTop + kPlotHeight - static_cast<int>(std::lround(f * kPlotHeight));
}

bool PlotLayout::Drawable(double x, double y) const {
  return std::isfinite(x) && std::isfinite(y) && (!logx || x > 0) && (!logy || y > 0);
}

PlotLayout LayoutFor(const PlotSpec& spec) {
  PlotLayout l;
  l.logx = spec.logx;
  l.logy = spec.logy;
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const Series& s : spec.series)
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      const double x = s.x[i], y = s.y[i];
      if (!l.Drawable(x, y)) continue;
      xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
    }
  for (const auto& [v, name] : spec.vlines)
    if (std::isfinite(v) && (!spec.logx || v > 0)) xlo = std::min(xlo, v), xhi = std::max(xhi, v);
  for (const auto& [v, name] : spec.hlines)
    if (std::isfinite(v) && (!spec.logy || v > 0)) ylo = std::min(ylo, v), yhi = std::max(yhi, v);
  if (!(xlo <= xhi) || !(ylo <= yhi)) {
    xlo = spec.logx ? 1 : 0, xhi = spec.logx ? 10 : 1, ylo = spec.logy ? 1 : 0, yhi = spec.logy ? 10 : 1;
  }
  Pad(&xlo, &xhi, spec.logx);
  Pad(&ylo, &yhi, spec.logy);
  l.xlo = xlo, l.xhi = xhi, l.ylo = ylo, l.yhi = yhi;
  return l;
}

cv::Mat RenderPlot(const PlotSpec& spec) {
  for (const Series& s : spec.series)
    if (s.x.size() != s.y.size()) {
      std::fprintf(stderr, "RenderPlot: series '%s' has %zu x but %zu y values\n", s.name.c_str(), s.x.size(),
                   s.y.size());
      std::abort();
    }
  cv::Mat img(PlotLayout::kHeight, PlotLayout::kWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  const PlotLayout layout = LayoutFor(spec);
  DrawGridAndFrame(img, layout);
  DrawReferenceLines(img, spec, layout);
  DrawFront(img, spec, layout);
  DrawSeriesAndLabels(img, spec, layout);
  DrawLegendAndTitles(img, spec);
  return img;
}

void WritePlot(const PlotSpec& spec, const std::string& path) {
  const std::vector<std::uint8_t> png = EncodePng(RenderPlot(spec), path);
  WriteFileAtomically(path, reinterpret_cast<const char*>(png.data()), png.size());
}

}  // namespace umbra::report
