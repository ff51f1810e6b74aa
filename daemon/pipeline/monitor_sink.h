// umbrad's monitoring outputs (docs/MONITORING.md): Monitoring owns the
// process-wide MQTT publisher (when `mqtt:` is configured), the Prometheus
// metrics and the HTTP server that serves them (when `metrics:` is), and
// the web view (daemon/web_view.h, when `http:` is: on the metrics server
// when both listen on the same address, else on a server of its own); a
// MonitorSink per camera wraps the camera's StandardSink (daemon/pipeline/
// standard_sink.h), forwards every call to it first, then feeds the metrics
// and MQTT. The event line published is EventToJson of the same event the
// event log appended, so it is byte-equal to the events.jsonl line.
//
// PREFIX/CAMERA/state is this JSON object (published at most once a second
// and at once on every start, end and state change):
//   camera, state ("referencing" | "running" | "camera_lost" | "camera_moved" | "stopped"),
//   occluder_present (bool), open_events [{id, azimuth_deg, elevation_deg, extent_deg, sign, score}],
//   latest_azimuth_deg (of the latest occluder event, null before one), events_per_hour (starts in
//   the last hour), fps (frames in per second over ~2 s), noise_sigma, last_frame_time (ISO 8601 UTC
//   or null), frames_solved, updated (ISO 8601 UTC).
//
// Thread-safety: Monitoring is built and destroyed on the main thread and
// is safe to use from the camera threads in between; a MonitorSink is
// called from its pipeline's thread only.
#pragma once

#include <deque>
#include <map>
#include <memory>
#include <string>

#include "daemon/config.h"
#include "daemon/http_server.h"
#include "daemon/metrics.h"
#include "daemon/mqtt.h"
#include "daemon/pipeline/sink.h"
#include "daemon/pipeline/standard_sink.h"
#include "daemon/web_view.h"

namespace umbra {

class Monitoring {
 public:
  // Starts MQTT (connecting in the background) and the metrics server as
  // configured; neither when the sections are absent. Throws
  // std::runtime_error for set-up failures (password file, TLS, the listen
  // address taken).
  explicit Monitoring(const DaemonConfig& config);
  ~Monitoring();  // stops the HTTP server, then drains and disconnects MQTT
  Monitoring(const Monitoring&) = delete;
  Monitoring& operator=(const Monitoring&) = delete;

  MqttPublisher* mqtt() { return mqtt_.get(); }  // null without `mqtt:`
  Metrics& metrics() { return metrics_; }
  int metrics_port() const { return http_ ? http_->port() : 0; }  // 0 without `metrics:`
  WebView* web() { return web_.get(); }  // null without `http:`
  // The "mqtt" object status.json carries ({"connected", "queue_depth", "dropped"}), "" without MQTT.
  std::string MqttStatusJson() const;

 private:
  void RefreshMqttMetrics();

  Metrics metrics_;
  std::unique_ptr<MqttPublisher> mqtt_;
  std::unique_ptr<HttpServer> http_;      // metrics:, and the web view when it shares the address
  std::unique_ptr<WebView> web_;
  std::unique_ptr<HttpServer> web_http_;  // http: on an address of its own
};

class MonitorSink final : public EventSink {
 public:
  // `inner` and `monitoring` must outlive the sink. Sets inner->mqtt_status when MQTT is on.
  MonitorSink(const CameraConfig& camera, StandardSink* inner, Monitoring* monitoring);
  ~MonitorSink() override;  // the camera counts as down
  void OnEvent(const DaemonEvent& event) override;
  void OnFrame(const FrameResult& result, const PipelineView& view) override;
  void OnState(CameraState state, const PipelineView& view) override;

 private:
  struct OpenEvent {
    double azimuth_deg = 0, elevation_deg = 0, extent_deg = 0, score = 0;
    int sign = 0;
  };
  void PublishState(double now_unix);
  std::string StateJson(double now_unix);  // PREFIX/CAMERA/state (see above)
  // The web view's status (the state object plus latencies) and snapshots; at most every WebView::kSnapshotIntervalS.
  void FeedWeb(const FrameResult& result, const PipelineView& view, double now_unix);
  void PublishDiff(const FrameResult& result, const PipelineView& view);

  CameraConfig camera_;
  StandardSink* inner_;
  CameraMetrics* metrics_;
  MqttPublisher* mqtt_;  // null without MQTT
  WebView* web_;         // null without the web view
  // Running totals last seen from this run's pipeline (CameraMetrics::AddGrowth).
  long last_in_ = 0, last_solved_ = 0, last_invalid_ = 0, last_skipped_ = 0, last_reconnects_ = 0;
  CameraState state_ = CameraState::kReferencing;
  std::map<long, OpenEvent> open_;
  std::deque<double> starts_unix_;  // start events in the last hour, wall clock
  double latest_azimuth_deg_ = 0;
  bool has_azimuth_ = false;
  double noise_sigma_ = 0, last_frame_unix_ = 0;
  long frames_solved_ = 0;
  double last_state_unix_ = 0, last_diff_unix_ = 0, last_web_status_unix_ = 0;
  double fps_window_start_ = 0, fps_ = 0;
  long fps_frames_ = 0;
};

}  // namespace umbra
