// umbrad's Prometheus metrics: per-camera counters, gauges and latency
// histograms that the pipeline updates lock-free (relaxed atomics, no
// allocation) and RenderMetrics turns into the text exposition format 0.0.4
// (# HELP / # TYPE, counters named *_total, histograms as _bucket{le=...}
// with +Inf, _sum and _count) for GET /metrics (daemon/http_server.h).
// Metric names and labels are listed in docs/MONITORING.md.
//
// Thread-safety: Metrics::Camera() and RenderMetrics take a mutex (the camera
// list); the CameraMetrics fields are atomics any thread may update or read.
// A CameraMetrics lives as long as its Metrics (a camera restarted by SIGHUP
// keeps its counters).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

namespace umbra {

// A cumulative histogram with fixed upper bounds (seconds), lock-free.
class Histogram {
 public:
  // Upper bounds in seconds, increasing: 1 ms .. 10 s, roughly 1-2.5-5 steps.
  static constexpr std::array<double, 14> kBoundsS = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1,
                                                      0.25,  0.5,    1,     2.5,  5,     10,   30};
  // Adds one sample (seconds); a non-finite or negative one is ignored.
  void Observe(double seconds);
  // Text lines NAME_bucket{LABELS,le="..."} V, NAME_sum, NAME_count; `labels` is `camera="x"`.
  void Render(const std::string& name, const std::string& labels, std::string* out) const;
  std::uint64_t count() const { return count_.load(std::memory_order_relaxed); }

 private:
  std::array<std::atomic<std::uint64_t>, kBoundsS.size()> buckets_{};  // per bucket, not cumulative
  std::atomic<std::uint64_t> count_{0};
  std::atomic<double> sum_s_{0};
};

// The event types and signs counted (the event log's spellings).
inline constexpr std::array<const char*, 7> kMetricEventTypes = {"start",       "update",     "end",         "camera_lost",
                                                                 "camera_found", "rebaseline", "camera_moved"};
inline constexpr std::array<const char*, 3> kMetricEventSigns = {"blocked", "revealed", "none"};

struct CameraMetrics {
  explicit CameraMetrics(std::string camera_name) : camera(std::move(camera_name)) {}
  const std::string camera;
  // Counters (monotonic since the process started).
  std::atomic<std::uint64_t> frames_in{0}, frames_solved{0}, frames_skipped{0}, frames_invalid{0};
  std::atomic<std::uint64_t> reconnects{0};
  std::atomic<std::uint64_t> event_log_write_failures{0};  // lines queued because the file write failed
  std::array<std::array<std::atomic<std::uint64_t>, kMetricEventSigns.size()>, kMetricEventTypes.size()> events{};
  // Gauges.
  std::atomic<int> up{0};                     // 1 while frames arrive from the camera
  std::atomic<double> noise_sigma{0};         // median per-pixel noise sigma, luminance
  std::atomic<double> condition_estimate{0};  // the model's condition estimate
  std::atomic<std::uint64_t> event_log_pending{0};  // lines waiting for the event log's file
  // Histograms, seconds.
  Histogram solve_seconds, frame_seconds;

  // Counts one event; type and sign as the event log spells them (sign < 0 blocked, > 0 revealed, 0 none).
  // Unknown types are not counted.
  void CountEvent(const std::string& type, int sign);
  // Adds to `counter` what the running count `total` (the pipeline's own, restarting at 0 with
  // each camera run) grew by since *last, then sets *last = total: a camera restarted by
  // SIGHUP carries on from the old total. *last belongs to the caller (one per run).
  static void AddGrowth(std::atomic<std::uint64_t>& counter, long total, long* last);
};

// Process-wide gauges of the MQTT publisher (0 when MQTT is off).
struct MqttMetrics {
  std::atomic<int> enabled{0};
  std::atomic<int> connected{0};
  std::atomic<std::uint64_t> queue_depth{0};
  std::atomic<std::uint64_t> dropped{0};
  std::atomic<std::uint64_t> connects{0};
};

class Metrics {
 public:
  // The camera's metrics, created on first use (thread-safe; the pointer stays valid).
  CameraMetrics* Camera(const std::string& name);
  MqttMetrics& mqtt() { return mqtt_; }
  // The exposition text (Content-Type: text/plain; version=0.0.4).
  std::string Render() const;

 private:
  mutable std::mutex mutex_;
  std::vector<std::unique_ptr<CameraMetrics>> cameras_;
  MqttMetrics mqtt_;
};

}  // namespace umbra
