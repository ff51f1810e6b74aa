#include "daemon/pipeline/standard_sink.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <limits>
#include <map>

#include <spdlog/spdlog.h>

#include "daemon/outputs.h"
#include "daemon/logging.h"
#include "io/exr_io.h"
#include "io/model_images.h"

namespace umbra {
namespace fs = std::filesystem;
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

}  // namespace

StandardSink::StandardSink(const CameraConfig& camera, const std::string& dir) : camera_(camera), dir_(dir) {
  fs::create_directories(dir_);
  const std::string events_path = (fs::path(dir_) / "events.jsonl").string();
  log_ = std::make_unique<EventLog>(events_path);  // opening it cuts a torn last line first
  run_id_ = NewRunId();
  // Ids go on from the previous runs' (the tracker counts from 1 each run),
  // and what a crash left open is ended before this run's first event.
  const EventLogHistory history = ReadEventLogHistory(events_path, camera_.name);
  id_offset_ = history.last_id;
  for (const DaemonEvent& open : history.open) {
    DaemonEvent end = open;
    end.type = "end";
    end.run = run_id_;
    end.reason = "restart";
    end.wall_time = NowUnix();
    end.duration_s = end.peak_score = std::numeric_limits<double>::quiet_NaN();  // unknown: null
    end.peak_azimuth_deg = open.azimuth_deg;
    end.peak_elevation_deg = open.elevation_deg;
    log_->Append(end);
    ++restart_ends_;
  }
  if (restart_ends_ > 0)
    Log()->warn("camera '{}': {} event(s) left open by the previous run ended with reason 'restart'", camera_.name,
                restart_ends_);
  if (camera_.maps_write != MapsWrite::kNone) {
    RetentionOptions r;
    r.max_files = camera_.maps_max_files;
    r.max_bytes = camera_.maps_max_bytes;
    fs::create_directories(fs::path(dir_) / "maps");
    maps_ = std::make_unique<MapStore>((fs::path(dir_) / "maps").string(), r);
  }
  HookOptions h;
  h.timeout_s = camera_.hook_timeout_s;
  hooks_ = std::make_unique<HookRunner>(h);
}

StandardSink::~StandardSink() {
  if (hooks_) hooks_->WaitIdle(camera_.hook_timeout_s);
}

bool StandardSink::FinishEventLog() { return log_->Flush(); }

long StandardSink::event_lines_unwritten() const {
  return static_cast<long>(log_->pending()) + log_->dropped();
}

void StandardSink::OnEvent(const DaemonEvent& event) {
  DaemonEvent e = event;
  e.run = run_id_;
  if (IsOccluderEvent(e.type)) e.id += id_offset_;
  log_->Append(e);
  ++events_written_;
  last_event_ = EventToJson(e);
  if (e.type == "start") ++open_events_;
  if (e.type == "end") open_events_ = std::max(0L, open_events_ - 1);
  const std::vector<std::string>* hook = nullptr;
  if (e.type == "start") hook = &camera_.hook_on_start;
  if (e.type == "end") hook = &camera_.hook_on_end;
  if (e.type == "camera_lost") hook = &camera_.hook_on_camera_lost;
  if (e.type == "camera_found") hook = &camera_.hook_on_camera_found;
  if (hook && !hook->empty()) hooks_->Run(*hook, e);
  if (e.type == "start" || e.type == "end")
    Log()->info("camera '{}': event {} #{} {} at azimuth {:.1f} deg, elevation {:.1f} deg, extent {:.1f} deg, score "
                "{:.1f}{} (frame {})",
                camera_.name, e.type, e.id, e.sign < 0 ? "blocked" : "revealed", e.azimuth_deg, e.elevation_deg,
                e.extent_deg, e.score,
                e.type == "end" ? fmt::format(", lasted {:.2f} s, peak score {:.1f}", e.duration_s, e.peak_score) : "",
                e.frame);
  else if (e.type != "update")
    Log()->warn("camera '{}': event {} (frame {}): {}", camera_.name, e.type, e.frame, e.message);
}

void StandardSink::WriteMap(const FrameResult& r, const PipelineView& view) {
  const Eigen::MatrixXd kept = r.map;
  const EnvImage image = KeptToEnvImage(view.model->transport, kept);
  const std::string base = (fs::path(maps_->dir()) / fmt::format("diff_{:07d}", r.index)).string();
  try {
    std::map<std::string, std::string> attributes = MapAttributes(*view.model, "differential (filtered)");
    attributes["frame"] = std::to_string(r.index);
    attributes["camera"] = camera_.name;
    WriteEnvExr(base + ".exr", image, attributes);
    maps_->Add(base + ".exr");
    WriteEnvPreviewPng(base + ".png", image, PreviewKind::kDifferential);
    maps_->Add(base + ".png");
  } catch (const std::exception& e) {  // a full disk must not stop the daemon
    static RateLimitedLog limiter(30);
    long suppressed = 0;
    if (limiter.ShouldLog("maps", &suppressed))
      Log()->error("camera '{}': cannot write map '{}': {} ({} similar suppressed)", camera_.name, base, e.what(),
                   suppressed);
  }
}

void StandardSink::OnFrame(const FrameResult& r, const PipelineView& view) {
  ++fps_frames_in_;
  filter_latency_s = view.filter_latency_s;
  calibration = view.calibration;
  if (r.kind == FrameResult::Kind::kSolved) {
    ++fps_frames_solved_;
    solve_ms_.Add(r.solve_ms);
    frame_ms_.Add(r.total_ms);
    bool write = false;
    switch (camera_.maps_write) {
      case MapsWrite::kNone: break;
      case MapsWrite::kAll: write = true; break;
      case MapsWrite::kEvery: write = camera_.maps_every > 0 && r.index % camera_.maps_every == 0; break;
      case MapsWrite::kEvents: write = view.events_open || !r.events.empty(); break;
    }
    if (write && maps_) WriteMap(r, view);
  }
  if (on_frame_result) on_frame_result(r);
  const double now = NowUnix();
  if (fps_window_start_ == 0) fps_window_start_ = now;
  if (now - fps_window_start_ >= 2.0) {
    fps_in_ = fps_frames_in_ / (now - fps_window_start_);
    fps_solved_ = fps_frames_solved_ / (now - fps_window_start_);
    fps_window_start_ = now;
    fps_frames_in_ = fps_frames_solved_ = 0;
  }
  const CameraState state = view.camera_moved                    ? CameraState::kCameraMoved
                            : view.counters && view.counters->frames_solved > 0 ? CameraState::kRunning
                                                                                : CameraState::kReferencing;
  WriteStatus(view, state, false);
}

void StandardSink::OnState(CameraState state, const PipelineView& view) { WriteStatus(view, state, true); }

void StandardSink::WriteStatus(const PipelineView& view, CameraState state, bool force) {
  const double now = NowUnix();
  if (!force && now - last_status_ < camera_.status_interval_s) return;
  last_status_ = now;
  StatusSnapshot s;
  s.camera = camera_.name;
  s.state = CameraStateName(state);
  s.fps_in = fps_in_;
  s.fps_solved = fps_solved_;
  if (view.counters) {
    const PipelineCounters& c = *view.counters;
    s.frames_in = c.frames_in;
    s.frames_solved = c.frames_solved;
    s.frames_invalid = c.frames_invalid + c.frames_failed;
  }
  if (view.model) {
    s.noise_sigma = view.noise_sigma;
    s.condition_estimate = view.model->ConditionEstimate();
    s.filter_latency_s = view.filter_latency_s;
    s.false_alarm_configured = view.calibration.configured_false_alarm;
    s.false_alarm_measured = view.calibration.measured_false_alarm;
    s.threshold_z = view.calibration.threshold_z;
    s.threshold_method = view.calibration.method;
    s.null_maps = view.calibration.maps;
    s.null_z_sd = view.calibration.null_sd;
    s.coarse_threshold_z = view.calibration.coarse_threshold_z;
  }
  s.frames_skipped = view.frames_skipped;
  s.frames_dropped = view.frames_dropped;
  s.reconnects = view.reconnects;
  s.events = events_written_;
  s.open_events = open_events_;
  s.solve_ms_p50 = solve_ms_.Percentile(50);
  s.solve_ms_p99 = solve_ms_.Percentile(99);
  s.frame_ms_p50 = frame_ms_.Percentile(50);
  s.frame_ms_p99 = frame_ms_.Percentile(99);
  s.last_event = last_event_;
  ProcessMemory(&s.resident_mb, &s.heap_in_use_mb);
  if (mqtt_status) s.mqtt_json = mqtt_status();
  s.updated_wall_time = now;
  try {
    WriteStatusJson((fs::path(dir_) / "status.json").string(), s);
  } catch (const std::exception& e) {
    Log()->warn("camera '{}': cannot write the status file: {}", camera_.name, e.what());
  }
}

}  // namespace umbra
