#include "cli/replay.h"

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "daemon/pipeline.h"
#include "daemon/source.h"
#include "estimator/conventions.h"
#include "estimator/limits.h"
#include "io/atomic_file.h"
#include "io/image_codec.h"
#include "io/bounded_read.h"
#include "io/recording.h"

namespace umbra {
namespace fs = std::filesystem;
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

double WrapDeg(double a) {
  a = std::fmod(a + 180.0, 360.0);
  if (a < 0) a += 360.0;
  return a - 180.0;
}

// A truth value that is not a number, already naming FILE:LINE.
struct TruthValueError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct Truth {
  bool known = false;    // a truth file exists for the frame
  bool present = false;  // an occluder is there
  double azimuth_deg = 0, elevation_deg = 0;
  bool has_position = false;  // a walking occluder's ground position (occluder.position_m)
  double x_m = 0, y_m = 0;
};

// Frame i's ground truth (its file of the recording's per_frame pattern), or unknown.
Truth LoadTruthOf(const std::string& recording_dir, const RecordingInfo& info, long i) {
  Truth t;
  if (recording_dir.empty() || info.ground_truth.per_frame.empty() || i < 0 || i > INT_MAX) return t;
  const fs::path p = fs::path(recording_dir) / FormatFramePattern(info.ground_truth.per_frame, static_cast<int>(i));
  if (!fs::exists(p)) return t;
  try {
    CheckRegularFileSize(p.string(), limits::kMaxYamlFileBytes, "ground truth file");
    const YAML::Node n = YAML::LoadFile(p.string());
    t.known = true;
    const YAML::Node o = n["occluder"];
    if (o && o.IsMap() && o["azimuth_deg"]) {
      t.present = true;
      // A NaN (.nan) or infinite truth value would go into frames.csv as if measured.
      auto finite = [&](const YAML::Node& node, const char* key) {
        const double v = node.as<double>();
        if (!std::isfinite(v))
          throw TruthValueError(fmt::format("{}:{}: occluder.{}: not a finite number", p.string(),
                                               node.Mark().line + 1, key));
        return v;
      };
      t.azimuth_deg = finite(o["azimuth_deg"], "azimuth_deg");
      t.elevation_deg = o["elevation_centre_deg"]    ? finite(o["elevation_centre_deg"], "elevation_centre_deg")
                        : o["elevation_deg"].IsSequence() ? 0.0
                                                          : finite(o["elevation_deg"], "elevation_deg");
      if (const YAML::Node pos = o["position_m"]; pos && pos.IsSequence() && pos.size() >= 2) {
        t.has_position = true;
        t.x_m = finite(pos[0], "position_m");
        t.y_m = finite(pos[1], "position_m");
      }
    }
  } catch (const TruthValueError&) {
    throw;  // already names the file and line
  } catch (const std::exception& e) {
    throw std::runtime_error("ground truth '" + p.string() + "': " + e.what());
  }
  return t;
}

CameraConfig ResolveCamera(const ReplayOptions& o) {
  DaemonConfig config;
  bool is_config = false;
  const std::string ext = fs::path(o.model_or_config).extension().string();
  if (ext == ".yaml" || ext == ".yml") {
    YAML::Node root;
    try {
      CheckRegularFileSize(o.model_or_config, limits::kMaxYamlFileBytes, "configuration file");
      root = YAML::LoadFile(o.model_or_config);
    } catch (const std::exception& e) {
      throw std::runtime_error("'" + o.model_or_config + "': " + e.what());
    }
    is_config = root.IsMap() && root["cameras"];
  }
  if (is_config) {
    config = LoadDaemonConfig(o.model_or_config);
  } else {
    config = ConfigForReplay(o.model_or_config, o.recording);
  }
  const CameraConfig* chosen = &config.cameras.front();
  if (!o.camera.empty()) {
    auto it = std::find_if(config.cameras.begin(), config.cameras.end(),
                           [&](const CameraConfig& c) { return c.name == o.camera; });
    if (it == config.cameras.end())
      throw std::runtime_error("'" + o.model_or_config + "' has no camera named '" + o.camera + "'");
    chosen = &*it;
  }
  CameraConfig c = *chosen;
  c.source = o.recording;
  c.realtime = o.realtime;
  c.loop = false;
  if (c.albedo.refresh) {
    // A replay judges one model; umbrad's refreshed one is not this run's to make or load.
    Log()->info("camera '{}': albedo.refresh is umbrad's; the replay uses the configured model as it is", c.name);
    c.albedo.refresh = false;
  }
  if (o.fps > 0) c.fps = o.fps;
  if (!o.filter.empty()) {
    if (!ParseFilterKind(o.filter, &c.filter.kind))
      throw std::invalid_argument("--filter must be none, mean or kalman, not '" + o.filter + "'");
  }
  if (o.lambdas == "scene") {
    c.lambda_s = c.lambda_r = -1;  // LoadOrBuildModel keeps the model's
  } else if (!o.lambdas.empty()) {
    double ls = -1, lr = -1;
    char tail = 0;
    if (std::sscanf(o.lambdas.c_str(), "%lf,%lf%c", &ls, &lr, &tail) != 2 || !(ls >= 0) || !(lr >= 0) ||
        !std::isfinite(ls) || !std::isfinite(lr) || (ls == 0 && lr == 0))
      throw std::invalid_argument("--lambdas must be 'scene' or LAMBDA_S,LAMBDA_R (finite, >= 0, not both 0), not '" +
                                  o.lambdas + "'");
    c.lambda_s = ls;
    c.lambda_r = lr;
  }
  return c;
}

std::string Num(double v, int precision = 3) {
  if (!std::isfinite(v)) return "";
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

// What tracking.png draws of each frame (FrameScorer keeps them): a point
// of the azimuth panel (NaN: nothing to draw) ...
struct PlotFrame {
  float single_az = std::numeric_limits<float>::quiet_NaN();  // a blocked single-frame peak
  float event_az = std::numeric_limits<float>::quiet_NaN();   // the frame's best event
  float truth_az = std::numeric_limits<float>::quiet_NaN();   // an occluder's truth
};
// ... and of the ground panel: a near fit or a truth position.
struct GroundPoint {
  float x_m, y_m;
  bool flag;  // near fit: taken as near; truth: an occluder is there
};

// The ground seen from above (+X right, +Y up, the origin a cross): the
// truth's path (green) and the near fits (red: taken as near; grey: fitted,
// not taken), into the panel at (x0, 0) of side `side` pixels.
void DrawGroundPanel(cv::Mat* img, int x0, int side, const std::vector<GroundPoint>& near_fits,
                     const std::vector<GroundPoint>& truth_positions) {
  double reach = 3;
  for (const GroundPoint& g : near_fits) reach = std::max(reach, std::hypot(double{g.x_m}, double{g.y_m}));
  for (const GroundPoint& g : truth_positions) reach = std::max(reach, std::hypot(double{g.x_m}, double{g.y_m}));
  reach = std::min(reach * 1.1, 15.0);
  const int margin = 30, span = side - 2 * margin;
  auto P = [&](double x, double y) {
    return cv::Point(x0 + margin + static_cast<int>(span * (0.5 + 0.5 * std::clamp(x / reach, -1.0, 1.0))),
                     margin + static_cast<int>(span * (0.5 - 0.5 * std::clamp(y / reach, -1.0, 1.0))));
  };
  cv::rectangle(*img, P(-reach, reach), P(reach, -reach), cv::Scalar(200, 200, 200), 1);
  for (int m = 1; m <= static_cast<int>(reach); ++m)
    cv::circle(*img, P(0, 0), static_cast<int>(span * 0.5 * m / reach), cv::Scalar(235, 235, 235), 1);
  cv::line(*img, P(-0.15 * reach, 0), P(0.15 * reach, 0), cv::Scalar(120, 120, 120), 1);
  cv::line(*img, P(0, -0.15 * reach), P(0, 0.15 * reach), cv::Scalar(120, 120, 120), 1);
  for (const GroundPoint& g : truth_positions)
    if (g.flag) cv::circle(*img, P(g.x_m, g.y_m), 2, cv::Scalar(0, 140, 0), -1);
  for (const GroundPoint& g : near_fits)
    cv::circle(*img, P(g.x_m, g.y_m), g.flag ? 3 : 2, g.flag ? cv::Scalar(0, 0, 220) : cv::Scalar(170, 170, 170), -1);
  cv::putText(*img, "ground from above, rings 1 m", {x0 + 5, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  cv::putText(*img, "green = truth, red = near fit taken, grey = not taken", {x0 + 5, side - 8},
              cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  cv::putText(*img, "+X", {x0 + side - margin + 3, margin + span / 2 + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
              cv::Scalar(80, 80, 80), 1);
  cv::putText(*img, "+Y", {x0 + margin + span / 2 + 4, margin + 12}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
              cv::Scalar(80, 80, 80), 1);
}

void DrawTracking(const std::string& path, const std::vector<PlotFrame>& plots,
                  const std::vector<GroundPoint>& near_fits, const std::vector<GroundPoint>& truth_positions,
                  double tolerance) {
  const int w = 900, h = 420, left = 60, right = 20, top = 30, bottom = 50;
  // A top-down panel beside the azimuth plot when there is anything on the ground to show.
  const bool ground = !near_fits.empty() || !truth_positions.empty();
  cv::Mat img(h, ground ? w + h : w, CV_8UC3, cv::Scalar(255, 255, 255));
  if (ground) DrawGroundPanel(&img, w, h, near_fits, truth_positions);
  const long n = static_cast<long>(plots.size());
  auto X = [&](long i) { return left + static_cast<int>((w - left - right) * (n > 1 ? double(i) / (n - 1) : 0.5)); };
  auto Y = [&](double az) { return top + static_cast<int>((h - top - bottom) * (180.0 - WrapDeg(az)) / 360.0); };
  for (int a = -180; a <= 180; a += 45) {
    cv::line(img, {left, Y(a)}, {w - right, Y(a)}, cv::Scalar(225, 225, 225), 1);
    cv::putText(img, std::to_string(a), {5, Y(a) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(80, 80, 80), 1);
  }
  for (long i = 0; i < n; ++i) {
    const PlotFrame& f = plots[static_cast<size_t>(i)];
    if (std::isfinite(f.single_az)) cv::circle(img, {X(i), Y(f.single_az)}, 2, cv::Scalar(170, 170, 170), -1);
    if (std::isfinite(f.truth_az)) {
      cv::line(img, {X(i), Y(f.truth_az - tolerance)}, {X(i), Y(f.truth_az + tolerance)}, cv::Scalar(160, 220, 160), 3);
      cv::circle(img, {X(i), Y(f.truth_az)}, 2, cv::Scalar(0, 140, 0), -1);
    }
    if (std::isfinite(f.event_az)) cv::circle(img, {X(i), Y(f.event_az)}, 3, cv::Scalar(0, 0, 220), -1);
  }
  cv::putText(img, "azimuth (deg) vs frame: green = truth +/- tolerance, red = event, grey = single-frame peak",
              {left, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "frame 0", {left, h - 20}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "frame " + std::to_string(std::max(0L, n - 1)), {w - right - 70, h - 20}, cv::FONT_HERSHEY_SIMPLEX,
              0.4, cv::Scalar(0, 0, 0), 1);
  const std::vector<std::uint8_t> bytes = EncodePng(img, path);
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = p / 100 * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - i;
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

}  // namespace

namespace {

// A fresh event log per replay: an old one in DIR is kept under a new name, never overwritten.
void KeepOldEventLog(const std::string& out) {
  const fs::path log_path = fs::path(out) / "events.jsonl";
  if (fs::exists(log_path)) {
    int k = 1;
    while (fs::exists(fs::path(out) / ("events." + std::to_string(k) + ".jsonl"))) ++k;
    fs::rename(log_path, fs::path(out) / ("events." + std::to_string(k) + ".jsonl"));
  }
}

// Scores the frames against the ground truth as the pipeline reports them
// (counts into the summary, the azimuth errors and the timings), writes
// frames.csv a line at a time and keeps what tracking.png draws: a few
// numbers per frame, so that a replay of a day of video holds no list of
// its frames' results.
class FrameScorer {
 public:
  FrameScorer(std::string recording_dir, RecordingInfo info, double tolerance_deg, fs::path csv_path,
              ReplaySummary* s, long min_frames, double fps, const double* latency_s)
      : recording_dir_(std::move(recording_dir)), info_(std::move(info)), tolerance_deg_(tolerance_deg),
        csv_path_(std::move(csv_path)), tmp_path_(csv_path_.string() + ".tmp"), s_(s), min_frames_(min_frames),
        fps_(fps), latency_s_(latency_s) {
    CheckWritableRegularPath(csv_path_.string());
    std::error_code ec;
    fs::remove(tmp_path_, ec);
    csv_.open(tmp_path_, std::ios::binary | std::ios::trunc);
    if (!csv_) throw std::runtime_error("cannot write '" + tmp_path_ + "'");
    csv_ << "frame,time_s,kind,gain,excluded_pixels,solve_ms,total_ms,blobs,peak_azimuth_deg,peak_elevation_deg,peak_score,"
           "single_azimuth_deg,single_elevation_deg,single_score,event_id,event_azimuth_deg,event_elevation_deg,"
           "truth_azimuth_deg,truth_elevation_deg,error_deg,residual_q_dy,residual_q_r,residual_region_ratio,explained,"
           "unexplained,batched,near_fitted,near,near_x_m,near_y_m,near_distance_m,near_azimuth_deg,near_z,"
           "near_z_distant,near_log_lr,near_amplitude,near_ms,coarse_blobs,peak_scale_deg,gain_ambiguous_blobs\n";
  }

  // A replay that failed leaves no frames.csv.tmp behind.
  ~FrameScorer() {
    if (finished_) return;
    csv_.close();
    std::error_code ec;
    fs::remove(tmp_path_, ec);
  }
  FrameScorer(const FrameScorer&) = delete;
  FrameScorer& operator=(const FrameScorer&) = delete;

  void Add(const FrameResult& r) {
    ++s_->frames;
    // The settling time after an occluder appears: the event's min_frames and the filter's latency.
    const long settle = min_frames_ + static_cast<long>(std::ceil(*latency_s_ * fps_));
    PlotFrame plot;
    if (r.single_peak && r.single_peak->sign < 0) plot.single_az = static_cast<float>(r.single_peak->azimuth_deg);
    if (r.near_fitted) near_fits.push_back({static_cast<float>(r.near_x_m), static_cast<float>(r.near_y_m), r.near});
    const long i = r.index;
    if (r.kind == FrameResult::Kind::kSolved) {
      ++s_->solved;
      if (r.batched) ++s_->batched;
      solve.push_back(r.solve_ms);
      total.push_back(r.total_ms);
    } else if (r.kind == FrameResult::Kind::kReference) {
      ++s_->reference;
    } else {
      ++s_->invalid;
    }
    const Truth t = LoadTruthOf(recording_dir_, info_, i);
    // The event at this frame closest to the truth (or the strongest, without truth).
    const TrackEvent* best = nullptr;
    double best_err = 1e9;
    for (const TrackEvent& e : r.events) {
      if (e.type == TrackEvent::Type::kStart) {
        ++s_->events;
        if (t.known && !t.present) ++s_->false_alarm_events;
      }
      if (e.type == TrackEvent::Type::kEnd) continue;
      const double err = t.present ? std::fabs(WrapDeg(e.blob.azimuth_deg - t.azimuth_deg)) : -e.blob.score;
      if (!best || err < best_err) {
        best = &e;
        best_err = err;
      }
    }
    if (best) {
      ++s_->event_frames;
      plot.event_az = static_cast<float>(best->blob.azimuth_deg);
    }
    if (t.known) ++s_->truth_frames;
    if (t.present) {
      ++s_->present_frames;
      if (first_present_ < 0) first_present_ = i;
    } else {
      first_present_ = -1;
      if (t.known) {
        ++s_->absent_frames;
        if (best) ++s_->false_alarm_frames;
      }
    }
    if (r.near) {
      ++s_->near_frames;
      if (t.present && t.has_position) {
        const double d = std::hypot(t.x_m, t.y_m);
        if (d > 0) near_distance_errors.push_back(100 * std::fabs(r.near_distance_m - d) / d);
        near_azimuth_errors.push_back(std::fabs(WrapDeg(r.near_azimuth_deg - std::atan2(t.y_m, t.x_m) * 180 / kPi)));
      }
    }
    const bool detectable = t.present && first_present_ >= 0 && i - first_present_ >= settle &&
                            r.kind == FrameResult::Kind::kSolved;
    double err = std::numeric_limits<double>::quiet_NaN();
    if (detectable) {
      ++s_->detectable_frames;
      if (best) {
        err = best_err;
        errors.push_back(err);
        if (err <= tolerance_deg_) ++s_->tracked_frames;
      }
      if (r.single_peak && r.single_peak->sign < 0 &&
          std::fabs(WrapDeg(r.single_peak->azimuth_deg - t.azimuth_deg)) <= tolerance_deg_)
        ++s_->single_localised_frames;
    }
    static const char* kKinds[] = {"invalid", "reference", "solved", "failed"};
    csv_ << i << ',' << Num(r.timestamp_s, 4) << ',' << kKinds[static_cast<int>(r.kind)] << ',' << Num(r.gain, 5)
        << ',' << r.excluded_pixels << ',' << Num(r.solve_ms) << ',' << Num(r.total_ms) << ',' << r.blobs << ','
        << (r.filtered_peak ? Num(r.filtered_peak->azimuth_deg, 2) : "") << ','
        << (r.filtered_peak ? Num(r.filtered_peak->elevation_deg, 2) : "") << ','
        << (r.filtered_peak ? Num(r.filtered_peak->score, 2) : "") << ','
        << (r.single_peak ? Num(r.single_peak->azimuth_deg, 2) : "") << ','
        << (r.single_peak ? Num(r.single_peak->elevation_deg, 2) : "") << ','
        << (r.single_peak ? Num(r.single_peak->score, 2) : "") << ',' << (best ? std::to_string(best->id) : "") << ','
        << (best ? Num(best->blob.azimuth_deg, 2) : "") << ',' << (best ? Num(best->blob.elevation_deg, 2) : "")
        << ',' << (t.present ? Num(t.azimuth_deg, 2) : "") << ',' << (t.present ? Num(t.elevation_deg, 2) : "")
        << ',' << Num(err, 2) << ',' << Num(r.residual_q_dy, 4) << ','
        << (r.residual_tested ? Num(r.residual_q_r, 4) : "") << ','
        << (r.unexplained ? Num(r.residual_region_ratio, 4) : "") << ','
        << (r.unexplained ? Num(r.residual_explained, 3) : "") << ',' << (r.unexplained ? 1 : 0) << ','
        << (r.batched ? 1 : 0) << ',' << (r.near_fitted ? 1 : 0) << ',' << (r.near ? 1 : 0);
    if (r.near_fitted) {
      csv_ << ',' << Num(r.near_x_m, 3) << ',' << Num(r.near_y_m, 3) << ',' << Num(r.near_distance_m, 3) << ','
          << Num(r.near_azimuth_deg, 2) << ',' << Num(r.near_z, 2) << ',' << Num(r.near_z_distant, 2) << ','
          << Num(r.near_log_lr, 2) << ',' << Num(r.near_amplitude, 3) << ',' << Num(r.near_ms, 1);
    } else {
      csv_ << ",,,,,,,,,";
    }
    csv_ << ',' << r.coarse_blobs << ','
        << (r.filtered_peak && r.filtered_peak->scale_deg > 0 ? Num(r.filtered_peak->scale_deg, 1) : "") << ','
        << r.gain_ambiguous_blobs << '\n';
    if (t.present) plot.truth_az = static_cast<float>(t.azimuth_deg);
    if (t.has_position) truth_positions.push_back({static_cast<float>(t.x_m), static_cast<float>(t.y_m), t.present});
    plots.push_back(plot);
  }

  // frames.csv into place (written through PATH.tmp, like every other
  // output); throws naming it on a write failure (a full disk).
  void Finish() {
    csv_.flush();
    const bool ok = csv_.good();
    csv_.close();
    if (!ok || csv_.fail()) {
      std::error_code ec;
      fs::remove(tmp_path_, ec);
      throw std::runtime_error("cannot write '" + csv_path_.string() + "' (disk full?)");
    }
    fs::rename(tmp_path_, csv_path_);
    finished_ = true;
  }

  std::vector<PlotFrame> plots;
  std::vector<GroundPoint> near_fits, truth_positions;
  std::vector<double> errors, solve, total, near_distance_errors, near_azimuth_errors;

 private:
  std::string recording_dir_;
  RecordingInfo info_;
  double tolerance_deg_;
  fs::path csv_path_;
  std::string tmp_path_;
  ReplaySummary* s_;
  long min_frames_;
  double fps_;
  const double* latency_s_;
  long first_present_ = -1;
  std::ofstream csv_;
  bool finished_ = false;
};

// summary.json: the replay's settings and every figure of the summary.
void WriteSummaryJson(const ReplayOptions& o, const CameraConfig& camera, const Regularization& solved_at,
                      const ReplaySummary& s) {
  const std::string out = o.output_dir;
  std::ostringstream json;
  json << "{\"recording\": \"" << o.recording << "\", \"camera\": \"" << camera.name << "\", \"filter\": \""
       << FilterKindName(camera.filter.kind) << "\", \"lambda_s\": " << solved_at.lambda_s << ", \"lambda_r\": " << solved_at.lambda_r
       << ", \"frames\": " << s.frames << ", \"solved\": " << s.solved << ", \"batched\": " << s.batched
       << ", \"batch_frames\": " << o.batch_frames
       << ", \"reference\": " << s.reference << ", \"invalid\": " << s.invalid << ", \"events\": " << s.events
       << ", \"event_frames\": " << s.event_frames << ", \"truth_frames\": " << s.truth_frames
       << ", \"present_frames\": " << s.present_frames << ", \"detectable_frames\": " << s.detectable_frames
       << ", \"tracked_frames\": " << s.tracked_frames << ", \"tracked_fraction\": " << Num(s.tracked_fraction, 4)
       << ", \"tolerance_deg\": " << o.tolerance_deg << ", \"median_error_deg\": " << Num(s.median_error_deg, 3)
       << ", \"single_frame_localised_fraction\": " << Num(s.single_localised_fraction, 4)
       << ", \"absent_frames\": " << s.absent_frames << ", \"false_alarm_frames\": " << s.false_alarm_frames << ", \"false_alarm_events\": " << s.false_alarm_events
       << ", \"false_alarm_configured\": " << s.false_alarm_configured
       << ", \"false_alarm_measured\": " << Num(s.false_alarm_measured, 5) << ", \"threshold_z\": " << Num(s.threshold_z, 3)
       << ", \"threshold_method\": \"" << s.threshold_method << "\", \"null_maps\": " << s.null_maps << ", \"null_z_sd\": " << Num(s.null_z_sd, 4)
       << ", \"coarse_threshold_z\": " << Num(s.coarse_threshold_z, 3)
       << ", \"filter_latency_s\": " << Num(s.filter_latency_s, 3) << ", \"solve_ms_p50\": " << Num(s.solve_ms_p50)
       << ", \"solve_ms_p99\": " << Num(s.solve_ms_p99) << ", \"frame_ms_p50\": " << Num(s.frame_ms_p50)
       << ", \"frame_ms_p99\": " << Num(s.frame_ms_p99) << ", \"seconds\": " << Num(s.seconds)
       << ", \"fps\": " << Num(s.fps, 1) << ", \"near_frames\": " << s.near_frames
       << ", \"near_truth_frames\": " << s.near_truth_frames
       << ", \"median_near_distance_error_pct\": " << Num(s.median_near_distance_error_pct, 2)
       << ", \"median_near_azimuth_error_deg\": " << Num(s.median_near_azimuth_error_deg, 3) << "}\n";
  const std::string js = json.str();
  WriteFileAtomically((fs::path(out) / "summary.json").string(), js.data(), js.size());
}

// summary.md: the same figures as a table a person reads, with the tracking plot.
void WriteSummaryMarkdown(const ReplayOptions& o, const CameraConfig& camera, const Regularization& solved_at,
                          const ReplaySummary& s) {
  const std::string out = o.output_dir;
  std::ostringstream md;
  md << "# Replay of `" << o.recording << "`\n\n"
     << "Camera `" << camera.name << "`, filter `" << FilterKindName(camera.filter.kind) << "`, false-alarm setting "
     << camera.detection.false_alarm << " per frame, events after " << camera.events.min_frames << " frames, ended after "
     << camera.events.event_gap << " without.\n\n"
     << "| what | value |\n|---|---|\n"
     << "| frames (solved / reference / invalid) | " << s.frames << " (" << s.solved << " / " << s.reference << " / "
     << s.invalid << ") |\n"
     << "| events started | " << s.events << " |\n";
  if (s.near_frames > 0) md << "| frames taken as near (near_field) | " << s.near_frames << " |\n";
  if (s.truth_frames > 0) {
    md << "| frames with the occluder present / detectable | " << s.present_frames << " / " << s.detectable_frames
       << " |\n"
       << "| tracked within " << o.tolerance_deg << " deg (filtered) | " << s.tracked_frames << " of "
       << s.detectable_frames << " (" << Num(100 * s.tracked_fraction, 1) << "%) |\n"
       << "| median azimuth error | " << Num(s.median_error_deg, 2) << " deg |\n"
       << "| single-frame map alone within " << o.tolerance_deg << " deg | " << s.single_localised_frames << " of "
       << s.detectable_frames << " (" << Num(100 * s.single_localised_fraction, 1) << "%) |\n"
       << "| frames without occluder / with an event open | " << s.absent_frames << " / " << s.false_alarm_frames
       << " |\n"
       << "| events started without an occluder (false alarms) | " << s.false_alarm_events << " |\n";
    if (s.near_truth_frames > 0)
      md << "| near frames with a truth position: median distance / azimuth error | " << s.near_truth_frames << ": "
         << Num(s.median_near_distance_error_pct, 1) << " % / " << Num(s.median_near_azimuth_error_deg, 2) << " deg |\n";
  }
  md << "| regularization | lambda_s " << solved_at.lambda_s << ", lambda_r " << solved_at.lambda_r << " |\n";
  md << "| false alarms per map: configured / measured on " << s.null_maps << " null maps | "
     << s.false_alarm_configured << " / " << Num(s.false_alarm_measured, 4) << " |\n"
     << "| detection threshold in use | abs(z) >= " << Num(s.threshold_z, 2) << " (" << s.threshold_method << ") |\n"
     << "| empirical null: sd of z on event-free maps (1: not applied) | " << Num(s.null_z_sd, 3) << " |\n";
  if (s.coarse_threshold_z > 0)
    md << "| coarse scale's threshold (`detection.coarse_smoothing_deg`) | abs(z) >= " << Num(s.coarse_threshold_z, 2)
       << " |\n";
  md << "| filter latency | " << Num(s.filter_latency_s, 2) << " s |\n"
     << "| frames solved in batches of up to " << o.batch_frames << " (`--batch`) | " << s.batched << " of "
     << s.solved << " |\n"
     << "| solve per frame p50 / p99 (a batched frame's: checking its batch map applies) | " << Num(s.solve_ms_p50, 2)
     << " / " << Num(s.solve_ms_p99, 2) << " ms |\n"
     << "| whole frame (preprocess + solve + detect) p50 / p99 | " << Num(s.frame_ms_p50, 2) << " / "
     << Num(s.frame_ms_p99, 2) << " ms |\n"
     << "| replay throughput | " << Num(s.fps, 1) << " frames/s (" << Num(s.seconds, 2) << " s) |\n\n"
     << "![tracking](tracking.png)\n\nFiles: `events.jsonl` (the event log), `frames.csv` (per frame), "
        "`maps/` (differential maps), `status.json`.\n";
  const std::string mds = md.str();
  WriteFileAtomically((fs::path(out) / "summary.md").string(), mds.data(), mds.size());
}

}  // namespace

ReplaySummary RunReplay(const ReplayOptions& o) {
  const CameraConfig camera = ResolveCamera(o);
  fs::create_directories(o.output_dir);
  const std::string out = o.output_dir;
  KeepOldEventLog(out);
  Model model = LoadOrBuildModel(camera, out, {});
  const Regularization solved_at = model.regularization;
  std::unique_ptr<FrameSource> source = OpenSource(camera);
  const RecordingInfo info = source->recording() ? *source->recording() : RecordingInfo{};
  const std::string recording_dir = source->recording() ? info.directory : std::string();
  StandardSink sink(camera, out);
  ReplaySummary s;
  const double fps = source->fps() > 0 ? source->fps() : 10;
  FrameScorer scorer(recording_dir, info, o.tolerance_deg, fs::path(out) / "frames.csv", &s, camera.events.min_frames,
                     fps, &sink.filter_latency_s);
  std::atomic<bool> stop{false};
  // A frame the scorer cannot take (a bad ground-truth file) ends the run; the error is the replay's.
  std::exception_ptr scorer_error;
  sink.on_frame_result = [&](const FrameResult& r) {
    if (scorer_error) return;
    try {
      scorer.Add(r);
    } catch (...) {
      scorer_error = std::current_exception();
      stop = true;
    }
  };
  const auto start = std::chrono::steady_clock::now();
  double latency_s = 0;
  {
    RunOptions options;
    options.batch_frames = o.batch_frames;
    RunCamera(camera, std::move(model), source.get(), &sink, stop, options);
  }
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (scorer_error) std::rethrow_exception(scorer_error);
  scorer.Finish();
  s.fps = s.seconds > 0 ? s.frames / s.seconds : 0;

  latency_s = sink.filter_latency_s;
  s.filter_latency_s = latency_s;
  s.false_alarm_configured = sink.calibration.configured_false_alarm;
  s.false_alarm_measured = sink.calibration.measured_false_alarm;
  s.threshold_z = sink.calibration.threshold_z;
  s.threshold_method = sink.calibration.method;
  s.null_maps = sink.calibration.maps;
  s.null_z_sd = sink.calibration.null_sd;
  s.coarse_threshold_z = sink.calibration.coarse_threshold_z;
  const std::vector<double>&errors = scorer.errors, &solve = scorer.solve, &total = scorer.total,
                            &near_distance_errors = scorer.near_distance_errors,
                            &near_azimuth_errors = scorer.near_azimuth_errors;
  s.near_truth_frames = static_cast<long>(near_distance_errors.size());
  s.median_near_distance_error_pct = Percentile(near_distance_errors, 50);
  s.median_near_azimuth_error_deg = Percentile(near_azimuth_errors, 50);
  s.tracked_fraction = s.detectable_frames ? double(s.tracked_frames) / s.detectable_frames : 0;
  s.single_localised_fraction = s.detectable_frames ? double(s.single_localised_frames) / s.detectable_frames : 0;
  s.median_error_deg = Percentile(errors, 50);
  s.solve_ms_p50 = Percentile(solve, 50);
  s.solve_ms_p99 = Percentile(solve, 99);
  s.frame_ms_p50 = Percentile(total, 50);
  s.frame_ms_p99 = Percentile(total, 99);
  DrawTracking((fs::path(out) / "tracking.png").string(), scorer.plots, scorer.near_fits, scorer.truth_positions,
               o.tolerance_deg);

  WriteSummaryJson(o, camera, solved_at, s);

  WriteSummaryMarkdown(o, camera, solved_at, s);
  Log()->info("replay of '{}': {} frames in {:.2f} s ({:.1f} frames/s), {} events{}", o.recording, s.frames,
              s.seconds, s.fps, s.events,
              s.truth_frames ? fmt::format("; tracked {} of {} detectable frames within {} deg, {} false-alarm frames",
                                           s.tracked_frames, s.detectable_frames, o.tolerance_deg, s.false_alarm_frames)
                             : "");
  return s;
}

}  // namespace umbra
