#include "cli/report.h"

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <Eigen/Cholesky>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>
#include <tbb/global_control.h>
#include <yaml-cpp/yaml.h>

#include "cli/progress_printer.h"
#include "daemon/logging.h"
#include "daemon/outputs.h"
#include "io/model_images.h"
#include "cli/render_frame.h"
#include "estimator/conventions.h"
#include "estimator/metrics.h"
#include "estimator/regularizer.h"
#include "estimator/transport.h"
#include "io/atomic_file.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/model_file.h"
#include "io/recording.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::shared_ptr<spdlog::logger> Log() {
  auto logger = spdlog::get("cli");
  return logger ? logger : spdlog::default_logger();
}

double Seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const auto rank = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::clamp<std::size_t>(rank, 1, v.size()) - 1];
}

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double Mean(const std::vector<double>& v) {
  return v.empty() ? NAN : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

std::string Mib(double bytes) { return fmt::format("{:.1f} MiB", bytes / 1048576.0); }

// ----------------------------------------------------------------- plots (OpenCV)

struct Series {
  std::string name;
  std::vector<double> x, y;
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

void WritePlot(const PlotSpec& spec, const std::string& path) {
  const int width = 960, height = 640, left = 90, right = 230, top = 50, bottom = 70;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  auto take = [&](double x, double y) {
    if (!std::isfinite(x) || !std::isfinite(y) || (spec.logx && x <= 0) || (spec.logy && y <= 0)) return;
    xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
  };
  for (const Series& s : spec.series)
    for (std::size_t i = 0; i < s.x.size(); ++i) take(s.x[i], s.y[i]);
  for (const auto& [v, name] : spec.vlines)
    if (std::isfinite(v) && (!spec.logx || v > 0)) xlo = std::min(xlo, v), xhi = std::max(xhi, v);
  for (const auto& [v, name] : spec.hlines)
    if (std::isfinite(v) && (!spec.logy || v > 0)) ylo = std::min(ylo, v), yhi = std::max(yhi, v);
  if (!(xlo <= xhi) || !(ylo <= yhi)) {
    xlo = spec.logx ? 1 : 0, xhi = spec.logx ? 10 : 1, ylo = spec.logy ? 1 : 0, yhi = spec.logy ? 10 : 1;
  }
  auto pad = [](double* lo, double* hi, bool log_axis) {
    if (log_axis) {
      if (*hi <= *lo * 1.0001) *lo /= 2, *hi *= 2;
      const double f = std::pow(*hi / *lo, 0.06);
      *lo /= f, *hi *= f;
    } else {
      if (*hi <= *lo) *lo -= 0.5, *hi += 0.5;
      const double d = 0.06 * (*hi - *lo);
      *lo -= d, *hi += d;
    }
  };
  pad(&xlo, &xhi, spec.logx);
  pad(&ylo, &yhi, spec.logy);
  const int pw = width - left - right, ph = height - top - bottom;
  auto X = [&](double x) {
    const double f = spec.logx ? std::log(x / xlo) / std::log(xhi / xlo) : (x - xlo) / (xhi - xlo);
    return left + static_cast<int>(std::lround(f * pw));
  };
  auto Y = [&](double y) {
    const double f = spec.logy ? std::log(y / ylo) / std::log(yhi / ylo) : (y - ylo) / (yhi - ylo);
    return top + ph - static_cast<int>(std::lround(f * ph));
  };
  auto ok = [&](double x, double y) {
    return std::isfinite(x) && std::isfinite(y) && (!spec.logx || x > 0) && (!spec.logy || y > 0);
  };
  const cv::Scalar grid(225, 225, 225), ink(40, 40, 40);
  for (double t : Ticks(xlo, xhi, spec.logx)) {
    cv::line(img, {X(t), top}, {X(t), top + ph}, grid, 1);
    const std::string s = TickLabel(t);
    cv::putText(img, s, {X(t) - 4 * static_cast<int>(s.size()), top + ph + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1,
                cv::LINE_AA);
  }
  for (double t : Ticks(ylo, yhi, spec.logy)) {
    cv::line(img, {left, Y(t)}, {left + pw, Y(t)}, grid, 1);
    const std::string s = TickLabel(t);
    cv::putText(img, s, {left - 8 - 8 * static_cast<int>(s.size()), Y(t) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, {left, top}, {left + pw, top + ph}, ink, 1);
  for (const auto& [v, name] : spec.vlines) {
    if (!(std::isfinite(v) && (!spec.logx || v > 0))) continue;
    for (int y = top; y < top + ph; y += 8) cv::line(img, {X(v), y}, {X(v), std::min(y + 4, top + ph)}, {0, 0, 160}, 1);
    cv::putText(img, name, {X(v) + 4, top + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 160}, 1, cv::LINE_AA);
  }
  for (const auto& [v, name] : spec.hlines) {
    if (!(std::isfinite(v) && (!spec.logy || v > 0))) continue;
    for (int x = left; x < left + pw; x += 8) cv::line(img, {x, Y(v)}, {std::min(x + 4, left + pw), Y(v)}, {0, 0, 160}, 1);
    cv::putText(img, name, {left + 6, Y(v) - 5}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 160}, 1, cv::LINE_AA);
  }
  // The Pareto front: a step line through the non-dominated points, ringed.
  if (!spec.front_line.empty()) {
    std::vector<std::pair<double, double>> f = spec.front_line;
    std::sort(f.begin(), f.end());
    for (std::size_t i = 0; i + 1 < f.size(); ++i) {
      if (!ok(f[i].first, f[i].second) || !ok(f[i + 1].first, f[i + 1].second)) continue;
      const cv::Point a{X(f[i].first), Y(f[i].second)}, b{X(f[i + 1].first), Y(f[i].second)},
          c{X(f[i + 1].first), Y(f[i + 1].second)};
      cv::line(img, a, b, {0, 0, 0}, 1, cv::LINE_AA);
      cv::line(img, b, c, {0, 0, 0}, 1, cv::LINE_AA);
    }
  }
  for (const auto& [x, y] : spec.front)
    if (ok(x, y)) cv::circle(img, {X(x), Y(y)}, 10, {0, 0, 0}, 1, cv::LINE_AA);
  for (const Series& s : spec.series) {
    const cv::Scalar color = kPalette[s.color % 10];
    if (s.line)
      for (std::size_t i = 0; i + 1 < s.x.size(); ++i)
        if (ok(s.x[i], s.y[i]) && ok(s.x[i + 1], s.y[i + 1]))
          cv::line(img, {X(s.x[i]), Y(s.y[i])}, {X(s.x[i + 1]), Y(s.y[i + 1])}, color, 2, cv::LINE_AA);
    for (std::size_t i = 0; i < s.x.size(); ++i)
      if (ok(s.x[i], s.y[i])) DrawMarker(img, {X(s.x[i]), Y(s.y[i])}, s.marker, color);
  }
  for (const auto& [p, text] : spec.labels)
    if (ok(p.first, p.second)) {
      int baseline = 0;
      const int tw = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, 0.36, 1, &baseline).width;
      const int x = X(p.first) + 7 + tw > left + pw ? X(p.first) - 7 - tw : X(p.first) + 7;  // stay inside the plot
      cv::putText(img, text, {x, Y(p.second) - 7}, cv::FONT_HERSHEY_SIMPLEX, 0.36, ink, 1, cv::LINE_AA);
    }
  // Legend, right of the plot.
  int ly = top + 10;
  for (const Series& s : spec.series) {
    const cv::Scalar color = kPalette[s.color % 10];
    if (s.line) cv::line(img, {left + pw + 14, ly}, {left + pw + 40, ly}, color, 2, cv::LINE_AA);
    DrawMarker(img, {left + pw + 27, ly}, s.marker, color);
    cv::putText(img, s.name, {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1, cv::LINE_AA);
    ly += 20;
  }
  if (!spec.front.empty()) {
    cv::circle(img, {left + pw + 27, ly}, 9, {0, 0, 0}, 1, cv::LINE_AA);
    cv::putText(img, "Pareto front (1%)", {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1,
                cv::LINE_AA);
    ly += 20;
    cv::line(img, {left + pw + 14, ly}, {left + pw + 40, ly}, {0, 0, 0}, 1, cv::LINE_AA);
    cv::putText(img, "strict front", {left + pw + 48, ly + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.42, ink, 1, cv::LINE_AA);
  }
  cv::putText(img, spec.title, {left, top - 18}, cv::FONT_HERSHEY_SIMPLEX, 0.55, ink, 1, cv::LINE_AA);
  cv::putText(img, spec.xlabel, {left + pw / 2 - 4 * static_cast<int>(spec.xlabel.size()), height - 22},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, ink, 1, cv::LINE_AA);
  cv::Mat ylabel(24, ph, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(ylabel, spec.ylabel, {std::max(0, ph / 2 - 4 * static_cast<int>(spec.ylabel.size())), 17},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, ink, 1, cv::LINE_AA);
  cv::rotate(ylabel, ylabel, cv::ROTATE_90_COUNTERCLOCKWISE);
  ylabel.copyTo(img(cv::Rect(8, top, 24, ph)));
  std::vector<unsigned char> png;
  if (!cv::imencode(".png", img, png)) throw std::runtime_error("'" + path + "': cannot encode the plot");
  WriteFileAtomically(path, reinterpret_cast<const char*>(png.data()), png.size());
}

}  // namespace

// ----------------------------------------------------------------- the spec

std::vector<SolverOptions> ReportSpec::SolverSettings() const {
  std::vector<SolverOptions> out;
  for (const ReportSolverEntry& e : solvers) {
    SolverOptions o;
    o.kind = e.kind;
    o.warm_start = e.warm_start;
    if (e.kind == SolverKind::kLowRank) {
      for (int k : e.ranks) {
        o.rank = k;
        out.push_back(o);
      }
    } else if (e.kind == SolverKind::kConjugateGradient || e.kind == SolverKind::kGradientDescent) {
      for (int it : e.iterations) {
        o.max_iterations = it;
        out.push_back(o);
      }
    } else {
      out.push_back(o);
    }
  }
  return out;
}

ReportSpec LoadReportSpec(const std::string& path) {
  const YamlDocument doc = LoadYamlDocument(path, "report spec");
  if (doc.empty()) throw ConfigError(path, 1, "", "empty report spec: it needs recording, scene, model_cache, solvers");
  ReportSpec spec;
  spec.file = path;
  const YamlMap top(doc.Root(), {"recording", "scene", "model_cache", "hdri", "reference_frame", "sensor", "solvers",
                                 "timing", "batch_sizes", "lambda_sweep", "absolute", "snr_sweep", "resolution_sweep",
                                 "samples_sweep", "peer"});
  const fs::path dir = fs::path(path).parent_path();
  auto resolve = [&](const std::string& p) {
    return fs::path(p).is_absolute() ? p : (dir / p).lexically_normal().string();
  };
  spec.recording = resolve(top.Require("recording").String());
  spec.scene = resolve(top.Require("scene").String());
  spec.model_cache = resolve(top.Require("model_cache").String());
  if (const auto e = top.Get("hdri")) spec.hdri = resolve(e->String());
  if (const auto e = top.Get("reference_frame")) spec.reference_frame = e->Int(0, 1000000);
  auto noise = [](const YamlValue& v, NoiseLevel* level, std::uint64_t* seed) {
    const YamlMap m(v, seed ? std::vector<std::string>{"photons_per_unit", "read_noise", "seed"}
                            : std::vector<std::string>{"photons_per_unit", "read_noise"});
    if (const auto e = m.Get("photons_per_unit")) {
      level->photons_per_unit = e->Number();
      if (level->photons_per_unit < 0) e->Fail("must be >= 0 (0 = no shot noise)");
    }
    if (const auto e = m.Get("read_noise")) {
      level->read_noise = e->Number();
      if (level->read_noise < 0) e->Fail("must be >= 0");
    }
    if (seed)
      if (const auto e = m.Get("seed")) *seed = static_cast<std::uint64_t>(e->Integer(0, LLONG_MAX));
  };
  if (const auto e = top.Get("sensor")) noise(*e, &spec.sensor, &spec.sensor_seed);
  const YamlValue solvers = top.Require("solvers");
  std::vector<std::string> kinds;
  for (SolverKind k : {SolverKind::kCholesky, SolverKind::kCholeskyNoCheck, SolverKind::kCholeskyDouble,
                       SolverKind::kCholeskyFloat, SolverKind::kDenseOperator, SolverKind::kDenseFloat,
                       SolverKind::kLowRank, SolverKind::kConjugateGradient,
                       SolverKind::kGradientDescent, SolverKind::kRefactor})
    kinds.push_back(SolverKindName(k));
  for (const YamlValue& item : solvers.Elements()) {
    const YamlMap m(item, {"kind", "ranks", "iterations", "warm_start"});
    ReportSolverEntry entry;
    ParseSolverKind(m.Require("kind").Enum(kinds), &entry.kind);
    auto positive_ints = [](const YamlValue& v) {
      std::vector<int> out;
      for (const YamlValue& x : v.Elements()) out.push_back(x.Int(1, 1 << 20));
      if (out.empty()) v.Fail("expected a non-empty list of positive integers");
      return out;
    };
    const bool needs_ranks = entry.kind == SolverKind::kLowRank;
    const bool needs_caps = entry.kind == SolverKind::kConjugateGradient || entry.kind == SolverKind::kGradientDescent;
    if (const auto e = m.Get("ranks")) {
      if (!needs_ranks) e->FailAtKey("only the lowrank solver takes ranks");
      entry.ranks = positive_ints(*e);
    } else if (needs_ranks) {
      m.Fail("ranks", "required key is missing (the lowrank solver needs a list of ranks)");
    }
    if (const auto e = m.Get("iterations")) {
      if (!needs_caps) e->FailAtKey("only the cg and gd solvers take iterations");
      entry.iterations = positive_ints(*e);
    } else if (needs_caps) {
      m.Fail("iterations", "required key is missing (cg and gd need a list of iteration caps)");
    }
    if (const auto e = m.Get("warm_start")) {
      if (entry.kind != SolverKind::kConjugateGradient) e->FailAtKey("only the cg solver takes warm_start");
      entry.warm_start = e->Boolean();
    }
    spec.solvers.push_back(std::move(entry));
  }
  if (spec.solvers.empty()) solvers.Fail("expected a non-empty list of solvers");
  if (const auto e = top.Get("timing")) {
    const YamlMap m(*e, {"min_samples", "seconds_per_solver"});
    if (const auto v = m.Get("min_samples")) spec.min_samples = v->Int(1, 100000);
    if (const auto v = m.Get("seconds_per_solver")) {
      spec.seconds_per_solver = v->Number();
      if (!(spec.seconds_per_solver > 0)) v->Fail("must be > 0");
    }
  }
  if (const auto e = top.Get("batch_sizes")) {
    spec.batch_sizes.clear();
    for (const YamlValue& v : e->Elements()) spec.batch_sizes.push_back(v.Int(1, 4096));
  }
  if (const auto e = top.Get("lambda_sweep")) {
    const YamlMap m(*e, {"lambda_s", "lambda_r", "compare_solvers"});
    m.RequireKeys({"lambda_s", "lambda_r"});
    auto list = [](const YamlValue& v, bool positive) {
      std::vector<double> out = v.Numbers();
      if (out.empty()) v.Fail("expected a non-empty list of numbers");
      for (double x : out)
        if (positive ? !(x > 0) : !(x >= 0)) v.Fail(positive ? "every value must be > 0" : "every value must be >= 0");
      return out;
    };
    spec.lambda_s = list(m.Require("lambda_s"), false);
    spec.lambda_r = list(m.Require("lambda_r"), true);
    if (const auto v = m.Get("compare_solvers")) spec.lambda_compare_solvers = v->Boolean();
  }
  if (const auto e = top.Get("absolute")) {
    const YamlMap m(*e, {"max_iterations", "tolerance"});
    if (const auto v = m.Get("max_iterations")) spec.absolute_max_iterations = v->Int(1, 1000000);
    if (const auto v = m.Get("tolerance")) {
      spec.absolute_tolerance = v->Number();
      if (!(spec.absolute_tolerance >= 1e-12 && spec.absolute_tolerance < 1)) v->Fail("must be in [1e-12, 1)");
    }
  }
  if (const auto e = top.Get("snr_sweep"))
    for (const YamlValue& v : e->Elements()) {
      NoiseLevel level;
      noise(v, &level, nullptr);
      spec.snr_sweep.push_back(level);
    }
  for (const char* key : {"resolution_sweep", "samples_sweep"})
    if (const auto e = top.Get(key)) {
      auto& out = std::string(key) == "resolution_sweep" ? spec.resolution_sweep : spec.samples_sweep;
      for (const YamlValue& v : e->Elements()) {
        out.push_back(resolve(v.String()));
        if (!fs::exists(out.back())) v.Fail("no such scene file '" + out.back() + "'");
      }
    }
  if (const auto e = top.Get("peer")) {
    const YamlMap m(*e, {"python", "script", "lstsq_frames", "repeats", "reference_ms"});
    spec.python = m.Has("python") ? m.Require("python").String() : "/usr/bin/python3";
    spec.peer_script = resolve(m.Require("script").String());
    if (!fs::exists(spec.peer_script)) m.Fail("script", "no such file '" + spec.peer_script + "'");
    if (const auto v = m.Get("lstsq_frames")) spec.peer_lstsq_frames = v->Int(0, 1000);
    if (const auto v = m.Get("repeats")) spec.peer_repeats = v->Int(1, 1000);
    if (const auto v = m.Get("reference_ms")) {
      spec.peer_reference_ms = v->Number();
      if (!(spec.peer_reference_ms > 0)) v->Fail("must be > 0 (milliseconds per frame)");
    }
  }
  if (!fs::exists(spec.scene)) top.Fail("scene", "no such scene file '" + spec.scene + "'");
  if (!spec.hdri.empty() && !fs::exists(spec.hdri))
    top.Fail("hdri", "no such file '" + spec.hdri + "' (run scripts/setup.sh to convert the HDRIs)");
  return spec;
}

namespace {

// ----------------------------------------------------------------- test data

// The recording as loaded once: native frames and their ground truth.
struct Recording {
  std::string path;
  std::vector<cv::Mat> frames;      // as decoded (linear float for EXR recordings)
  bool linear = false;              // frames are linear float (noise is applied by the report)
  std::vector<EnvImage> truth;      // true differential maps (HDRI radiance)
  std::vector<bool> has_occluder;
  std::vector<Eigen::Vector3d> occluder_direction;  // world, unit
  double exposure = 1;              // radiance -> image value
  double rotation_deg = 0;
  std::string env;                  // generator.env as recorded
  std::string generator_command;
};

Recording LoadRecording(const ReportSpec& spec) {
  const fs::path yaml = fs::path(spec.recording) / "recording.yaml";
  if (!fs::exists(yaml))
    throw std::runtime_error(fmt::format("{}: recording: '{}' has no recording.yaml; render the test set with "
                                         "`bash scripts/make_report_frames.sh`",
                                         spec.file, spec.recording));
  RecordingReader reader = RecordingReader::Open(spec.recording);
  const RecordingInfo& info = reader.info();
  if (info.ground_truth.diff_pattern.empty())
    throw std::runtime_error(fmt::format("{}: ground_truth.diff_pattern is missing: the report needs the true "
                                         "differential maps (a distant_occluder sequence)",
                                         yaml.string()));
  Recording rec;
  rec.path = spec.recording;
  if (!info.generator_yaml.empty()) {
    const YAML::Node g = YAML::Load(info.generator_yaml);
    if (!g["exposure"])
      throw std::runtime_error(yaml.string() + ": generator.exposure is missing: the truth's scale is unknown");
    rec.exposure = g["exposure"].as<double>();
    if (g["rotation_deg"]) rec.rotation_deg = g["rotation_deg"].as<double>();
    if (g["env"]) rec.env = g["env"].as<std::string>();
    if (g["command"]) rec.generator_command = g["command"].as<std::string>();
  }
  Frame frame;
  while (reader.Next(&frame)) {
    rec.linear = frame.is_linear_float;
    rec.frames.push_back(frame.image.clone());
    const int i = frame.index;
    rec.truth.push_back(ReadExr((fs::path(info.directory) / FormatFramePattern(info.ground_truth.diff_pattern, i)).string()));
    bool has = false;
    Eigen::Vector3d dir = Eigen::Vector3d::UnitX();
    if (!info.ground_truth.per_frame.empty()) {
      const fs::path p = fs::path(info.directory) / FormatFramePattern(info.ground_truth.per_frame, i);
      const YAML::Node n = YAML::LoadFile(p.string());
      const YAML::Node o = n["occluder"];
      if (o && !o.IsNull()) {
        const double az = o["azimuth_deg"].as<double>();
        const double el = o["elevation_centre_deg"] ? o["elevation_centre_deg"].as<double>()
                                                    : o["elevation_deg"].as<double>();
        dir = AnglesToDirection((90 - el) * kPi / 180, az * kPi / 180);
        has = true;
      }
    }
    rec.has_occluder.push_back(has);
    rec.occluder_direction.push_back(dir);
  }
  if (spec.reference_frame >= static_cast<int>(rec.frames.size()))
    throw std::runtime_error(fmt::format("{}: reference_frame: {} but the recording has {} frames", spec.file,
                                         spec.reference_frame, rec.frames.size()));
  if (rec.frames.size() < 2) throw std::runtime_error(yaml.string() + ": the report needs at least 2 frames");
  return rec;
}

// A truth map (RGB or Y, at the recording's env resolution) as the model's
// luminance on its grid: exact solid-angle averages over nested texels.
// ResampleEquirect is not used: it clamps negatives, and differential maps are negative.
Eigen::VectorXd TruthOnGrid(const EnvImage& truth, const EnvGrid& grid, const std::string& what) {
  if (truth.height % grid.height != 0 || truth.width % grid.width != 0 ||
      truth.height / grid.height != truth.width / grid.width)
    throw std::runtime_error(fmt::format(
        "{}: the model's env is {}x{} but the truth maps are {}x{}: a sweep model's env must divide the truth's "
        "(render the frames with a finer scene for finer models)",
        what, grid.height, grid.width, truth.height, truth.width));
  const int f = truth.height / grid.height;
  const EnvGrid fine{truth.height, truth.width};
  Eigen::VectorXd out(grid.size());
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      double sum = 0, weight = 0;
      for (int a = 0; a < f; ++a)
        for (int b = 0; b < f; ++b) {
          const int rr = r * f + a, cc = c * f + b;
          double v = 0;
          if (truth.channels == 3)
            v = Luminance<double>(truth.at(rr, cc, 0), truth.at(rr, cc, 1), truth.at(rr, cc, 2));
          else
            v = truth.at(rr, cc, 0);
          sum += v * fine.SolidAngle(rr);
          weight += fine.SolidAngle(rr);
        }
      out[grid.Index(r, c)] = sum / weight;
    }
  return out;
}

// Frames prepared for one model at one noise level.
struct TestSet {
  Eigen::MatrixXf y;      // [M x frames] all frames (kept pixels)
  Eigen::MatrixXf dy;     // [M x F] every frame but the reference, minus the reference
  Eigen::MatrixXd truth;  // [N x F] true differential, image units (exposure applied)
  std::vector<int> frame_index;
  std::vector<bool> has_occluder;
  std::vector<Eigen::Vector3d> direction;
  std::vector<std::uint8_t> mask;  // full grid, 1 = kept
  int invalid_pixels = 0;         // kept pixels invalid in some frame (their dy is zeroed)
};

TestSet MakeTestSet(const Model& model, const Recording& rec, const ReportSpec& spec, const NoiseLevel& noise,
                    std::uint64_t seed, const std::string& scene_path) {
  const Transport& t = model.transport;
  if (!model.input.mono)
    throw std::runtime_error(scene_path + ": the report measures one-channel (input.mono: true) models");
  TestSet set;
  const int frames = static_cast<int>(rec.frames.size());
  set.y.resize(model.kept_pixels(), frames);
  std::vector<std::uint8_t> valid_all(model.kept_pixels(), 1);
  Scene scene;
  scene.camera = model.camera;
  for (int i = 0; i < frames; ++i) {
    cv::Mat image = rec.frames[i];
    const bool add_noise = rec.linear && (noise.photons_per_unit > 0 || noise.read_noise > 0);
    if (add_noise) {
      // The sensor model of `umbra render` (estimator/sensor.h) on the
      // noise-free linear render: exposure already applied, no clipping
      // beyond the renderer's, linear float out.
      const int w = image.cols, h = image.rows, c = image.channels();
      CameraModel camera = model.camera.Rescaled(w, h);
      SensorOptions sensor;
      sensor.exposure = 1;
      sensor.photons_per_unit = noise.photons_per_unit;
      sensor.read_noise = noise.read_noise;
      sensor.saturation = 1e30;
      sensor.bits = 0;
      sensor.seed = seed + static_cast<std::uint64_t>(i);
      cv::Mat contiguous = image.isContinuous() ? image : image.clone();
      using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
      const Eigen::Map<const RowMajor> in(contiguous.ptr<float>(), static_cast<Eigen::Index>(w) * h, c);
      const RowMajor noisy = ApplySensor(Eigen::MatrixXf(in), w, h, camera, sensor);
      image = cv::Mat(h, w, CV_32FC(c));
      Eigen::Map<RowMajor>(image.ptr<float>(), static_cast<Eigen::Index>(w) * h, c) = noisy;
    }
    const ModelFrame mf = PrepareModelFrame(image, rec.linear, model.camera, model.input, t.image_width,
                                            t.image_height, rec.path + " frame " + std::to_string(i));
    std::vector<std::uint8_t> valid;
    const Eigen::MatrixXf y = GatherKeptPixels(t, mf, &valid);
    if (y.cols() != 1) throw std::runtime_error(rec.path + ": frames must be one-channel for a mono model");
    set.y.col(i) = y.col(0);
    for (std::size_t k = 0; k < valid.size(); ++k) valid_all[k] = valid_all[k] && valid[k];
  }
  for (std::uint8_t v : valid_all) set.invalid_pixels += v == 0;
  const int ref = spec.reference_frame;
  const int f = frames - 1;
  set.dy.resize(model.kept_pixels(), f);
  set.truth.resize(model.kept_texels(), f);
  set.mask.assign(t.grid.size(), 0);
  for (int texel : t.kept_texels) set.mask[texel] = 1;
  for (int i = 0, j = 0; i < frames; ++i) {
    if (i == ref) continue;
    set.dy.col(j) = set.y.col(i) - set.y.col(ref);
    for (int k = 0; k < model.kept_pixels(); ++k)
      if (!valid_all[k]) set.dy(k, j) = 0;
    const Eigen::VectorXd truth_full = TruthOnGrid(rec.truth[i], t.grid, scene_path) -
                                       TruthOnGrid(rec.truth[ref], t.grid, scene_path);
    for (int k = 0; k < model.kept_texels(); ++k)
      set.truth(k, j) = truth_full[t.kept_texels[k]] * rec.exposure;
    set.frame_index.push_back(i);
    set.has_occluder.push_back(rec.has_occluder[i]);
    set.direction.push_back(rec.occluder_direction[i]);
    ++j;
  }
  return set;
}

// ----------------------------------------------------------------- metrics

Eigen::VectorXd Full(const Transport& t, const Eigen::Ref<const Eigen::VectorXd>& kept) {
  Eigen::VectorXd full = Eigen::VectorXd::Zero(t.grid.size());
  for (std::size_t k = 0; k < t.kept_texels.size(); ++k) full[t.kept_texels[k]] = kept[static_cast<Eigen::Index>(k)];
  return full;
}

// Gaussian smoothing (sigma 1 texel, 5x5 support, wrapping in azimuth,
// weights renormalised over kept texels), for finding lobes rather than
// single noisy texels.
Eigen::VectorXd Smoothed(const EnvGrid& g, const Eigen::VectorXd& full, const std::vector<std::uint8_t>& mask) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(g.size());
  for (int r = 0; r < g.height; ++r)
    for (int c = 0; c < g.width; ++c) {
      if (!mask[g.Index(r, c)]) continue;
      double sum = 0, weight = 0;
      for (int a = -2; a <= 2; ++a)
        for (int b = -2; b <= 2; ++b) {
          const int rr = r + a;
          if (rr < 0 || rr >= g.height) continue;
          const int cc = ((c + b) % g.width + g.width) % g.width;
          if (!mask[g.Index(rr, cc)]) continue;
          const double w = std::exp(-(a * a + b * b) / 2.0);
          sum += w * full[g.Index(rr, cc)];
          weight += w;
        }
      out[g.Index(r, c)] = sum / weight;
    }
  return out;
}

struct MapErrors {
  double rmse = 0, rel_rmse = 0, ssim = 0, loc_median_deg = NAN, loc_max_deg = NAN;
  // The least-squares scale of dx onto the truth (pooled over frames) and
  // the relative RMSE after it: how much of the error is amplitude alone.
  double scale = NAN, rel_rmse_scaled = NAN;
};

// Errors of dx [N x F] against the test set's truth, averaged over frames.
MapErrors Errors(const Model& model, const TestSet& set, const Eigen::MatrixXd& dx) {
  const Transport& t = model.transport;
  std::vector<double> rmse, ssim, loc;
  double se = 0, st = 0;
  for (Eigen::Index j = 0; j < dx.cols(); ++j) {
    const Eigen::VectorXd e = Full(t, dx.col(j)), tr = Full(t, set.truth.col(j));
    rmse.push_back(MaskedRmse(e, tr, set.mask));
    ssim.push_back(MaskedSsim(t.grid, e, tr, set.mask));
    se += (dx.col(j) - set.truth.col(j)).squaredNorm();
    st += set.truth.col(j).squaredNorm();
    if (set.has_occluder[j]) {
      const Eigen::VectorXd s = Smoothed(t.grid, e, set.mask);
      int best = -1;
      for (int texel : t.kept_texels)
        if (best < 0 || s[texel] < s[best]) best = texel;
      loc.push_back(AngleBetweenDeg(t.grid.CenterDirection(best / t.grid.width, best % t.grid.width), set.direction[j]));
    }
  }
  MapErrors out;
  out.rmse = Mean(rmse);
  out.rel_rmse = st > 0 ? std::sqrt(se / st) : NAN;
  const double dot = (dx.array() * set.truth.array()).sum(), dd = dx.squaredNorm();
  if (dd > 0 && st > 0) {
    out.scale = dot / dd;
    out.rel_rmse_scaled = (out.scale * dx - set.truth).norm() / std::sqrt(st);
  }
  out.ssim = Mean(ssim);
  if (!loc.empty()) {
    out.loc_median_deg = Median(loc);
    out.loc_max_deg = *std::max_element(loc.begin(), loc.end());
  }
  return out;
}

double RelDiff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).norm() / std::max(b.norm(), 1e-300);
}

// ----------------------------------------------------------------- solver runs

struct SolverRun {
  SolverOptions options;
  std::string label;
  MapErrors errors;
  double dev_exact = NAN;  // ||dx - dx_exact|| / ||dx_exact||, pooled over frames
  double t_median_ms = NAN, t_p99_ms = NAN;
  int samples = 0;
  SolverCost cost;
  double floor_ms = NAN;   // bytes_per_frame / bandwidth
  double bandwidth_fraction = NAN, gemm_fraction = NAN;
  bool pareto = false;
  std::string dominated_by;  // a faster run with any lower RMSE (empty = none)
  Eigen::MatrixXd dx;
};

SolverRun RunSolver(SolverFactory* factory, const SolverOptions& options, const Model& model, const TestSet& set,
                    int min_samples, double seconds_budget) {
  SolverRun run;
  run.options = options;
  run.label = options.Label();
  std::unique_ptr<DifferentialSolver> solver = factory->Make(options);
  run.cost = solver->cost();
  const auto f = static_cast<int>(set.dy.cols());
  run.dx.resize(model.kept_texels(), f);
  std::vector<double> first_pass;
  Eigen::MatrixXd dx;
  solver->Reset();
  for (int j = 0; j < f; ++j) {
    const auto a = Clock::now();
    const SolveStatus status = solver->Solve(set.dy.col(j), &dx);
    first_pass.push_back(Seconds(a, Clock::now()));
    if (!status.ok())
      throw std::runtime_error(fmt::format("solver {} failed on frame {}: {}", run.label, set.frame_index[j],
                                           status.message));
    run.dx.col(j) = dx.col(0);
  }
  // Timing passes over the frames in order (Reset first, so a warm start
  // follows the sequence as in the first pass), until min_samples and no
  // more than the budget; a solver whose first pass exceeded the budget is
  // timed on that pass.
  std::vector<double> samples;
  const double first_total = std::accumulate(first_pass.begin(), first_pass.end(), 0.0);
  if (first_total >= seconds_budget) {
    samples = first_pass;
  } else {
    const auto start = Clock::now();
    while (static_cast<int>(samples.size()) < min_samples || Seconds(start, Clock::now()) < 0.25 * seconds_budget) {
      solver->Reset();
      for (int j = 0; j < f; ++j) {
        const auto a = Clock::now();
        solver->Solve(set.dy.col(j), &dx);
        samples.push_back(Seconds(a, Clock::now()));
      }
      if (Seconds(start, Clock::now()) > seconds_budget) break;
    }
  }
  run.samples = static_cast<int>(samples.size());
  run.t_median_ms = 1e3 * Median(samples);
  run.t_p99_ms = 1e3 * Percentile(samples, 0.99);
  run.errors = Errors(model, set, run.dx);
  return run;
}

// Non-dominated runs: nothing is both faster and more accurate, where
// "more accurate" means an RMSE lower by more than kParetoTolerance
// (relative). 1%: eight frames cannot resolve smaller differences (and the
// issue's own yardstick for "as accurate" is 1%). `dominated_by` names the
// fastest run that dominates at any margin (the strict reading).
constexpr double kParetoTolerance = 0.01;

void MarkPareto(std::vector<SolverRun>* runs) {
  for (SolverRun& a : *runs) {
    a.pareto = true;
    a.dominated_by.clear();
    for (const SolverRun& b : *runs) {
      if (&a == &b || !(b.t_median_ms < a.t_median_ms)) continue;
      if (b.errors.rmse < a.errors.rmse * (1 - kParetoTolerance)) a.pareto = false;
      if (b.errors.rmse < a.errors.rmse && a.dominated_by.empty()) a.dominated_by = b.label;
    }
  }
}

// ----------------------------------------------------------------- machine limits

struct MachineLimits {
  double read_bandwidth = 0;  // bytes/s, a streaming read (sum) over 256 MiB
  double gemv_bandwidth = 0;  // bytes/s of A^T y on the main model's A
  double bandwidth = 0;       // the larger: the floor's divisor
  double gemm_flops = 0;      // float GEMM 2048^3, flop/s
  std::string cpu;
};

std::string CpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  return "unknown";
}

MachineLimits MeasureMachine(const Model& model) {
  MachineLimits m;
  m.cpu = CpuModel();
  {
    // A read-only stream (what a matrix-vector product does with its
    // matrix): 128 independent float accumulators, so that the adds never
    // wait on each other and only memory limits the rate.
    constexpr int kLanes = 128;
    Eigen::VectorXf buffer = Eigen::VectorXf::Constant(64 << 20, 1.0f);  // 256 MiB, pages touched
    const Eigen::Map<const Eigen::MatrixXf> blocks(buffer.data(), kLanes, buffer.size() / kLanes);
    double best = INFINITY, sink = 0;
    for (int r = 0; r < 6; ++r) {
      const auto a = Clock::now();
      Eigen::Matrix<float, kLanes, 1> acc = Eigen::Matrix<float, kLanes, 1>::Zero();
      for (Eigen::Index j = 0; j < blocks.cols(); ++j) acc += blocks.col(j);
      best = std::min(best, Seconds(a, Clock::now()));
      sink += acc.sum();
    }
    m.read_bandwidth = static_cast<double>(buffer.size()) * sizeof(float) / best;
    if (sink == 42) Log()->debug("sink");
  }
  {
    const Eigen::MatrixXf& A = model.transport.A[0];
    const Eigen::VectorXf y = Eigen::VectorXf::Ones(A.rows());
    Eigen::VectorXf z(A.cols());
    double best = INFINITY;
    for (int r = 0; r < 20; ++r) {
      const auto a = Clock::now();
      z.noalias() = A.transpose() * y;
      best = std::min(best, Seconds(a, Clock::now()));
    }
    m.gemv_bandwidth = static_cast<double>(A.size()) * sizeof(float) / best;
  }
  m.bandwidth = std::max(m.read_bandwidth, m.gemv_bandwidth);
  {
    const int n = 2048;
    const Eigen::MatrixXf a = Eigen::MatrixXf::Random(n, n), b = Eigen::MatrixXf::Random(n, n);
    Eigen::MatrixXf c(n, n);
    double best = INFINITY;
    for (int r = 0; r < 3; ++r) {
      const auto t0 = Clock::now();
      c.noalias() = a * b;
      best = std::min(best, Seconds(t0, Clock::now()));
    }
    m.gemm_flops = 2.0 * n * n * n / best;
  }
  return m;
}

// ----------------------------------------------------------------- models

std::string CachePathFor(const ReportSpec& spec, const std::string& scene) {
  const fs::path p(scene);
  return (fs::path(spec.model_cache) / (p.parent_path().filename().string() + "_" + p.stem().string() + ".model"))
      .string();
}

struct LoadedModel {
  std::string scene_path;
  Scene scene;
  Model model;
  double build_seconds = 0;  // 0 = loaded from the cache
};

LoadedModel GetModel(const ReportSpec& spec, const std::string& scene_path, bool quiet) {
  LoadedModel out;
  out.scene_path = scene_path;
  out.scene = LoadScene(scene_path);
  const std::string cache = CachePathFor(spec, scene_path);
  std::string reason;
  if (ModelIsUpToDate(cache, out.scene.hash, &reason)) {
    out.model = LoadModel(cache);
    return out;
  }
  Log()->info("building the model of '{}' into '{}' ({})", scene_path, cache, reason);
  fs::create_directories(spec.model_cache);
  const auto a = Clock::now();
  Transport transport = BuildTransport(out.scene, MakeProgressPrinter("transport", "px", quiet));
  out.model = BuildModel(std::move(transport), out.scene);
  SaveModel(out.model, cache);
  out.build_seconds = Seconds(a, Clock::now());
  return out;
}

// ----------------------------------------------------------------- output

struct Csv {
  std::ostringstream out;
  Csv() { out << "section,name,param,metric,value\n"; }
  void Add(const std::string& section, const std::string& name, const std::string& param, const std::string& metric,
           double value) {
    out << section << ',' << name << ',' << param << ',' << metric << ',' << fmt::format("{:.8g}", value) << '\n';
  }
};

void WriteText(const std::string& path, const std::string& text) { WriteFileAtomically(path, text.data(), text.size()); }

template <typename T>
void WriteRaw(const fs::path& path, const T* data, std::size_t count) {
  WriteFileAtomically(path.string(), reinterpret_cast<const char*>(data), count * sizeof(T));
}

std::string Ms(double ms) {
  if (!std::isfinite(ms)) return "-";
  if (ms < 0.1) return fmt::format("{:.3f}", ms);
  if (ms < 10) return fmt::format("{:.2f}", ms);
  return fmt::format("{:.1f}", ms);
}

std::string Num(double v, int digits = 3) {
  if (!std::isfinite(v)) return "-";
  return fmt::format("{:.{}g}", v, digits);
}

std::string PassFail(bool pass) { return pass ? "**met**" : "**NOT met**"; }

// Least-squares slope of log y against log x.
double LogSlope(const std::vector<double>& x, const std::vector<double>& y) {
  const std::size_t n = x.size();
  if (n < 2) return NAN;
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double lx = std::log(x[i]), ly = std::log(y[i]);
    sx += lx, sy += ly, sxx += lx * lx, sxy += lx * ly;
  }
  const double d = n * sxx - sx * sx;
  return d != 0 ? (n * sxy - sx * sy) / d : NAN;
}


}  // namespace

namespace {

// Everything RunReport measured, for the CSV, the plots and summary.md.
struct Report {
  ReportSpec spec;
  std::string out_dir;
  MachineLimits machine;
  const LoadedModel* main = nullptr;
  TestSet set;
  Recording recording;
  std::vector<SolverRun> runs;
  Eigen::MatrixXd dx_exact;
  MapErrors zero;  // the all-zero map (no estimate): the baseline every error is read against
  // The same solvers at the lambda sweep's best pair (by the truth), if asked.
  std::vector<SolverRun> runs_best;
  double best_lambda_s = NAN, best_lambda_r = NAN;
  std::unique_ptr<Model> best_model;
  // batched replay
  struct Batch {
    std::string solver;
    int k = 0;
    double ms_per_batch = 0, ms_per_frame = 0, fps = 0, gflops = 0, gemm_fraction = 0;
  };
  std::vector<Batch> batches;
  double batch_vs_frame_rel = NAN;
  // lambda sweep
  struct Lambda {
    LambdaPoint point;
    MapErrors errors;
  };
  std::vector<Lambda> lambdas;
  // absolute
  struct Absolute {
    std::string method;
    double ms = 0, rmse = NAN, rel_rmse = NAN, ssim = NAN, correlation = NAN;
    int iterations = 0;
    bool converged = true;
  };
  std::vector<Absolute> absolute;
  std::string absolute_note;
  // peer
  bool peer_ran = false;
  std::string peer_note;
  YAML::Node peer;
  // sweeps
  struct Sweep {
    std::string scene;
    int env_h = 0, env_w = 0, image_w = 0, image_h = 0, spt = 0, kept_texels = 0, kept_pixels = 0;
    MapErrors cholesky, dense;
    double t_cholesky_ms = 0, t_dense_ms = 0, t_cholesky_p99 = 0, t_dense_p99 = 0;
    double a_bytes = 0, p_bytes = 0, model_bytes = 0, build_seconds = 0;
    bool in_resolution = false, in_samples = false;
  };
  std::vector<Sweep> sweeps;
  // noise
  struct Snr {
    NoiseLevel level;
    double snr_image_db = 0, snr_diff_db = 0, ssim = 0, rmse = 0, rel_rmse = 0, loc_median = 0, scale = 0,
           rel_rmse_scaled = 0;
  };
  std::vector<Snr> snr;
  double total_seconds = 0;
};

// Every setting on one model: the exact reference first (deviations are
// measured against it), then each run with its limits, then the front.
std::vector<SolverRun> CompareSolvers(const Model& model, const TestSet& set, const std::vector<SolverOptions>& settings,
                                      const ReportSpec& spec, const MachineLimits& machine, SolverFactory* factory,
                                      Eigen::MatrixXd* exact_out) {
  SolverOptions exact_options;
  exact_options.kind = SolverKind::kCholeskyDouble;
  auto exact = factory->Make(exact_options);
  Eigen::MatrixXd& dx_exact = *exact_out;
  dx_exact.resize(model.kept_texels(), set.dy.cols());
  Eigen::MatrixXd one;
  for (Eigen::Index j = 0; j < set.dy.cols(); ++j) {
    exact->Solve(set.dy.col(j), &one);
    dx_exact.col(j) = one.col(0);
  }
  // Warm-up, untimed: the first solver timed straight after the machine
  // measurement (which streams and frees 256 MiB) ran about 1.5x slower
  // than the same solver later in the same run; one second of the default
  // solve first makes the order of the solvers irrelevant.
  if (set.dy.cols() > 0) {
    auto solver = factory->Make(SolverOptions{});
    const auto start = Clock::now();
    for (Eigen::Index j = 0; Seconds(start, Clock::now()) < 1.0; j = (j + 1) % set.dy.cols())
      solver->Solve(set.dy.col(j), &one);
  }
  std::vector<SolverRun> runs;
  for (const SolverOptions& o : settings) {
    Log()->info("report: solver {}", o.Label());
    SolverRun run = RunSolver(factory, o, model, set, spec.min_samples, spec.seconds_per_solver);
    run.dev_exact = RelDiff(run.dx, dx_exact);
    run.floor_ms = 1e3 * run.cost.bytes_per_frame / machine.bandwidth;
    run.bandwidth_fraction = run.floor_ms / run.t_median_ms;
    run.gemm_fraction = run.cost.flops_per_frame / (run.t_median_ms / 1e3) / machine.gemm_flops;
    runs.push_back(std::move(run));
  }
  MarkPareto(&runs);
  return runs;
}

// Previews of one frame's maps (the middle differential frame): the truth
// and a few solvers, each PNG scaled to its own 99th percentile of |value|.
void WriteExampleMaps(const Report& r, const Model& model, const std::vector<SolverRun>& runs,
                      const std::string& prefix) {
  const fs::path dir = fs::path(r.out_dir) / "maps";
  fs::create_directories(dir);
  const Eigen::Index j = r.set.dy.cols() / 2;
  const int frame = r.set.frame_index[static_cast<std::size_t>(j)];
  if (prefix.empty()) {
    const EnvImage truth = KeptToEnvImage(model.transport, r.set.truth.col(j));
    WriteEnvPreviewPng((dir / fmt::format("frame_{:05d}_truth.png", frame)).string(), truth, PreviewKind::kDifferential);
  }
  for (const SolverRun& run : runs) {
    const std::string& l = run.label;
    if (l != "cholesky" && l != "lowrank_k16" && l != "lowrank_k128" && l != "cg_it5_cold" && l != "gd_it10" &&
        l != "gd_it1000")
      continue;
    const EnvImage map = KeptToEnvImage(model.transport, run.dx.col(j));
    WriteEnvPreviewPng((dir / fmt::format("frame_{:05d}_{}{}.png", frame, prefix, l)).string(), map,
                       PreviewKind::kDifferential);
  }
}

const SolverRun* FindRun(const Report& r, const std::string& label) {
  for (const SolverRun& run : r.runs)
    if (run.label == label) return &run;
  return nullptr;
}

void RunBatches(Report* r, SolverFactory* factory) {
  const Model& model = r->main->model;
  const Eigen::MatrixXf& dy = r->set.dy;
  std::vector<SolverOptions> solvers;
  SolverOptions o;
  // The batches are float GEMMs whatever the per-frame product: dense_f32
  // is the per-frame solver they must equal.
  o.kind = SolverKind::kDenseFloat;
  solvers.push_back(o);
  o.kind = SolverKind::kCholeskyNoCheck;
  solvers.push_back(o);
  o.kind = SolverKind::kLowRank;
  o.rank = std::min(128, model.kept_texels());
  solvers.push_back(o);
  for (const SolverOptions& options : solvers) {
    auto solver = factory->Make(options);
    const std::string name = options.kind == SolverKind::kCholeskyNoCheck ? "cholesky"
                             : options.kind == SolverKind::kDenseFloat    ? "dense"
                                                                          : options.Label();
    for (int k : r->spec.batch_sizes) {
      Eigen::MatrixXf batch(dy.rows(), k), dx;
      for (int j = 0; j < k; ++j) batch.col(j) = dy.col(j % dy.cols());
      solver->SolveBatch(batch, &dx);  // warm-up
      std::vector<double> times;
      const auto start = Clock::now();
      while (times.size() < 3 || (Seconds(start, Clock::now()) < 0.2 && times.size() < 200)) {
        const auto a = Clock::now();
        const SolveStatus status = solver->SolveBatch(batch, &dx);
        times.push_back(Seconds(a, Clock::now()));
        if (!status.ok()) throw std::runtime_error("batched " + name + " failed: " + status.message);
        if (Seconds(start, Clock::now()) > 3) break;
      }
      Report::Batch b;
      b.solver = name;
      b.k = k;
      b.ms_per_batch = 1e3 * Median(times);
      b.ms_per_frame = b.ms_per_batch / k;
      b.fps = 1e3 / b.ms_per_frame;
      b.gflops = solver->cost().flops_per_frame * k / (b.ms_per_batch / 1e3) / 1e9;
      b.gemm_fraction = b.gflops * 1e9 / r->machine.gemm_flops;
      r->batches.push_back(b);
      if (options.kind == SolverKind::kDenseFloat && k == std::min<int>(8, static_cast<int>(dy.cols()))) {
        Eigen::MatrixXd one, per_frame(model.kept_texels(), k);
        for (int j = 0; j < k; ++j) {
          solver->Solve(batch.col(j), &one);
          per_frame.col(j) = one.col(0);
        }
        r->batch_vs_frame_rel = RelDiff(dx.cast<double>(), per_frame);
      }
    }
  }
}

void RunLambdaSweep(Report* r) {
  const Model& model = r->main->model;
  if (r->spec.lambda_s.empty()) return;
  const Eigen::MatrixXd ata = NormalMatrix(model);
  const Eigen::MatrixXd dtd = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  for (double ls : r->spec.lambda_s)
    for (double lr : r->spec.lambda_r) {
      Report::Lambda l;
      l.point = EvaluateLambdas(model, ata, dtd, r->set.dy, ls, lr);
      if (l.point.ok) l.errors = Errors(model, r->set, l.point.dx);
      l.point.dx.resize(0, 0);
      r->lambdas.push_back(std::move(l));
    }
}

void RunAbsolute(Report* r) {
  const Model& model = r->main->model;
  if (r->spec.hdri.empty()) {
    r->absolute_note = "no `hdri` in the spec: the absolute estimates were not scored";
    return;
  }
  if (!r->recording.env.empty() && fs::path(r->recording.env).filename() != fs::path(r->spec.hdri).filename())
    Log()->warn("{}: hdri '{}' is not the recording's env '{}'", r->spec.file, r->spec.hdri, r->recording.env);
  const Transport& t = model.transport;
  const EnvImage env = LoadHdriAsEnv(r->spec.hdri, t.grid.height, t.grid.width, r->recording.rotation_deg);
  Eigen::VectorXd truth(model.kept_texels());
  for (int k = 0; k < model.kept_texels(); ++k) {
    const int texel = t.kept_texels[k];
    const int row = texel / t.grid.width, col = texel % t.grid.width;
    const double lum = env.channels == 3 ? Luminance<double>(env.at(row, col, 0), env.at(row, col, 1), env.at(row, col, 2))
                                          : env.at(row, col, 0);
    truth[k] = lum * r->recording.exposure;
  }
  const Eigen::MatrixXf y = r->set.y.col(r->spec.reference_frame);
  auto score = [&](Report::Absolute* a, const Eigen::MatrixXd& x) {
    const Eigen::VectorXd e = Full(t, x.col(0)), tr = Full(t, truth);
    std::vector<std::uint8_t> mask = r->set.mask;
    a->rmse = MaskedRmse(e, tr, mask);
    a->rel_rmse = (x.col(0) - truth).norm() / truth.norm();
    a->ssim = MaskedSsim(t.grid, e, tr, mask);
    const Eigen::VectorXd xc = x.col(0).array() - x.col(0).mean(), tc = truth.array() - truth.mean();
    a->correlation = xc.dot(tc) / std::max(xc.norm() * tc.norm(), 1e-300);
  };
  {
    NonNegativeOptions options;
    options.max_iterations = r->spec.absolute_max_iterations;
    options.tolerance = r->spec.absolute_tolerance;
    Eigen::MatrixXd x;
    NonNegativeReport rep;
    const auto a = Clock::now();
    const SolveStatus status = EstimateNonNegative(model, y, {}, options, &x, &rep);
    Report::Absolute abs;
    abs.method = "nonnegative_admm";
    abs.ms = 1e3 * Seconds(a, Clock::now());
    if (!status.ok()) throw std::runtime_error("EstimateNonNegative failed: " + status.message);
    abs.iterations = rep.iterations;
    abs.converged = rep.converged;
    score(&abs, x);
    r->absolute.push_back(abs);
    // For the peer's NNLS.
    WriteRaw(fs::path(r->out_dir) / "peer" / "x_admm.f64", x.data(), static_cast<std::size_t>(x.size()));
    WriteRaw(fs::path(r->out_dir) / "peer" / "y_abs.f32", y.data(), static_cast<std::size_t>(y.size()));
  }
  {
    Eigen::MatrixXd x;
    std::vector<double> times;
    for (int i = 0; i < 5; ++i) {
      const auto a = Clock::now();
      const SolveStatus status = EstimateClippedUnconstrained(model, y, {}, &x);
      times.push_back(Seconds(a, Clock::now()));
      if (!status.ok()) throw std::runtime_error("EstimateClippedUnconstrained failed: " + status.message);
    }
    Report::Absolute abs;
    abs.method = "unconstrained_clipped";
    abs.ms = 1e3 * Median(times);
    score(&abs, x);
    r->absolute.push_back(abs);
  }
  r->absolute_note = fmt::format(
      "truth: '{}' resampled to {}x{} (solid-angle averages), luminance times the exposure {}; the frames have "
      "interreflections (the model has none), so both estimates carry that model error",
      r->spec.hdri, t.grid.height, t.grid.width, r->recording.exposure);
}

void ExportForPeer(const Report& r) {
  const Model& model = r.main->model;
  const fs::path dir = fs::path(r.out_dir) / "peer";
  fs::create_directories(dir);
  const Eigen::MatrixXf& A = model.transport.A[0];
  const Eigen::MatrixXd& B = model.systems[0].B;
  WriteRaw(dir / "A.f32", A.data(), static_cast<std::size_t>(A.size()));
  WriteRaw(dir / "B.f64", B.data(), static_cast<std::size_t>(B.size()));
  WriteRaw(dir / "dy.f32", r.set.dy.data(), static_cast<std::size_t>(r.set.dy.size()));
  WriteRaw(dir / "dx_exact.f64", r.dx_exact.data(), static_cast<std::size_t>(r.dx_exact.size()));
  const SolverRun* def = FindRun(r, "cholesky");
  const SolverRun* dense = FindRun(r, "dense");
  const Eigen::MatrixXd& dx_default = def ? def->dx : r.dx_exact;
  const Eigen::MatrixXd& dx_dense = dense ? dense->dx : r.dx_exact;
  WriteRaw(dir / "dx_default.f64", dx_default.data(), static_cast<std::size_t>(dx_default.size()));
  WriteRaw(dir / "dx_dense.f64", dx_dense.data(), static_cast<std::size_t>(dx_dense.size()));
  // D's rows as (i, j) pairs, read back from D^T D (each neighbour pair adds -1 off the diagonal).
  const Eigen::MatrixXd dtd = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  std::vector<std::int32_t> edges;
  for (Eigen::Index j = 0; j < dtd.cols(); ++j)
    for (Eigen::Index i = 0; i < j; ++i)
      for (int c = 0; c < static_cast<int>(std::lround(-dtd(i, j))); ++c) {
        edges.push_back(static_cast<std::int32_t>(i));
        edges.push_back(static_cast<std::int32_t>(j));
      }
  WriteRaw(dir / "edges.i32", edges.data(), edges.size());
  const long m = A.rows(), n = A.cols(), f = r.set.dy.cols();
  std::string manifest = fmt::format(
      "{{\n  \"M\": {}, \"N\": {}, \"F\": {}, \"E\": {},\n  \"scale\": {:.17g}, \"lambda_s\": {:.17g}, "
      "\"lambda_r\": {:.17g},\n  \"lstsq_frames\": {}, \"repeats\": {},\n  \"arrays\": {{\n"
      "    \"A\": {{\"file\": \"A.f32\", \"dtype\": \"float32\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"B\": {{\"file\": \"B.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dy\": {{\"file\": \"dy.f32\", \"dtype\": \"float32\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dx_exact\": {{\"file\": \"dx_exact.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"dx_default\": {{\"file\": \"dx_default.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": "
      "\"F\"}},\n"
      "    \"dx_dense\": {{\"file\": \"dx_dense.f64\", \"dtype\": \"float64\", \"shape\": [{}, {}], \"order\": \"F\"}},\n"
      "    \"edges\": {{\"file\": \"edges.i32\", \"dtype\": \"int32\", \"shape\": [{}, 2], \"order\": \"C\"}},\n"
      "    \"y_abs\": {{\"file\": \"y_abs.f32\", \"dtype\": \"float32\", \"shape\": [{}], \"order\": \"F\"}},\n"
      "    \"x_admm\": {{\"file\": \"x_admm.f64\", \"dtype\": \"float64\", \"shape\": [{}], \"order\": \"F\"}}\n"
      "  }}\n}}\n",
      m, n, f, edges.size() / 2, model.systems[0].scale, model.regularization.lambda_s, model.regularization.lambda_r,
      r.spec.peer_lstsq_frames, r.spec.peer_repeats, m, n, n, n, m, f, n, f, n, f, n, f, edges.size() / 2, m, n);
  WriteText((dir / "manifest.json").string(), manifest);
}

void RunPeer(Report* r, bool skip) {
  if (r->spec.peer_script.empty()) {
    r->peer_note = "the spec has no `peer` entry: the NumPy/SciPy peer was not run";
    return;
  }
  if (skip) {
    r->peer_note = "--skip-peer: the NumPy/SciPy peer was not run";
    return;
  }
  if (!fs::exists(r->spec.python)) {
    r->peer_note = fmt::format("{} is missing: the NumPy/SciPy peer was not run (install python3-numpy and "
                               "python3-scipy; the matrices are exported in peer/)",
                               r->spec.python);
    return;
  }
  const fs::path dir = fs::path(r->out_dir) / "peer";
  const fs::path json = dir / "peer.json", log = dir / "peer.log";
  fs::remove(json);
  // Single-threaded BLAS, like our timings.
  const std::string command = fmt::format(
      "OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 '{}' '{}' '{}' --out '{}' > '{}' 2>&1",
      r->spec.python, r->spec.peer_script, dir.string(), json.string(), log.string());
  Log()->info("running the peer: {}", command);
  const int rc = std::system(command.c_str());
  if (rc != 0 || !fs::exists(json)) {
    std::ifstream in(log);
    std::stringstream text;
    text << in.rdbuf();
    std::string tail = text.str();
    if (tail.size() > 600) tail = tail.substr(tail.size() - 600);
    r->peer_note = fmt::format("the peer failed (exit {}); the end of {}:\n\n```\n{}\n```", rc, log.string(), tail);
    Log()->warn("{}", r->peer_note);
    return;
  }
  r->peer = YAML::LoadFile(json.string());
  r->peer_ran = true;
}

double PeerNumber(const Report& r, const std::string& key) {
  if (!r.peer_ran || !r.peer[key] || r.peer[key].IsNull()) return NAN;
  try {
    return r.peer[key].as<double>();
  } catch (const YAML::Exception&) {
    return NAN;
  }
}

// What the peer's BLAS is, from the library paths it loaded.
std::string PeerBlas(const Report& r) {
  if (!r.peer_ran || !r.peer["blas"]) return "unknown";
  const std::string b = r.peer["blas"].as<std::string>();
  if (b.find("openblas") != std::string::npos) return "OpenBLAS";
  if (b.find("mkl") != std::string::npos) return "MKL";
  if (b.find("blis") != std::string::npos) return "BLIS";
  if (b.find("/blas/libblas") != std::string::npos) return "netlib reference BLAS";
  return "unknown BLAS";
}

void RunSweeps(Report* r, const std::vector<const LoadedModel*>& models) {
  for (const LoadedModel* lm : models) {
    const Model& model = lm->model;
    Report::Sweep s;
    s.scene = lm->scene_path;
    s.env_h = model.transport.grid.height;
    s.env_w = model.transport.grid.width;
    s.image_w = model.transport.image_width;
    s.image_h = model.transport.image_height;
    s.spt = lm->scene.model.samples_per_texel;
    s.kept_texels = model.kept_texels();
    s.kept_pixels = model.kept_pixels();
    s.build_seconds = lm->build_seconds;
    s.in_resolution = std::find(r->spec.resolution_sweep.begin(), r->spec.resolution_sweep.end(), lm->scene_path) !=
                      r->spec.resolution_sweep.end();
    s.in_samples = std::find(r->spec.samples_sweep.begin(), r->spec.samples_sweep.end(), lm->scene_path) !=
                   r->spec.samples_sweep.end();
    const TestSet set = MakeTestSet(model, r->recording, r->spec, r->spec.sensor, r->spec.sensor_seed, lm->scene_path);
    SolverFactory factory(model);
    SolverOptions o;
    o.kind = SolverKind::kCholesky;
    const SolverRun chol = RunSolver(&factory, o, model, set, r->spec.min_samples, r->spec.seconds_per_solver);
    o.kind = SolverKind::kDenseOperator;
    const SolverRun dense = RunSolver(&factory, o, model, set, r->spec.min_samples, r->spec.seconds_per_solver);
    s.cholesky = chol.errors;
    s.dense = dense.errors;
    s.t_cholesky_ms = chol.t_median_ms;
    s.t_cholesky_p99 = chol.t_p99_ms;
    s.t_dense_ms = dense.t_median_ms;
    s.t_dense_p99 = dense.t_p99_ms;
    const ModelMemory mem = MemoryOf(model);
    s.a_bytes = static_cast<double>(mem.transport_bytes);
    s.model_bytes = static_cast<double>(mem.Total());
    s.p_bytes = static_cast<double>(dense.cost.operator_bytes);
    r->sweeps.push_back(s);
    Log()->info("sweep {}: env {}x{}, image {}x{}, spt {}: RMSE {:.4g}, cholesky {:.3f} ms, dense {:.3f} ms", s.scene,
                s.env_h, s.env_w, s.image_w, s.image_h, s.spt, s.cholesky.rmse, s.t_cholesky_ms, s.t_dense_ms);
  }
}

void RunSnr(Report* r) {
  if (r->spec.snr_sweep.empty()) return;
  const Model& model = r->main->model;
  const TestSet clean =
      MakeTestSet(model, r->recording, r->spec, NoiseLevel{0, 0}, r->spec.sensor_seed, r->main->scene_path);
  SolverFactory factory(model);
  SolverOptions o;
  o.kind = SolverKind::kDenseOperator;
  auto solver = factory.Make(o);
  for (std::size_t l = 0; l < r->spec.snr_sweep.size(); ++l) {
    const NoiseLevel& level = r->spec.snr_sweep[l];
    const TestSet set =
        MakeTestSet(model, r->recording, r->spec, level, r->spec.sensor_seed + 1000 * (l + 1), r->main->scene_path);
    Eigen::MatrixXd dx(model.kept_texels(), set.dy.cols()), one;
    for (Eigen::Index j = 0; j < set.dy.cols(); ++j) {
      solver->Solve(set.dy.col(j), &one);
      dx.col(j) = one.col(0);
    }
    Report::Snr s;
    s.level = level;
    const double noise_image = (set.y - clean.y).cast<double>().squaredNorm();
    const double noise_diff = (set.dy - clean.dy).cast<double>().squaredNorm();
    s.snr_image_db = noise_image > 0 ? 10 * std::log10(clean.y.cast<double>().squaredNorm() / noise_image) : INFINITY;
    s.snr_diff_db = noise_diff > 0 ? 10 * std::log10(clean.dy.cast<double>().squaredNorm() / noise_diff) : INFINITY;
    const MapErrors e = Errors(model, set, dx);
    s.ssim = e.ssim;
    s.rmse = e.rmse;
    s.rel_rmse = e.rel_rmse;
    s.scale = e.scale;
    s.rel_rmse_scaled = e.rel_rmse_scaled;
    s.loc_median = e.loc_median_deg;
    r->snr.push_back(s);
  }
}

void WritePlots(const Report& r) {
  const fs::path dir(r.out_dir);
  // Error vs per-frame time, one series per solver kind (iterative and
  // low-rank settings joined in order), the Pareto front ringed.
  auto error_plots = [&](const std::vector<SolverRun>& runs, const std::string& suffix, const std::string& note) {
  for (int deviation = 0; deviation < 2; ++deviation) {
    PlotSpec p;
    p.title = (deviation ? "Deviation from the exact solve vs per-frame time (single thread)"
                         : "Error vs per-frame time (single thread; truth: path-traced test set)") + note;
    p.xlabel = "median per-frame solve time (ms)";
    p.ylabel = deviation ? "||dx - dx_exact|| / ||dx_exact||" : "RMSE of dx vs true differential (kept texels)";
    std::map<std::string, Series> by_kind;
    std::vector<std::string> order;
    for (const SolverRun& run : runs) {
      std::string key = SolverKindName(run.options.kind);
      if (run.options.kind == SolverKind::kConjugateGradient && !run.options.warm_start) key += " (cold)";
      if (run.options.kind == SolverKind::kConjugateGradient && run.options.warm_start) key += " (warm)";
      const double y = deviation ? run.dev_exact : run.errors.rmse;
      if (deviation && !(y > 0)) continue;
      if (!by_kind.count(key)) {
        order.push_back(key);
        Series s;
        s.name = key;
        s.color = static_cast<int>(order.size() - 1);
        s.marker = static_cast<int>(order.size() - 1);
        s.line = run.options.kind == SolverKind::kLowRank || run.options.kind == SolverKind::kConjugateGradient ||
                 run.options.kind == SolverKind::kGradientDescent;
        by_kind[key] = s;
      }
      by_kind[key].x.push_back(run.t_median_ms);
      by_kind[key].y.push_back(y);
      std::string tag;
      if (run.options.kind == SolverKind::kLowRank) tag = fmt::format("k{}", run.options.rank);
      if (run.options.kind == SolverKind::kConjugateGradient || run.options.kind == SolverKind::kGradientDescent)
        tag = fmt::format("{}", run.options.max_iterations);
      if (!tag.empty()) p.labels.push_back({{run.t_median_ms, y}, tag});
      if (!deviation && run.pareto) p.front.push_back({run.t_median_ms, y});
      if (!deviation && run.dominated_by.empty()) p.front_line.push_back({run.t_median_ms, y});
    }
    for (const std::string& k : order) p.series.push_back(by_kind[k]);
    if (!deviation && std::isfinite(r.machine.bandwidth)) {
      const SolverRun* dense = FindRun(r, "dense");
      if (dense) p.vlines.push_back({dense->floor_ms, "bandwidth floor (A-sized operator)"});
    }
    WritePlot(p, (dir / ((deviation ? "deviation_vs_time" : "error_vs_time") + suffix + ".png")).string());
  }
  };
  error_plots(r.runs, "", "");
  if (!r.runs_best.empty())
    error_plots(r.runs_best, "_best_lambda",
                fmt::format(", lambda_s {:g}, lambda_r {:g}", r.best_lambda_s, r.best_lambda_r));
  if (!r.batches.empty()) {
    PlotSpec p;
    p.title = "Batched replay: frames per second vs batch size K (single thread)";
    p.xlabel = "frames per batch K";
    p.ylabel = "frames per second";
    std::map<std::string, int> index;
    for (const Report::Batch& b : r.batches) {
      if (!index.count(b.solver)) {
        index[b.solver] = static_cast<int>(p.series.size());
        Series s;
        s.name = b.solver;
        s.color = static_cast<int>(p.series.size());
        s.marker = static_cast<int>(p.series.size());
        p.series.push_back(s);
      }
      Series& s = p.series[index[b.solver]];
      s.x.push_back(b.k);
      s.y.push_back(b.fps);
    }
    WritePlot(p, (dir / "batched_fps.png").string());
  }
  if (!r.lambdas.empty()) {
    const Regularization& def = r.main->model.regularization;
    for (int which = 0; which < 3; ++which) {
      PlotSpec p;
      p.title = which == 0   ? "L-curve: residual vs solution norm (one curve per lambda_r, lambda_s varies)"
                : which == 1 ? "Generalised cross-validation vs lambda_s"
                             : "RMSE against the true differential vs lambda_s";
      p.xlabel = which == 0 ? "residual norm ||A dx - dy||" : "lambda_s";
      p.ylabel = which == 0 ? "solution norm ||dx||" : which == 1 ? "GCV" : "RMSE vs truth";
      std::map<double, int> index;
      for (const Report::Lambda& l : r.lambdas) {
        if (!l.point.ok) continue;
        if (!index.count(l.point.lambda_r)) {
          index[l.point.lambda_r] = static_cast<int>(p.series.size());
          Series s;
          s.name = fmt::format("lambda_r {:g}", l.point.lambda_r);
          s.color = static_cast<int>(p.series.size());
          s.marker = static_cast<int>(p.series.size());
          p.series.push_back(s);
        }
        Series& s = p.series[index[l.point.lambda_r]];
        const double lsx = l.point.lambda_s > 0 ? l.point.lambda_s : NAN;
        const double x = which == 0 ? l.point.residual_norm : lsx;
        const double y = which == 0 ? l.point.solution_norm : which == 1 ? l.point.gcv : l.errors.rmse;
        s.x.push_back(x);
        s.y.push_back(y);
        const bool is_default = l.point.lambda_s == def.lambda_s && l.point.lambda_r == def.lambda_r;
        if (which == 0 && l.point.lambda_r == def.lambda_r)
          p.labels.push_back({{x, y}, fmt::format("lambda_s {:g}{}", l.point.lambda_s, is_default ? " (shipped default)" : "")});
        else if (is_default)
          p.labels.push_back({{x, y}, "shipped default"});
      }
      if (which > 0) p.vlines.push_back({def.lambda_s, "default lambda_s"});
      WritePlot(p, (dir / (which == 0 ? "lambda_lcurve.png" : which == 1 ? "lambda_gcv.png" : "lambda_rmse.png"))
                         .string());
    }
  }
  if (!r.snr.empty()) {
    PlotSpec p;
    p.title = "SSIM of the differential map vs image SNR (Poisson + Gaussian sensor noise)";
    p.xlabel = "image SNR (dB)";
    p.ylabel = "SSIM vs true differential";
    p.logx = p.logy = false;
    Series s;
    s.name = "dense / cholesky";
    for (const Report::Snr& x : r.snr)
      if (std::isfinite(x.snr_image_db)) {
        s.x.push_back(x.snr_image_db);
        s.y.push_back(x.ssim);
      } else {
        p.hlines.push_back({x.ssim, "noise-free frames"});
      }
    p.series.push_back(s);
    WritePlot(p, (dir / "ssim_vs_snr.png").string());
  }
  for (int which = 0; which < 3; ++which) {
    PlotSpec p;
    Series chol, dense;
    chol.name = "cholesky (default)";
    dense.name = "dense";
    dense.color = 1;
    dense.marker = 1;
    for (const Report::Sweep& s : r.sweeps) {
      if ((which < 2 && !s.in_resolution) || (which == 2 && !s.in_samples)) continue;
      const double size = static_cast<double>(s.kept_texels) * s.kept_pixels;
      if (which == 0) {
        chol.x.push_back(s.kept_texels), chol.y.push_back(s.cholesky.rmse);
        p.labels.push_back({{static_cast<double>(s.kept_texels), s.cholesky.rmse},
                            fmt::format("{}x{} env, {}x{} px", s.env_h, s.env_w, s.image_w, s.image_h)});
      } else if (which == 1) {
        chol.x.push_back(size), chol.y.push_back(s.t_cholesky_ms);
        dense.x.push_back(size), dense.y.push_back(s.t_dense_ms);
        p.labels.push_back({{size, s.t_cholesky_ms}, fmt::format("{}x{} env, {}x{} px", s.env_h, s.env_w, s.image_w,
                                                                 s.image_h)});
      } else {
        chol.x.push_back(s.spt), chol.y.push_back(s.cholesky.rmse);
      }
    }
    if (chol.x.empty()) continue;
    p.series.push_back(chol);
    if (which == 1) p.series.push_back(dense);
    p.title = which == 0   ? "Error vs env resolution (kept texels)"
              : which == 1 ? "Per-frame time vs problem size (kept pixels x kept texels)"
                           : "Error vs transport samples per texel";
    p.xlabel = which == 0 ? "kept texels N" : which == 1 ? "M x N" : "samples per texel";
    p.ylabel = which == 1 ? "median per-frame ms" : "RMSE vs truth";
    // Keep points in x order for the lines.
    for (Series& s : p.series) {
      std::vector<std::size_t> idx(s.x.size());
      std::iota(idx.begin(), idx.end(), 0);
      std::sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return s.x[a] < s.x[b]; });
      std::vector<double> x, y;
      for (std::size_t i : idx) x.push_back(s.x[i]), y.push_back(s.y[i]);
      s.x = x, s.y = y;
    }
    WritePlot(p, (dir / (which == 0 ? "error_vs_resolution.png" : which == 1 ? "cost_vs_size.png" : "error_vs_samples.png"))
                     .string());
  }
}

void WriteCsv(const Report& r) {
  Csv csv;
  const MachineLimits& m = r.machine;
  csv.Add("machine", "read_bandwidth", "", "GB_per_s", m.read_bandwidth / 1e9);
  csv.Add("machine", "gemv_bandwidth", "", "GB_per_s", m.gemv_bandwidth / 1e9);
  csv.Add("machine", "sgemm_2048", "", "GFLOP_per_s", m.gemm_flops / 1e9);
  csv.Add("baseline", "zero_map", "", "rmse", r.zero.rmse);
  csv.Add("baseline", "zero_map", "", "ssim", r.zero.ssim);
  for (const SolverRun& run : r.runs) {
    const std::string param = run.options.kind == SolverKind::kLowRank ? fmt::format("rank={}", run.options.rank)
                              : run.options.max_iterations > 0
                                  ? fmt::format("iterations={}", run.options.max_iterations)
                                  : "";
    auto add = [&](const std::string& metric, double v) { csv.Add("solvers", run.label, param, metric, v); };
    add("rmse", run.errors.rmse);
    add("rel_rmse", run.errors.rel_rmse);
    add("scale_fit", run.errors.scale);
    add("rel_rmse_after_scale_fit", run.errors.rel_rmse_scaled);
    add("ssim", run.errors.ssim);
    add("localisation_median_deg", run.errors.loc_median_deg);
    add("localisation_max_deg", run.errors.loc_max_deg);
    add("deviation_from_exact", run.dev_exact);
    add("time_median_ms", run.t_median_ms);
    add("time_p99_ms", run.t_p99_ms);
    add("samples", run.samples);
    add("operator_bytes", static_cast<double>(run.cost.operator_bytes));
    add("bytes_per_frame", run.cost.bytes_per_frame);
    add("flops_per_frame", run.cost.flops_per_frame);
    add("setup_seconds", run.cost.setup_seconds);
    add("bandwidth_floor_ms", run.floor_ms);
    add("bandwidth_fraction", run.bandwidth_fraction);
    add("gemm_fraction", run.gemm_fraction);
    add("pareto", run.pareto ? 1 : 0);
  }
  for (const SolverRun& run : r.runs_best) {
    const std::string param = fmt::format("lambda_s={:g};lambda_r={:g}", r.best_lambda_s, r.best_lambda_r);
    csv.Add("solvers_best_lambda", run.label, param, "rmse", run.errors.rmse);
    csv.Add("solvers_best_lambda", run.label, param, "ssim", run.errors.ssim);
    csv.Add("solvers_best_lambda", run.label, param, "localisation_median_deg", run.errors.loc_median_deg);
    csv.Add("solvers_best_lambda", run.label, param, "deviation_from_exact", run.dev_exact);
    csv.Add("solvers_best_lambda", run.label, param, "time_median_ms", run.t_median_ms);
    csv.Add("solvers_best_lambda", run.label, param, "time_p99_ms", run.t_p99_ms);
    csv.Add("solvers_best_lambda", run.label, param, "pareto", run.pareto ? 1 : 0);
  }
  for (const Report::Batch& b : r.batches) {
    const std::string param = fmt::format("K={}", b.k);
    csv.Add("batched", b.solver, param, "ms_per_frame", b.ms_per_frame);
    csv.Add("batched", b.solver, param, "frames_per_s", b.fps);
    csv.Add("batched", b.solver, param, "GFLOP_per_s", b.gflops);
    csv.Add("batched", b.solver, param, "gemm_fraction", b.gemm_fraction);
  }
  csv.Add("batched", "dense", "K=8", "rel_diff_batch_vs_per_frame", r.batch_vs_frame_rel);
  for (const Report::Lambda& l : r.lambdas) {
    const std::string param = fmt::format("lambda_s={:g};lambda_r={:g}", l.point.lambda_s, l.point.lambda_r);
    csv.Add("lambda", "sweep", param, "ok", l.point.ok ? 1 : 0);
    if (!l.point.ok) continue;
    csv.Add("lambda", "sweep", param, "residual_norm", l.point.residual_norm);
    csv.Add("lambda", "sweep", param, "solution_norm", l.point.solution_norm);
    csv.Add("lambda", "sweep", param, "smoothness_norm", l.point.smoothness_norm);
    csv.Add("lambda", "sweep", param, "effective_parameters", l.point.effective_parameters);
    csv.Add("lambda", "sweep", param, "gcv", l.point.gcv);
    csv.Add("lambda", "sweep", param, "rcond", l.point.rcond);
    csv.Add("lambda", "sweep", param, "rmse", l.errors.rmse);
    csv.Add("lambda", "sweep", param, "ssim", l.errors.ssim);
    csv.Add("lambda", "sweep", param, "localisation_median_deg", l.errors.loc_median_deg);
  }
  for (const Report::Absolute& a : r.absolute) {
    csv.Add("absolute", a.method, "", "ms", a.ms);
    csv.Add("absolute", a.method, "", "rmse", a.rmse);
    csv.Add("absolute", a.method, "", "rel_rmse", a.rel_rmse);
    csv.Add("absolute", a.method, "", "ssim", a.ssim);
    csv.Add("absolute", a.method, "", "correlation", a.correlation);
    csv.Add("absolute", a.method, "", "iterations", a.iterations);
  }
  if (r.peer_ran)
    for (const auto& kv : r.peer) {
      const std::string key = kv.first.as<std::string>();
      const double v = PeerNumber(r, key);
      if (std::isfinite(v)) csv.Add("peer", "numpy_scipy", "", key, v);
    }
  for (const Report::Sweep& s : r.sweeps) {
    const std::string param = fmt::format("env={}x{};image={}x{};spt={}", s.env_h, s.env_w, s.image_w, s.image_h, s.spt);
    const std::string name = fs::path(s.scene).stem().string();
    csv.Add("sweep", name, param, "kept_texels", s.kept_texels);
    csv.Add("sweep", name, param, "kept_pixels", s.kept_pixels);
    csv.Add("sweep", name, param, "rmse_cholesky", s.cholesky.rmse);
    csv.Add("sweep", name, param, "ssim_cholesky", s.cholesky.ssim);
    csv.Add("sweep", name, param, "localisation_median_deg", s.cholesky.loc_median_deg);
    csv.Add("sweep", name, param, "time_cholesky_ms", s.t_cholesky_ms);
    csv.Add("sweep", name, param, "time_dense_ms", s.t_dense_ms);
    csv.Add("sweep", name, param, "transport_bytes", s.a_bytes);
    csv.Add("sweep", name, param, "dense_operator_bytes", s.p_bytes);
    csv.Add("sweep", name, param, "model_bytes", s.model_bytes);
  }
  for (const Report::Snr& s : r.snr) {
    const std::string param = fmt::format("photons={:g};read_noise={:g}", s.level.photons_per_unit, s.level.read_noise);
    csv.Add("snr", "dense", param, "snr_image_db", s.snr_image_db);
    csv.Add("snr", "dense", param, "snr_differential_db", s.snr_diff_db);
    csv.Add("snr", "dense", param, "ssim", s.ssim);
    csv.Add("snr", "dense", param, "rmse", s.rmse);
    csv.Add("snr", "dense", param, "rel_rmse", s.rel_rmse);
    csv.Add("snr", "dense", param, "localisation_median_deg", s.loc_median);
  }
  WriteText((fs::path(r.out_dir) / "results.csv").string(), csv.out.str());
}

// "; strictly dominated: cholesky by cg_it5_cold" for runs with a faster, at all more accurate rival.
std::string StrictNote(std::initializer_list<const SolverRun*> runs) {
  std::vector<std::string> parts;
  for (const SolverRun* run : runs)
    if (run && !run->dominated_by.empty()) parts.push_back(run->label + " by " + run->dominated_by);
  return parts.empty() ? std::string() : "; at any margin: " + JoinKeys(parts);
}

std::string SummaryMarkdown(const Report& r) {
  std::ostringstream md;
  const Model& model = r.main->model;
  const MachineLimits& m = r.machine;
  const SolverRun* chol = FindRun(r, "cholesky");
  const SolverRun* dense = FindRun(r, "dense");
  const SolverRun* exact = FindRun(r, "cholesky_double");
  md << "# umbra solver report\n\n";
  md << fmt::format("Spec `{}`; recording `{}` ({} frames, reference frame {}, {} differential frames); generated by "
                    "`umbra report` in {:.0f} s.\n\n",
                    r.spec.file, r.spec.recording, r.recording.frames.size(), r.spec.reference_frame,
                    r.set.dy.cols(), r.total_seconds);
  if (!r.recording.generator_command.empty())
    md << "Frames rendered by the independent path tracer: `" << r.recording.generator_command << "`.\n";
  if (r.recording.linear)
    md << fmt::format("The report adds sensor noise to the linear frames with estimator/sensor.h (the renderer's "
                      "sensor model): shot noise {:g} photons at full scale, read noise sigma {:g}, seed {}; no "
                      "quantisation (linear float).\n\n",
                      r.spec.sensor.photons_per_unit, r.spec.sensor.read_noise, r.spec.sensor_seed);
  md << fmt::format("Model: `{}`: env {}x{} ({} kept texels), image {}x{} ({} kept pixels), lambda_s {:g}, "
                    "lambda_r {:g}, condition estimate {:.3g}, {} samples per texel.\n\n",
                    r.main->scene_path, model.transport.grid.height, model.transport.grid.width, model.kept_texels(),
                    model.transport.image_width, model.transport.image_height, model.kept_pixels(),
                    model.regularization.lambda_s, model.regularization.lambda_r, model.ConditionEstimate(),
                    r.main->scene.model.samples_per_texel);
  if (r.set.invalid_pixels > 0)
    md << fmt::format("{} kept pixels were invalid in some frame; their differences were set to 0.\n\n",
                      r.set.invalid_pixels);
  md << fmt::format("Machine: {} ({} hardware threads), every timing single-threaded (tbb::global_control = 1; Eigen "
                    "without OpenMP). Streaming read {:.1f} GB/s (sum over 256 MiB), A^T y GEMV {:.1f} GB/s; the "
                    "bandwidth floor below uses the larger, {:.1f} GB/s. SGEMM 2048^3: {:.1f} GFLOP/s.\n\n",
                    m.cpu, std::thread::hardware_concurrency(), m.read_bandwidth / 1e9, m.gemv_bandwidth / 1e9,
                    m.bandwidth / 1e9, m.gemm_flops / 1e9);

  // ------------------------------------------------ acceptance
  const double peer_ms = PeerNumber(r, "researcher_ms_median");
  const double lstsq_ms = PeerNumber(r, "lstsq_ms");
  const double exact_rmse = exact ? exact->errors.rmse : NAN;
  const SolverRun* lowrank = nullptr;
  for (const SolverRun& run : r.runs)
    if (run.options.kind == SolverKind::kLowRank && run.errors.rmse <= 1.01 * exact_rmse &&
        (!lowrank || run.t_median_ms < lowrank->t_median_ms))
      lowrank = &run;
  const Report::Batch* b128 = nullptr;
  for (const Report::Batch& b : r.batches)
    if (b.solver == "dense" && b.k == 128) b128 = &b;
  std::vector<std::string> missing_kinds;
  for (SolverKind k : {SolverKind::kCholesky, SolverKind::kDenseOperator, SolverKind::kLowRank,
                       SolverKind::kConjugateGradient, SolverKind::kGradientDescent, SolverKind::kRefactor}) {
    bool found = false;
    for (const SolverRun& run : r.runs) found = found || run.options.kind == k;
    if (!found) missing_kinds.push_back(SolverKindName(k));
  }
  md << "## Acceptance, measured in this run\n\n| item | measured | |\n|---|---|---|\n";
  {
    const bool pass = missing_kinds.empty() && chol && dense && chol->pareto && dense->pareto;
    md << fmt::format("| all solvers; prefactored and dense operator on the Pareto front of RMSE vs time (at the "
                      "shipped lambdas; 'more accurate' = RMSE lower by > 1%) | solvers missing: {}; cholesky {}, "
                      "dense {}{} | {} |\n",
                      missing_kinds.empty() ? "none" : JoinKeys(missing_kinds),
                      chol ? (chol->pareto ? "on the front" : "dominated") : "absent",
                      dense ? (dense->pareto ? "on the front" : "dominated") : "absent", StrictNote({chol, dense}),
                      PassFail(pass));
    if (!r.runs_best.empty()) {
      const SolverRun* bc = nullptr;
      const SolverRun* bd = nullptr;
      for (const SolverRun& run : r.runs_best) {
        if (run.label == "cholesky") bc = &run;
        if (run.label == "dense") bd = &run;
      }
      std::vector<std::string> front;
      for (const SolverRun& run : r.runs_best)
        if (run.pareto) front.push_back(run.label);
      md << fmt::format("| (the same at the sweep's best lambdas, lambda_s {:g}, lambda_r {:g}) | cholesky {}, dense "
                        "{}; front: {}{} | {} |\n",
                        r.best_lambda_s, r.best_lambda_r, bc && bc->pareto ? "on the front" : "dominated",
                        bd && bd->pareto ? "on the front" : "dominated", JoinKeys(front),
                        StrictNote({bc, bd}), PassFail(bc && bd && bc->pareto && bd->pareto));
    }
    std::vector<std::string> front;
    for (const SolverRun& run : r.runs)
      if (run.pareto) front.push_back(run.label);
    md << fmt::format("| (front at the shipped lambdas) | {} | |\n", JoinKeys(front));
  }
  for (const SolverRun* run : {chol, dense}) {
    if (!run) continue;
    const double ratio = run->t_median_ms / run->floor_ms;
    md << fmt::format("| {}: within 1.5x of the bandwidth floor of its bytes ({} per frame) | {} ms vs floor {} ms: "
                      "{:.2f}x | {} |\n",
                      run->label, Mib(run->cost.bytes_per_frame), Ms(run->t_median_ms), Ms(run->floor_ms), ratio,
                      PassFail(ratio <= 1.5));
  }
  const double ref_ms = r.spec.peer_reference_ms;
  for (const SolverRun* run : {chol, dense}) {
    if (!run) continue;
    const double ratio = peer_ms / run->t_median_ms;
    const double agree = PeerNumber(r, run == chol ? "researcher_vs_default" : "researcher_vs_dense");
    md << fmt::format("| {}: >= 4x faster than the NumPy/SciPy researcher peer (A.T @ dy, cho_solve; float64) at "
                      "equal error (agreement <= 1e-3) | peer here ({}) {} ms / ours {} ms = {}x; maps agree to {} | "
                      "{} |\n",
                      run->label, PeerBlas(r), Ms(peer_ms), Ms(run->t_median_ms), Num(ratio), Num(agree, 2),
                      r.peer_ran ? PassFail(ratio >= 4 && agree <= 1e-3) : "not run");
    if (ref_ms > 0)
      md << fmt::format("| {}: the same against the quoted single-threaded OpenBLAS peer | {} ms / {} ms = {}x | {} "
                        "|\n",
                        run->label, Ms(ref_ms), Ms(run->t_median_ms), Num(ref_ms / run->t_median_ms),
                        PassFail(ref_ms / run->t_median_ms >= 4));
  }
  if (lowrank) {
    const double ratio = peer_ms / lowrank->t_median_ms;
    const double vs_ref = ref_ms > 0 ? ref_ms / lowrank->t_median_ms : NAN;
    md << fmt::format("| low-rank: >= 10x faster than the peer with <= 1% higher RMSE than exact | fastest such rank: "
                      "{} (RMSE {} vs exact {}, {:+.2f}%): peer here / ours = {}x, quoted OpenBLAS peer / ours = {}x | "
                      "{} |\n",
                      lowrank->label, Num(lowrank->errors.rmse, 4), Num(exact_rmse, 4),
                      100 * (lowrank->errors.rmse / exact_rmse - 1), Num(ratio), Num(vs_ref),
                      r.peer_ran ? PassFail(ratio >= 10 && !(vs_ref < 10)) : "not run");
    const SolverRun* close = nullptr;  // the fastest rank that also stays within 1% of the exact map itself
    for (const SolverRun& run : r.runs)
      if (run.options.kind == SolverKind::kLowRank && run.dev_exact <= 0.01 &&
          (!close || run.t_median_ms < close->t_median_ms))
        close = &run;
    double best_dev = INFINITY;
    for (const SolverRun& run : r.runs)
      if (run.options.kind == SolverKind::kLowRank) best_dev = std::min(best_dev, run.dev_exact);
    md << fmt::format("| (stricter reading) low-rank map within 1% of the exact map, >= 10x faster than the quoted "
                      "OpenBLAS peer | {} | {} |\n",
                      close ? fmt::format("{}: deviation {}, {} ms ({}x)", close->label, Num(close->dev_exact, 2),
                                          Ms(close->t_median_ms), Num(ref_ms / close->t_median_ms))
                            : fmt::format("no rank in the spec: the smallest deviation is {} (the rank-k SVD of P "
                                          "keeps P's largest gains, but at these weak lambdas P dy spreads over many "
                                          "singular directions)",
                                          Num(best_dev, 2)),
                      PassFail(close != nullptr && !(ref_ms / close->t_median_ms < 10)));
    const SolverRun* close_best = nullptr;
    for (const SolverRun& run : r.runs_best)
      if (run.options.kind == SolverKind::kLowRank && run.dev_exact <= 0.01 &&
          (!close_best || run.t_median_ms < close_best->t_median_ms))
        close_best = &run;
    if (!r.runs_best.empty())
      md << fmt::format("| (the same at the sweep's best lambdas) | {} | {} |\n",
                        close_best ? fmt::format("{}: deviation {}, {} ms ({}x the quoted peer)", close_best->label,
                                                 Num(close_best->dev_exact, 2), Ms(close_best->t_median_ms),
                                                 Num(ref_ms / close_best->t_median_ms))
                                   : std::string("no rank within 1%"),
                        PassFail(close_best != nullptr && !(ref_ms / close_best->t_median_ms < 10)));
  } else {
    md << "| low-rank: >= 10x faster than the peer with <= 1% higher RMSE than exact | no rank in the spec is within "
          "1% of the exact RMSE | **NOT met** |\n";
  }
  if (chol) {
    const double ratio = lstsq_ms / chol->t_median_ms;
    md << fmt::format("| >= 100x faster than a per-frame least-squares call from scratch (numpy.linalg.lstsq on the "
                      "stacked system) | lstsq {} ms / cholesky {} ms = {}x | {} |\n",
                      Ms(lstsq_ms), Ms(chol->t_median_ms), Num(ratio), r.peer_ran ? PassFail(ratio >= 100) : "not run");
  }
  if (b128)
    md << fmt::format("| batched replay at K = 128 reaches >= 50% of the measured GEMM throughput | dense: {:.1f} "
                      "GFLOP/s of {:.1f} = {:.0f}% ({:.0f} frames/s) | {} |\n",
                      b128->gflops, m.gemm_flops / 1e9, 100 * b128->gemm_fraction, b128->fps,
                      PassFail(b128->gemm_fraction >= 0.5));
  // Lambdas.
  const Report::Lambda *best_gcv = nullptr, *best_rmse = nullptr, *at_default = nullptr;
  for (const Report::Lambda& l : r.lambdas) {
    if (!l.point.ok) continue;
    if (!best_gcv || l.point.gcv < best_gcv->point.gcv) best_gcv = &l;
    if (!best_rmse || l.errors.rmse < best_rmse->errors.rmse) best_rmse = &l;
    if (l.point.lambda_s == model.regularization.lambda_s && l.point.lambda_r == model.regularization.lambda_r)
      at_default = &l;
  }
  std::string lambda_verdict;
  if (best_gcv && at_default) {
    const bool gcv_picks_default = best_gcv == at_default;
    const double penalty = at_default->errors.rmse / best_rmse->errors.rmse - 1;
    lambda_verdict = fmt::format(
        "GCV picks lambda_s {:g}, lambda_r {:g} (RMSE {}); the truth's best is lambda_s {:g}, lambda_r {:g} (RMSE {}); "
        "the shipped default (lambda_s {:g}, lambda_r {:g}) has RMSE {} ({:+.1f}% vs the best)",
        best_gcv->point.lambda_s, best_gcv->point.lambda_r, Num(best_gcv->errors.rmse, 4), best_rmse->point.lambda_s,
        best_rmse->point.lambda_r, Num(best_rmse->errors.rmse, 4), model.regularization.lambda_s,
        model.regularization.lambda_r, Num(at_default->errors.rmse, 4), 100 * penalty);
    const double gcv_excess = at_default->point.gcv / best_gcv->point.gcv - 1;
    const bool gcv_ties = gcv_excess <= 1e-3;
    lambda_verdict += fmt::format("; the default's GCV exceeds the minimum by {:.3f}%", 100 * gcv_excess);
    // The test set has ground truth, so the sweep's error against it (the
    // RMSE-vs-lambda plot next to the L-curve and GCV) is the direct justification; GCV
    // is the estimate a user without truth would have.
    std::string status;
    if (best_rmse == at_default) {
      status = gcv_picks_default ? "**met** (the truth's minimum and GCV's pick)"
                                 : "**met** by the truth's minimum on the rendered test set (GCV, which needs no "
                                   "truth, points elsewhere; see the plot)";
    } else {
      status = PassFail(gcv_picks_default);
      if (!gcv_picks_default && gcv_ties) status = "**met by GCV (a tie within 0.1%)**";
      if ((gcv_picks_default || gcv_ties) && penalty > 0.05) status += "; the truth disagrees";
    }
    md << fmt::format("| the default lambdas are justified by the L-curve/GCV | {} | {} |\n", lambda_verdict, status);
  } else {
    md << "| the default lambdas are justified by the L-curve/GCV | the sweep does not include the default pair | "
          "**NOT met** |\n";
  }
  int resolution_points = 0;
  for (const Report::Sweep& s : r.sweeps) resolution_points += s.in_resolution;
  md << fmt::format("| cost growth: per-frame time and memory vs env resolution and image size, fitted exponent | "
                    "{} model sizes (table below) | {} |\n\n",
                    resolution_points, PassFail(resolution_points >= 3));

  if (chol && !chol->pareto && !r.runs_best.empty()) {
    const SolverRun* bc = nullptr;
    for (const SolverRun& run : r.runs_best)
      if (run.label == "cholesky") bc = &run;
    if (bc && bc->pareto)
      md << fmt::format("Reading: at the shipped lambdas the exact solve is under-regularised for this noise level, "
                        "so approximations that regularise implicitly (a low rank, a few CG or GD iterations) score a "
                        "lower RMSE than the exact solve; at the lambdas the sweep finds best (lambda_s {:g}, lambda_r "
                        "{:g}: RMSE {} instead of {}) the exact solvers are on the front and the approximations only "
                        "approach them. Read RMSE and SSIM with care: the zero map (no estimate at all) scores RMSE "
                        "{} and SSIM {}, better than any solve, because the true differential is zero on most texels "
                        "and a sharp dark rectangle elsewhere that a regularised 32x64 estimate can only blur: both "
                        "measures reward shrinkage towards 0. The localisation error is the measure that rewards "
                        "finding the occluder.\n\n",
                        r.best_lambda_s, r.best_lambda_r, Num(bc->errors.rmse, 4), Num(chol->errors.rmse, 4),
                        Num(r.zero.rmse, 4), Num(r.zero.ssim, 3));
  }

  // ------------------------------------------------ solvers
  md << "## Solvers: error against per-frame time\n\n";
  md << "Errors on the kept texels, averaged over the differential frames: RMSE and SSIM of dx against the true "
        "differential map (image units), relative RMSE `||dx - truth|| / ||truth||`, occluder localisation (the "
        "most negative texel of the map smoothed by a 1-texel Gaussian vs the occluder's true centre direction), "
        "and the deviation from the exact solve (A^T dy in double). The scale is the least-squares factor of dx onto "
        "the truth: below 1, the estimate's amplitude is too large. Times: single thread, per frame, median and "
        "p99 over `n` solves. Floor: the bytes the solve streams per frame divided by the bandwidth; `bw` = floor / "
        "median, `gemm` = achieved flop rate / SGEMM peak. P = on the Pareto front (nothing faster has an RMSE "
        "lower by more than 1%).\n\n";
  md << "| solver | RMSE | rel RMSE (after scale fit: scale) | SSIM | loc median / max (deg) | dev. from exact | "
        "median ms | p99 ms | n | operator | floor ms | bw | gemm | P |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  md << fmt::format("| (the zero map: no estimate) | {} | {} | {} | - | - | - | - | - | - | - | - | - | |\n",
                    Num(r.zero.rmse, 4), Num(r.zero.rel_rmse, 3), Num(r.zero.ssim, 3));
  for (const SolverRun& run : r.runs)
    md << fmt::format("| {} | {} | {} ({}: {}) | {} | {} / {} | {} | {} | {} | {} | {} | {} | {:.0f}% | {:.1f}% | {} |\n",
                      run.label, Num(run.errors.rmse, 4), Num(run.errors.rel_rmse, 3),
                      Num(run.errors.rel_rmse_scaled, 3), Num(run.errors.scale, 3), Num(run.errors.ssim, 3),
                      Num(run.errors.loc_median_deg, 3), Num(run.errors.loc_max_deg, 3), Num(run.dev_exact, 2),
                      Ms(run.t_median_ms), Ms(run.t_p99_ms), run.samples, Mib(static_cast<double>(run.cost.operator_bytes)),
                      Ms(run.floor_ms), 100 * run.bandwidth_fraction, 100 * run.gemm_fraction, run.pareto ? "P" : "");
  md << "\nA `bw` above 100% means the operator (or B, for CG and GD) stayed in cache between frames: the floor "
        "counts its bytes as coming from memory. p99 includes interference from other work on the shared machine.\n";
  md << "\n![error vs time](error_vs_time.png)\n\n![deviation vs time](deviation_vs_time.png)\n\n";
  {
    const int frame = r.set.frame_index[static_cast<std::size_t>(r.set.dy.cols() / 2)];
    md << fmt::format("Maps of differential frame {} (previews, each scaled to its own 99th percentile of |value|; "
                      "blue = light blocked, red = revealed, hatched = texels the model leaves out), all of them in "
                      "`maps/`:\n\n| truth | cholesky (shipped lambdas) | cholesky (best lambdas) | lowrank_k16 | "
                      "gd_it1000 |\n|---|---|---|---|---|\n",
                      frame);
    md << fmt::format("| ![](maps/frame_{0:05d}_truth.png) | ![](maps/frame_{0:05d}_cholesky.png) | "
                      "{1} | ![](maps/frame_{0:05d}_lowrank_k16.png) | ![](maps/frame_{0:05d}_gd_it1000.png) |\n\n",
                      frame,
                      r.runs_best.empty() ? std::string("-")
                                          : fmt::format("![](maps/frame_{:05d}_best_lambda_cholesky.png)", frame));
  }
  if (!r.runs_best.empty()) {
    md << fmt::format("### The same solvers at the sweep's best lambdas (lambda_s {:g}, lambda_r {:g}, chosen by the "
                      "truth)\n\n",
                      r.best_lambda_s, r.best_lambda_r);
    md << "| solver | RMSE | rel RMSE | SSIM | loc median / max (deg) | dev. from exact | median ms | p99 ms | P |\n"
          "|---|---|---|---|---|---|---|---|---|\n";
    for (const SolverRun& run : r.runs_best)
      md << fmt::format("| {} | {} | {} | {} | {} / {} | {} | {} | {} | {} |\n", run.label, Num(run.errors.rmse, 4),
                        Num(run.errors.rel_rmse, 3), Num(run.errors.ssim, 3), Num(run.errors.loc_median_deg, 3),
                        Num(run.errors.loc_max_deg, 3), Num(run.dev_exact, 2), Ms(run.t_median_ms), Ms(run.t_p99_ms),
                        run.pareto ? "P" : "");
    md << "\n![error vs time at the best lambdas](error_vs_time_best_lambda.png)\n\n";
  }
  md << "Setup (precomputation, once per model): ";
  {
    std::vector<std::string> parts;
    for (const SolverRun& run : r.runs)
      if (run.cost.setup_seconds > 0.05) parts.push_back(fmt::format("{} {:.2f} s", run.label, run.cost.setup_seconds));
    md << (parts.empty() ? std::string("all below 0.05 s") : JoinKeys(parts))
       << " (shared parts, B^-1, P and the SVD basis, are counted where first made).\n\n";
  }

  // ------------------------------------------------ batched
  if (!r.batches.empty()) {
    md << "## Batched replay\n\nK frames solved at once (dense: one GEMM `P dY`; cholesky: `A^T dY` then two "
          "triangular solves with K right-hand sides, no backward-error check; lowrank: two GEMMs).\n\n";
    md << "| solver | K | ms per batch | ms per frame | frames/s | GFLOP/s | of SGEMM peak |\n|---|---|---|---|---|---|---|\n";
    for (const Report::Batch& b : r.batches)
      md << fmt::format("| {} | {} | {} | {} | {:.0f} | {:.1f} | {:.0f}% |\n", b.solver, b.k, Ms(b.ms_per_batch),
                        Ms(b.ms_per_frame), b.fps, b.gflops, 100 * b.gemm_fraction);
    md << fmt::format("\nBatched equals per-frame: dense K = 8 columns differ from single solves by {} (relative).\n\n",
                      Num(r.batch_vs_frame_rel, 2));
    md << "![batched fps](batched_fps.png)\n\n";
  }

  // ------------------------------------------------ peer
  md << "## The NumPy/SciPy peer (scripts/peer_solve.py)\n\n";
  if (!r.peer_ran) {
    md << r.peer_note << "\n\n";
  } else {
    auto s = [&](const std::string& k) {
      return r.peer[k] && !r.peer[k].IsNull() ? r.peer[k].as<std::string>() : std::string("-");
    };
    md << fmt::format("numpy {}, scipy {}, BLAS loaded: `{}` ({}); OPENBLAS_NUM_THREADS=1. Same exported A "
                      "(float32 widened to float64), B and frames.{}\n\n",
                      s("numpy"), s("scipy"), s("blas"), PeerBlas(r),
                      PeerBlas(r) == "OpenBLAS" ? ""
                                                : " This is not an optimised BLAS: the peer's products run several "
                                                  "times slower than with OpenBLAS (installing `libopenblas0` switches "
                                                  "Debian's libblas.so.3 alternative), so the ratios against it "
                                                  "flatter us; the acceptance list also uses the quoted OpenBLAS time.");
    md << "| peer step | ms | agreement with ours | speed ratio (peer / ours) |\n|---|---|---|---|\n";
    md << fmt::format("| form B = A^T A + regulariser (float64) | {} | B rel. diff {} | (ours: at build time) |\n",
                      Ms(PeerNumber(r, "form_B_ms")), Num(PeerNumber(r, "B_rel_diff"), 2));
    md << fmt::format("| scipy.linalg.cho_factor(B) | {} | | |\n", Ms(PeerNumber(r, "cho_factor_ms")));
    md << fmt::format("| per frame: A.T @ dy, cho_solve (the researcher's way) | {} (p99 {}) | vs exact {}, vs our "
                      "default {}, vs dense {} | cholesky {}x, dense {}x |\n",
                      Ms(peer_ms), Ms(PeerNumber(r, "researcher_ms_p99")), Num(PeerNumber(r, "researcher_vs_exact"), 2),
                      Num(PeerNumber(r, "researcher_vs_default"), 2), Num(PeerNumber(r, "researcher_vs_dense"), 2),
                      chol ? Num(peer_ms / chol->t_median_ms) : "-", dense ? Num(peer_ms / dense->t_median_ms) : "-");
    md << fmt::format("| per frame: cho_solve only | {} | | |\n", Ms(PeerNumber(r, "cho_solve_ms_median")));
    md << fmt::format("| per frame from scratch: numpy.linalg.lstsq on [A; sqrt(l_s s) D; sqrt(l_r s) I] ({} "
                      "frame(s)) | {} | vs exact {} | cholesky {}x |\n",
                      s("lstsq_frames"), Ms(lstsq_ms), Num(PeerNumber(r, "lstsq_vs_exact"), 2),
                      chol ? Num(lstsq_ms / chol->t_median_ms) : "-");
    const SolverRun* refactor = FindRun(r, "refactor");
    if (refactor)
      md << fmt::format("| (ours) refactor per frame, for comparison | {} | | lstsq / refactor {}x |\n",
                        Ms(refactor->t_median_ms), Num(lstsq_ms / refactor->t_median_ms));
    const double admm_ms = r.absolute.empty() ? NAN : r.absolute[0].ms;
    md << fmt::format("| absolute frame: scipy.optimize.nnls(L^T, L^-1 A^T y) (same objective as our ADMM) | {} | vs "
                      "our ADMM {} | ADMM {}x |\n\n",
                      Ms(PeerNumber(r, "nnls_ms")), Num(PeerNumber(r, "nnls_vs_admm"), 2), Num(PeerNumber(r, "nnls_ms") / admm_ms));
    if (r.peer["nnls_error"] && !r.peer["nnls_error"].IsNull())
      md << "NNLS: " << r.peer["nnls_error"].as<std::string>() << "\n\n";
  }

  // ------------------------------------------------ absolute
  md << "## Absolute maps (reference frame)\n\n";
  if (r.absolute.empty()) {
    md << r.absolute_note << "\n\n";
  } else {
    md << "| method | ms | RMSE | rel RMSE | SSIM | correlation | iterations |\n|---|---|---|---|---|---|---|\n";
    for (const Report::Absolute& a : r.absolute)
      md << fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", a.method, Ms(a.ms), Num(a.rmse, 4),
                        Num(a.rel_rmse, 3), Num(a.ssim, 3), Num(a.correlation, 3),
                        a.method == "nonnegative_admm" ? fmt::format("{}{}", a.iterations, a.converged ? "" : " (cap)")
                                                       : std::string("-"));
    md << "\n" << r.absolute_note << ".\n\n";
  }

  // ------------------------------------------------ lambdas
  if (!r.lambdas.empty()) {
    md << "## lambda_s and lambda_r: L-curve, GCV and the truth\n\n";
    md << "Every pair refactors B and solves all differential frames (A^T dy in double). GCV = M F ||r||^2 / (M F - "
          "F trace H)^2, H = A B^-1 A^T (uses no truth); RMSE, SSIM and localisation are against the truth (the zero "
          "map's RMSE is "
       << Num(r.zero.rmse, 4) << ").\n\n";
    md << "| lambda_s | lambda_r | residual | solution norm | trace H | GCV | RMSE | SSIM | loc median (deg) |\n"
          "|---|---|---|---|---|---|---|---|---|\n";
    for (const Report::Lambda& l : r.lambdas) {
      if (!l.point.ok) {
        md << fmt::format("| {:g} | {:g} | singular | | | | | |\n", l.point.lambda_s, l.point.lambda_r);
        continue;
      }
      const bool mark_default =
          l.point.lambda_s == model.regularization.lambda_s && l.point.lambda_r == model.regularization.lambda_r;
      md << fmt::format("| {:g}{} | {:g} | {} | {} | {:.1f} | {}{} | {}{} | {} | {} |\n", l.point.lambda_s,
                        mark_default ? " (default)" : "", l.point.lambda_r, Num(l.point.residual_norm, 4),
                        Num(l.point.solution_norm, 4), l.point.effective_parameters, Num(l.point.gcv, 4),
                        &l == best_gcv ? " **min**" : "", Num(l.errors.rmse, 4), &l == best_rmse ? " **min**" : "",
                        Num(l.errors.ssim, 3), Num(l.errors.loc_median_deg, 3));
    }
    double gcv_lo = INFINITY, gcv_hi = 0;
    for (const Report::Lambda& l : r.lambdas)
      if (l.point.ok) gcv_lo = std::min(gcv_lo, l.point.gcv), gcv_hi = std::max(gcv_hi, l.point.gcv);
    md << fmt::format("\nGCV varies by {:.1f}% over the whole grid: the residual is dominated by what no lambda "
                      "removes (sensor noise and the model's mismatch with the path-traced frames: interreflections, "
                      "transport discretisation), so GCV discriminates weakly; the RMSE against the truth varies by "
                      "a factor {:.0f}.\n",
                      100 * (gcv_hi / gcv_lo - 1), best_rmse ? [&] {
                        double hi = 0;
                        for (const Report::Lambda& l : r.lambdas)
                          if (l.point.ok) hi = std::max(hi, l.errors.rmse);
                        return hi / best_rmse->errors.rmse;
                      }()
                                                        : NAN);
    md << "\n![L-curve](lambda_lcurve.png)\n\n![GCV](lambda_gcv.png)\n\n![RMSE vs lambda](lambda_rmse.png)\n\n";
    if (best_gcv && at_default && best_rmse) {
      const double gcv_excess = at_default->point.gcv / best_gcv->point.gcv - 1;
      md << "**Choice** (the report does not change scenes/demo/scene.yaml): " << lambda_verdict << ". ";
      if (best_rmse == at_default) {
        md << "The shipped defaults are the truth's minimum over the grid on these path-traced frames. ";
        if (gcv_excess <= 1e-3)
          md << "GCV, which needs no truth, cannot tell them from its own minimum. ";
        else
          md << fmt::format("GCV, which needs no truth, prefers lambda_s {:g}, lambda_r {:g}: on this scene it "
                            "under-regularises (its pick has RMSE {}). ",
                            best_gcv->point.lambda_s, best_gcv->point.lambda_r, Num(best_gcv->errors.rmse, 4));
        md << "umbrad solves at weaker lambdas of its own (daemon/config.h `regularization`), because its matched "
              "filter and temporal filter smooth after the solve; README.md has the replay figures behind that.";
      } else {
        if (gcv_excess <= 1e-3)
          md << "GCV cannot tell the shipped defaults from its minimum, so by GCV the defaults stand. ";
        else
          md << fmt::format("GCV prefers lambda_s {:g}, lambda_r {:g}. ", best_gcv->point.lambda_s,
                            best_gcv->point.lambda_r);
        md << fmt::format("Against the truth lambda_s {:g}, lambda_r {:g} is better (RMSE {} vs {}, SSIM {} vs {}, "
                          "localisation median {} vs {} deg): consider shipping it and re-run this report.",
                          best_rmse->point.lambda_s, best_rmse->point.lambda_r, Num(best_rmse->errors.rmse, 4),
                          Num(at_default->errors.rmse, 4), Num(best_rmse->errors.ssim, 3),
                          Num(at_default->errors.ssim, 3), Num(best_rmse->errors.loc_median_deg, 3),
                          Num(at_default->errors.loc_median_deg, 3));
      }
      md << "\n\n";
    }
  }

  // ------------------------------------------------ sweeps
  if (!r.sweeps.empty()) {
    md << "## Cost and error vs model size and transport samples\n\n";
    md << "Same frames and noise; each model's truth is the test set's truth averaged onto its grid.\n\n";
    md << "| scene | env | image | spt | N | M | RMSE | SSIM | loc median (deg) | cholesky ms (p99) | dense ms (p99) | "
          "A | P | model file arrays | build s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const Report::Sweep& s : r.sweeps)
      md << fmt::format("| {} | {}x{} | {}x{} | {} | {} | {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {} | {} | {} |\n",
                        s.scene, s.env_h, s.env_w, s.image_w, s.image_h, s.spt, s.kept_texels, s.kept_pixels,
                        Num(s.cholesky.rmse, 4), Num(s.cholesky.ssim, 3), Num(s.cholesky.loc_median_deg, 3),
                        Ms(s.t_cholesky_ms), Ms(s.t_cholesky_p99), Ms(s.t_dense_ms), Ms(s.t_dense_p99), Mib(s.a_bytes),
                        Mib(s.p_bytes), Mib(s.model_bytes), s.build_seconds > 0 ? fmt::format("{:.0f}", s.build_seconds)
                                                                                  : std::string("cached"));
    std::vector<double> size, tc, td, mem;
    for (const Report::Sweep& s : r.sweeps)
      if (s.in_resolution) {
        size.push_back(static_cast<double>(s.kept_texels) * s.kept_pixels);
        tc.push_back(s.t_cholesky_ms);
        td.push_back(s.t_dense_ms);
        mem.push_back(s.model_bytes);
      }
    if (size.size() >= 2)
      md << fmt::format("\nFitted exponents over the resolution sweep (log-log least squares in M x N): cholesky "
                        "time ~ (MN)^{:.2f}, dense time ~ (MN)^{:.2f}, model memory ~ (MN)^{:.2f}. A per-frame solve "
                        "streams an M x N operator, so 1.0 is the expectation where it comes from memory; operators "
                        "small enough to stay in cache run faster than that, and the Cholesky solve's N^2 part (L "
                        "and, for the backward-error check, B) dominates at small M.\n\n",
                        LogSlope(size, tc), LogSlope(size, td), LogSlope(size, mem));
    // Per axis: exponents between models that share the other dimension.
    std::vector<std::string> axis;
    for (int by_pixels = 0; by_pixels < 2; ++by_pixels) {
      std::map<int, std::vector<const Report::Sweep*>> groups;
      for (const Report::Sweep& s : r.sweeps)
        if (s.in_resolution) groups[by_pixels ? s.kept_texels : s.kept_pixels].push_back(&s);
      for (const auto& [fixed, list] : groups) {
        if (list.size() < 2) continue;
        std::vector<double> x, c, d, b;
        for (const Report::Sweep* s : list) {
          x.push_back(by_pixels ? s->kept_pixels : s->kept_texels);
          c.push_back(s->t_cholesky_ms);
          d.push_back(s->t_dense_ms);
          b.push_back(s->model_bytes);
        }
        axis.push_back(fmt::format("at {} = {}: cholesky ~ {}^{:.2f}, dense ~ {}^{:.2f}, memory ~ {}^{:.2f}",
                                   by_pixels ? "N" : "M", fixed, by_pixels ? "M" : "N", LogSlope(x, c),
                                   by_pixels ? "M" : "N", LogSlope(x, d), by_pixels ? "M" : "N", LogSlope(x, b)));
      }
    }
    if (!axis.empty()) {
      md << "Per axis (models sharing the other dimension):\n\n";
      for (const std::string& a : axis) md << "- " << a << "\n";
      md << "\n";
    }
    md << "![error vs resolution](error_vs_resolution.png)\n\n![cost vs size](cost_vs_size.png)\n\n"
          "![error vs samples](error_vs_samples.png)\n\n";
  }
  if (!r.snr.empty()) {
    md << "## SSIM vs SNR (sensor noise sweep)\n\nShot noise (Poisson, photons at full scale) and Gaussian read "
          "noise applied to the same linear renders; SNR = 10 log10(sum y^2 / sum noise^2) over kept model pixels "
          "(after area-averaging to the model resolution); the differential SNR uses dy instead of y. Solved with the "
          "dense operator.\n\n";
    md << "| photons | read noise | image SNR (dB) | differential SNR (dB) | SSIM | RMSE | rel RMSE (after scale fit: "
          "scale) | loc median (deg) |\n|---|---|---|---|---|---|---|---|\n";
    for (const Report::Snr& s : r.snr)
      md << fmt::format("| {:g} | {:g} | {} | {} | {} | {} | {} ({}: {}) | {} |\n", s.level.photons_per_unit,
                        s.level.read_noise, Num(s.snr_image_db, 3), Num(s.snr_diff_db, 3), Num(s.ssim, 3),
                        Num(s.rmse, 4), Num(s.rel_rmse, 3), Num(s.rel_rmse_scaled, 3), Num(s.scale, 3),
                        Num(s.loc_median, 3));
    md << "\n![SSIM vs SNR](ssim_vs_snr.png)\n\n";
  }
  md << "## Limits of this run\n\n";
  md << "- One test set: " << r.set.dy.cols()
     << " differential frames of one distant occluder under one HDRI; errors are means over those frames, so "
        "differences below about 1% are not resolved (the Pareto tolerance).\n";
  md << "- Timings are single-threaded medians on a shared 2-core machine; other jobs running at the same time move "
        "them by tens of percent between runs (compare p99).\n";
  md << "- The sensor noise is applied by the report to noise-free linear renders (same sensor model as `umbra "
        "render`), without quantisation.\n";
  bool has64 = false;
  for (const Report::Sweep& s : r.sweeps) has64 = has64 || s.env_h >= 64;
  if (!has64)
    md << "- No 64x128 env model: the test set's truth is 32x64 (a finer model needs frames rendered with a finer "
          "scene), and its transport (~4400 kept texels, A ~280 MiB) would take minutes to build here.\n";
  if (!r.peer_ran) md << "- The NumPy/SciPy peer did not run: " << r.peer_note << "\n";
  md << "\n";
  return md.str();
}

}  // namespace

int RunReport(const ReportOptions& options) {
  const auto started = Clock::now();
  Report r;
  r.spec = LoadReportSpec(options.spec);
  r.out_dir = options.output_dir;
  fs::create_directories(fs::path(r.out_dir) / "peer");
  r.recording = LoadRecording(r.spec);
  // Every model first (the transport build is parallel), then one thread.
  std::vector<std::unique_ptr<LoadedModel>> models;
  std::map<std::string, const LoadedModel*> by_path;
  auto get = [&](const std::string& path) {
    const std::string key = fs::weakly_canonical(path).string();
    if (!by_path.count(key)) {
      models.push_back(std::make_unique<LoadedModel>(GetModel(r.spec, path, options.quiet)));
      by_path[key] = models.back().get();
    }
    return by_path[key];
  };
  r.main = get(r.spec.scene);
  std::vector<const LoadedModel*> sweep_models;
  for (const auto* list : {&r.spec.resolution_sweep, &r.spec.samples_sweep})
    for (const std::string& p : *list) {
      const LoadedModel* lm = get(p);
      if (std::find(sweep_models.begin(), sweep_models.end(), lm) == sweep_models.end()) sweep_models.push_back(lm);
    }
  // The sweep bookkeeping compares scene paths as given in the spec.
  for (auto& m : models)
    for (const auto* list : {&r.spec.resolution_sweep, &r.spec.samples_sweep})
      for (const std::string& p : *list)
        if (fs::weakly_canonical(p) == fs::weakly_canonical(m->scene_path)) m->scene_path = p;

  tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  const Model& model = r.main->model;
  Log()->info("report: measuring the machine");
  r.machine = MeasureMachine(model);
  r.set = MakeTestSet(model, r.recording, r.spec, r.spec.sensor, r.spec.sensor_seed, r.main->scene_path);

  SolverFactory factory(model);
  std::vector<SolverOptions> settings = r.spec.SolverSettings();
  if (std::none_of(settings.begin(), settings.end(),
                   [](const SolverOptions& o) { return o.kind == SolverKind::kCholeskyDouble; })) {
    SolverOptions o;
    o.kind = SolverKind::kCholeskyDouble;
    settings.insert(settings.begin(), o);
  }
  r.runs = CompareSolvers(model, r.set, settings, r.spec, r.machine, &factory, &r.dx_exact);
  r.zero = Errors(model, r.set, Eigen::MatrixXd::Zero(model.kept_texels(), r.set.dy.cols()));
  WriteExampleMaps(r, model, r.runs, "");
  Log()->info("report: batched replay");
  RunBatches(&r, &factory);
  Log()->info("report: lambda sweep");
  RunLambdaSweep(&r);
  if (r.spec.lambda_compare_solvers) {
    // The same comparison at the sweep's best lambdas by the truth: is the
    // exact solve dominated because of the solver or because of the lambdas?
    const Report::Lambda* best = nullptr;
    for (const Report::Lambda& l : r.lambdas)
      if (l.point.ok && (!best || l.errors.rmse < best->errors.rmse)) best = &l;
    if (best) {
      r.best_lambda_s = best->point.lambda_s;
      r.best_lambda_r = best->point.lambda_r;
      r.best_model = std::make_unique<Model>(model);
      r.best_model->regularization = Regularization{r.best_lambda_s, r.best_lambda_r};
      for (std::size_t g = 0; g < r.best_model->systems.size(); ++g)
        r.best_model->systems[g] =
            BuildChannelSystem(model.transport.A[g], model.transport.grid, model.transport.kept_texels,
                               r.best_model->regularization, "model at the best lambdas");
      Log()->info("report: solvers again at lambda_s {:g}, lambda_r {:g}", r.best_lambda_s, r.best_lambda_r);
      SolverFactory best_factory(*r.best_model);
      Eigen::MatrixXd exact;
      r.runs_best = CompareSolvers(*r.best_model, r.set, settings, r.spec, r.machine, &best_factory, &exact);
      WriteExampleMaps(r, *r.best_model, r.runs_best, "best_lambda_");
      for (SolverRun& run : r.runs_best) run.dx.resize(0, 0);
    }
  }
  ExportForPeer(r);
  Log()->info("report: absolute maps");
  RunAbsolute(&r);
  for (SolverRun& run : r.runs) run.dx.resize(0, 0);
  RunPeer(&r, options.skip_peer);
  Log()->info("report: sweeps");
  RunSweeps(&r, sweep_models);
  Log()->info("report: noise sweep");
  RunSnr(&r);
  r.total_seconds = Seconds(started, Clock::now());
  WritePlots(r);
  WriteCsv(r);
  const std::string summary = SummaryMarkdown(r);
  WriteText((fs::path(r.out_dir) / "summary.md").string(), summary);
  if (!options.docs_dir.empty()) {
    const fs::path docs(options.docs_dir), images = fs::path(options.docs_dir) / "benchmarks";
    fs::create_directories(images);
    for (const auto& entry : fs::directory_iterator(r.out_dir))
      if (entry.path().extension() == ".png")
        fs::copy_file(entry.path(), images / entry.path().filename(), fs::copy_options::overwrite_existing);
    fs::create_directories(images / "maps");
    for (const auto& entry : fs::directory_iterator(fs::path(r.out_dir) / "maps"))
      if (entry.path().extension() == ".png")
        fs::copy_file(entry.path(), images / "maps" / entry.path().filename(), fs::copy_options::overwrite_existing);
    std::string body = summary;
    for (std::size_t at = 0; (at = body.find("](", at)) != std::string::npos; at += 2)
      if (body.find(".png)", at) == body.find(')', at) - 4)
        body.insert(at + 2, "benchmarks/");
    body.replace(0, body.find('\n'), "## The latest run");
    const std::string header = fmt::format(
        "# Benchmarks: error against run time\n\n"
        "Generated by `umbra report` (cli/report.h); do not edit by hand. Regenerate with one command "
        "from the repository root (renders the test set first if `out/report-frames/` is missing, about 45 s; "
        "builds the sweep models into `out/report-models/` the first time, about 1-2 min; the report itself takes "
        "about 2 min):\n\n"
        "```\nbash scripts/make_report_frames.sh && build/cli/umbra report scenes/report/report.yaml -o out/report "
        "--docs docs\n```\n\n"
        "`out/report/` then holds `results.csv` (every measurement, one per line: section, name, param, metric, "
        "value), `summary.md` (this text), the plots, `maps/` and `peer/` (the matrices handed to "
        "`scripts/peer_solve.py` and its JSON). The spec `scenes/report/report.yaml` lists every solver setting, "
        "sweep and noise level; `scenes/report/occluder.yaml` is the test sequence.\n\n"
        "Machine: `{}` (lscpu model name), {} cores, measured single-threaded; peak figures below are this run's.\n\n",
        r.machine.cpu, std::thread::hardware_concurrency());
    WriteText((docs / "BENCHMARKS.md").string(), header + body);
  }
  std::printf("wrote %s/summary.md, results.csv and plots in %.0f s\n", r.out_dir.c_str(), r.total_seconds);
  return 0;
}

}  // namespace umbra
