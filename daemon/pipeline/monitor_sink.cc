#include "daemon/pipeline/monitor_sink.h"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "io/image_io.h"
#include "io/model_images.h"
#include "daemon/outputs.h"

namespace umbra {
namespace fs = std::filesystem;
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

constexpr double kStateIntervalS = 1;  // PREFIX/CAMERA/state at most this often, besides changes
constexpr double kDiffIntervalS = 1;   // PREFIX/CAMERA/diff at most this often
constexpr double kRateWindowS = 3600;  // events_per_hour counts the starts of the last hour

std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + path + "'");
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

const char* SignText(int sign) { return sign < 0 ? "blocked" : sign > 0 ? "revealed" : nullptr; }

}  // namespace

// ---------------------------------------------------------------------------
// Monitoring
// ---------------------------------------------------------------------------

Monitoring::Monitoring(const DaemonConfig& config) {
  for (const CameraConfig& c : config.cameras) metrics_.Camera(c.name);  // every camera listed from the start
  if (config.mqtt.enabled) {
    std::vector<std::string> names;
    for (const CameraConfig& c : config.cameras) names.push_back(c.name);
    mqtt_ = std::make_unique<MqttPublisher>(config.mqtt, names);
    metrics_.mqtt().enabled = 1;
  }
  if (config.metrics.enabled) {
    http_ = std::make_unique<HttpServer>();
    http_->Get("/metrics", [this] {
      RefreshMqttMetrics();
      HttpResponse r;
      r.content_type = "text/plain; version=0.0.4; charset=utf-8";
      r.body = metrics_.Render();
      return r;
    });
  }
  HttpServer* web_server = nullptr;
  if (config.http.enabled) {
    std::vector<std::pair<std::string, std::string>> cameras;
    for (const CameraConfig& c : config.cameras) cameras.emplace_back(c.name, c.state_dir);
    web_ = std::make_unique<WebView>(std::move(cameras));
    const bool shared = http_ && config.metrics.host == config.http.host && config.metrics.port == config.http.port;
    if (!shared) web_http_ = std::make_unique<HttpServer>();
    web_server = shared ? http_.get() : web_http_.get();
    web_->Register(web_server, config.http.password_file);
  }
  if (http_) {
    http_->Start(config.metrics.host, config.metrics.port);
    Log()->info("metrics: serving http://{}:{}/metrics", config.metrics.host, http_->port());
  }
  if (web_http_) web_http_->Start(config.http.host, config.http.port);
  if (web_server)
    Log()->info("web: serving http://{}:{}/{}", config.http.host, web_server->port(),
                config.http.password_file.empty() ? "" : " (basic auth)");
}

Monitoring::~Monitoring() {
  if (web_) web_->Stop();  // the event streams end, so the servers' threads can be joined
  if (web_http_) web_http_->Stop();
  if (http_) http_->Stop();
  mqtt_.reset();  // drains and publishes "offline"
}

void Monitoring::RefreshMqttMetrics() {
  if (!mqtt_) return;
  MqttMetrics& m = metrics_.mqtt();
  m.connected = mqtt_->connected() ? 1 : 0;
  m.queue_depth = mqtt_->queue_depth();
  m.dropped = static_cast<std::uint64_t>(mqtt_->dropped());
  m.connects = static_cast<std::uint64_t>(mqtt_->connects());
}

std::string Monitoring::MqttStatusJson() const {
  if (!mqtt_) return "";
  return std::string("{\"connected\":") + (mqtt_->connected() ? "true" : "false") +
         ",\"queue_depth\":" + std::to_string(mqtt_->queue_depth()) + ",\"dropped\":" + std::to_string(mqtt_->dropped()) +
         "}";
}

// ---------------------------------------------------------------------------
// MonitorSink
// ---------------------------------------------------------------------------

MonitorSink::MonitorSink(const CameraConfig& camera, StandardSink* inner, Monitoring* monitoring)
    : camera_(camera),
      inner_(inner),
      metrics_(monitoring->metrics().Camera(camera.name)),
      mqtt_(monitoring->mqtt()),
      web_(monitoring->web()) {
  if (mqtt_) inner_->mqtt_status = [monitoring] { return monitoring->MqttStatusJson(); };
}

MonitorSink::~MonitorSink() {
  metrics_->up = 0;
  inner_->mqtt_status = nullptr;
}

void MonitorSink::OnEvent(const DaemonEvent& e) {
  inner_->OnEvent(e);
  // The event log keeps a line it could not write in memory: count it as a failed write.
  if (inner_->event_log().pending() > 0) metrics_->event_log_write_failures.fetch_add(1, std::memory_order_relaxed);
  metrics_->event_log_pending = inner_->event_log().pending();
  metrics_->CountEvent(e.type, e.sign);
  if (IsOccluderEvent(e.type)) {
    latest_azimuth_deg_ = e.azimuth_deg;
    has_azimuth_ = true;
    const long id = e.id + inner_->id_offset();  // as written: ids go on across restarts
    if (e.type == "end") {
      open_.erase(id);
    } else {
      open_[id] = OpenEvent{e.azimuth_deg, e.elevation_deg, e.extent_deg, e.score, e.sign};
    }
  }
  const double now = NowUnix();
  if (e.type == "start") starts_unix_.push_back(now);
  if (web_) web_->AddEvent(EventToJson(e));
  if (!mqtt_) return;
  mqtt_->PublishEvent(camera_.name, inner_->last_event_line());  // byte for byte the line the event log got
  if (e.type != "update") PublishState(now);
}

void MonitorSink::OnFrame(const FrameResult& r, const PipelineView& view) {
  inner_->OnFrame(r, view);
  CameraMetrics& m = *metrics_;
  if (view.counters) {
    CameraMetrics::AddGrowth(m.frames_in, view.counters->frames_in, &last_in_);
    CameraMetrics::AddGrowth(m.frames_solved, view.counters->frames_solved, &last_solved_);
    CameraMetrics::AddGrowth(m.frames_invalid, view.counters->frames_invalid + view.counters->frames_failed,
                             &last_invalid_);
    frames_solved_ = view.counters->frames_solved;
  }
  CameraMetrics::AddGrowth(m.frames_skipped, view.frames_skipped, &last_skipped_);
  CameraMetrics::AddGrowth(m.reconnects, view.reconnects, &last_reconnects_);
  if (r.kind == FrameResult::Kind::kSolved) {
    m.solve_seconds.Observe(r.solve_ms / 1000);
    m.frame_seconds.Observe(r.total_ms / 1000);
  }
  m.up = 1;
  noise_sigma_ = view.noise_sigma;
  m.noise_sigma = view.noise_sigma;
  if (view.model) m.condition_estimate = view.model->ConditionEstimate();
  m.event_log_pending = inner_->event_log().pending();
  state_ = view.camera_moved                                   ? CameraState::kCameraMoved
           : view.counters && view.counters->frames_solved > 0 ? CameraState::kRunning
                                                               : CameraState::kReferencing;
  const double now = NowUnix();
  last_frame_unix_ = r.wall_time > 0 ? r.wall_time : now;
  ++fps_frames_;
  if (fps_window_start_ == 0) fps_window_start_ = now;
  if (now - fps_window_start_ >= 2.0) {
    fps_ = fps_frames_ / (now - fps_window_start_);
    fps_window_start_ = now;
    fps_frames_ = 0;
  }
  if (web_) FeedWeb(r, view, now);
  if (!mqtt_) return;
  if (now - last_state_unix_ >= kStateIntervalS) PublishState(now);
  if (camera_.mqtt_publish_maps && r.kind == FrameResult::Kind::kSolved && view.model && r.map.size() > 0 &&
      now - last_diff_unix_ >= kDiffIntervalS) {
    last_diff_unix_ = now;
    PublishDiff(r, view);
  }
}

void MonitorSink::OnState(CameraState state, const PipelineView& view) {
  inner_->OnState(state, view);
  state_ = state;
  metrics_->up = state == CameraState::kCameraLost || state == CameraState::kStopped ? 0 : 1;
  if (web_) web_->SetStatus(camera_.name, StateJson(NowUnix()));
  if (mqtt_) PublishState(NowUnix());
}

void MonitorSink::PublishState(double now) {
  last_state_unix_ = now;
  mqtt_->PublishState(camera_.name, StateJson(now));
}

void MonitorSink::FeedWeb(const FrameResult& r, const PipelineView& view, double now) {
  if (now - last_web_status_unix_ >= WebView::kSnapshotIntervalS) {
    last_web_status_unix_ = now;
    std::string json = StateJson(now);
    json.pop_back();  // the closing brace: the web view's fields follow
    json += ",\"latency_ms\":" + JsonNumber(r.total_ms) +
            ",\"filter_latency_s\":" + JsonNumber(view.filter_latency_s) + "}";
    web_->SetStatus(camera_.name, json);
  }
  const double steady = WebNowS();
  if (view.image && web_->WantsFrame(camera_.name, steady))
    web_->OfferFrame(camera_.name, *view.image, view.image_is_linear_float, steady);
  if (r.kind == FrameResult::Kind::kSolved && view.model && r.map.size() > 0 && web_->WantsMap(camera_.name, steady)) {
    const Eigen::MatrixXd kept = r.map;
    web_->OfferMap(camera_.name, KeptToEnvImage(view.model->transport, kept), steady);
  }
}

std::string MonitorSink::StateJson(double now) {
  while (!starts_unix_.empty() && starts_unix_.front() < now - kRateWindowS) starts_unix_.pop_front();
  std::string json = "{\"camera\":" + JsonString(camera_.name);
  json += ",\"state\":" + JsonString(CameraStateName(state_));
  json += std::string(",\"occluder_present\":") + (open_.empty() ? "false" : "true");
  json += ",\"open_events\":[";
  bool first = true;
  for (const auto& [id, o] : open_) {
    json += first ? "" : ",";
    first = false;
    const char* sign = SignText(o.sign);
    json += "{\"id\":" + std::to_string(id) + ",\"azimuth_deg\":" + JsonNumber(o.azimuth_deg) +
            ",\"elevation_deg\":" + JsonNumber(o.elevation_deg) + ",\"extent_deg\":" + JsonNumber(o.extent_deg) +
            ",\"sign\":" + (sign ? JsonString(sign) : std::string("null")) + ",\"score\":" + JsonNumber(o.score) + "}";
  }
  json += "]";
  json += ",\"latest_azimuth_deg\":" + (has_azimuth_ ? JsonNumber(latest_azimuth_deg_) : std::string("null"));
  json += ",\"events_per_hour\":" + std::to_string(starts_unix_.size());
  json += ",\"fps\":" + JsonNumber(fps_);
  json += ",\"noise_sigma\":" + JsonNumber(noise_sigma_);
  const std::string last_frame = last_frame_unix_ > 0 ? IsoTimeUtc(last_frame_unix_) : std::string();
  json += ",\"last_frame_time\":" + (last_frame.empty() ? std::string("null") : JsonString(last_frame));
  json += ",\"frames_solved\":" + std::to_string(frames_solved_);
  json += ",\"updated\":" + JsonString(IsoTimeUtc(now)) + "}";
  return json;
}

void MonitorSink::PublishDiff(const FrameResult& r, const PipelineView& view) {
  // The preview is drawn by the same code as maps/diff_*.png, into a scratch
  // file next to the event log (io/ writes PNG files, not buffers).
  const std::string path = (fs::path(camera_.state_dir) / ".mqtt_diff.png").string();
  try {
    const Eigen::MatrixXd kept = r.map;
    WriteEnvPreviewPng(path, KeptToEnvImage(view.model->transport, kept), PreviewKind::kDifferential);
    mqtt_->PublishDiff(camera_.name, ReadWholeFile(path));
  } catch (const std::exception& e) {
    static RateLimitedLog limiter(60);
    long suppressed = 0;
    if (limiter.ShouldLog("mqtt diff", &suppressed))
      Log()->warn("camera '{}': cannot draw the preview for MQTT: {} ({} similar suppressed)", camera_.name, e.what(),
                  suppressed);
  }
}

}  // namespace umbra
