#include "daemon/metrics.h"

#include <charconv>
#include <cmath>

namespace umbra {
namespace {

constexpr auto kRelaxed = std::memory_order_relaxed;

// A sample value as Prometheus reads it: shortest round-trip text, +Inf/-Inf/NaN spelled its way.
std::string Value(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  char text[64];
  const auto [end, ec] = std::to_chars(text, text + sizeof(text), v);
  return ec == std::errc() ? std::string(text, end) : std::to_string(v);
}

// A label value escaped as the exposition format wants (backslash, quote, newline).
std::string LabelValue(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\\' || c == '"') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out;
}

void Header(std::string* out, const char* name, const char* type, const char* help) {
  *out += "# HELP ";
  *out += name;
  *out += ' ';
  *out += help;
  *out += "\n# TYPE ";
  *out += name;
  *out += ' ';
  *out += type;
  *out += '\n';
}

void Sample(std::string* out, const std::string& name, const std::string& labels, double v) {
  *out += name;
  if (!labels.empty()) *out += "{" + labels + "}";
  *out += ' ';
  *out += Value(v);
  *out += '\n';
}

}  // namespace

void Histogram::Observe(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return;
  std::size_t i = 0;
  while (i < kBoundsS.size() && seconds > kBoundsS[i]) ++i;
  if (i < kBoundsS.size()) buckets_[i].fetch_add(1, kRelaxed);
  sum_s_.fetch_add(seconds, kRelaxed);
  count_.fetch_add(1, kRelaxed);  // last: a scrape sees count >= the buckets' total at worst briefly
}

void Histogram::Render(const std::string& name, const std::string& labels, std::string* out) const {
  // Read count first so the cumulative buckets never exceed it within one scrape.
  const std::uint64_t count = count_.load(kRelaxed);
  std::uint64_t cumulative = 0;
  const std::string prefix = labels.empty() ? std::string() : labels + ",";
  for (std::size_t i = 0; i < kBoundsS.size(); ++i) {
    cumulative += buckets_[i].load(kRelaxed);
    if (cumulative > count) cumulative = count;
    Sample(out, name + "_bucket", prefix + "le=\"" + Value(kBoundsS[i]) + "\"", static_cast<double>(cumulative));
  }
  Sample(out, name + "_bucket", prefix + "le=\"+Inf\"", static_cast<double>(count));
  Sample(out, name + "_sum", labels, sum_s_.load(kRelaxed));
  Sample(out, name + "_count", labels, static_cast<double>(count));
}

void CameraMetrics::CountEvent(const std::string& type, int sign) {
  const std::size_t s = sign < 0 ? 0 : sign > 0 ? 1 : 2;
  for (std::size_t t = 0; t < kMetricEventTypes.size(); ++t)
    if (type == kMetricEventTypes[t]) {
      events[t][s].fetch_add(1, kRelaxed);
      return;
    }
}

void CameraMetrics::AddGrowth(std::atomic<std::uint64_t>& counter, long total, long* last) {
  if (total > *last) counter.fetch_add(static_cast<std::uint64_t>(total - *last), kRelaxed);
  *last = total;
}

CameraMetrics* Metrics::Camera(const std::string& name) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& c : cameras_)
    if (c->camera == name) return c.get();
  cameras_.push_back(std::make_unique<CameraMetrics>(name));
  return cameras_.back().get();
}

// (Long: one flat block per metric family, in the order docs/MONITORING.md lists them.)
std::string Metrics::Render() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::string out;
  out.reserve(8192 + 4096 * cameras_.size());
  auto per_camera = [&](const char* name, const char* type, const char* help, auto value) {
    Header(&out, name, type, help);
    for (const auto& c : cameras_) Sample(&out, name, "camera=\"" + LabelValue(c->camera) + "\"", value(*c));
  };
  auto u = [](const std::atomic<std::uint64_t>& a) { return static_cast<double>(a.load(kRelaxed)); };
  per_camera("umbra_frames_in_total", "counter", "Frames read from the camera's source.",
             [&](const CameraMetrics& c) { return u(c.frames_in); });
  per_camera("umbra_frames_solved_total", "counter", "Frames solved into a differential map.",
             [&](const CameraMetrics& c) { return u(c.frames_solved); });
  per_camera("umbra_frames_skipped_total", "counter", "Frames skipped because the pipeline queue was full.",
             [&](const CameraMetrics& c) { return u(c.frames_skipped); });
  per_camera("umbra_frames_invalid_total", "counter", "Frames dropped as unusable or whose solve failed.",
             [&](const CameraMetrics& c) { return u(c.frames_invalid); });
  per_camera("umbra_camera_reconnects_total", "counter", "Times the camera was reopened after being lost.",
             [&](const CameraMetrics& c) { return u(c.reconnects); });
  per_camera("umbra_event_log_write_failures_total", "counter",
             "Event lines that could not be written to events.jsonl at once (queued in memory).",
             [&](const CameraMetrics& c) { return u(c.event_log_write_failures); });
  per_camera("umbra_event_log_pending_lines", "gauge", "Event lines waiting in memory for events.jsonl.",
             [&](const CameraMetrics& c) { return u(c.event_log_pending); });
  per_camera("umbra_camera_up", "gauge", "1 while the camera delivers frames, else 0.",
             [&](const CameraMetrics& c) { return static_cast<double>(c.up.load(kRelaxed)); });
  per_camera("umbra_noise_sigma", "gauge", "Median per-pixel noise sigma (linear luminance).",
             [&](const CameraMetrics& c) { return c.noise_sigma.load(kRelaxed); });
  per_camera("umbra_condition_estimate", "gauge", "The model's condition number estimate.",
             [&](const CameraMetrics& c) { return c.condition_estimate.load(kRelaxed); });

  Header(&out, "umbra_events_total", "counter", "Event log lines by type and sign.");
  for (const auto& c : cameras_)
    for (std::size_t t = 0; t < kMetricEventTypes.size(); ++t)
      for (std::size_t s = 0; s < kMetricEventSigns.size(); ++s)
        Sample(&out, "umbra_events_total",
               "camera=\"" + LabelValue(c->camera) + "\",type=\"" + kMetricEventTypes[t] + "\",sign=\"" +
                   kMetricEventSigns[s] + "\"",
               u(c->events[t][s]));

  Header(&out, "umbra_solve_duration_seconds", "histogram", "Time to solve one frame's differential map.");
  for (const auto& c : cameras_) c->solve_seconds.Render("umbra_solve_duration_seconds", "camera=\"" + LabelValue(c->camera) + "\"", &out);
  Header(&out, "umbra_frame_duration_seconds", "histogram", "Time for one frame through the whole pipeline.");
  for (const auto& c : cameras_) c->frame_seconds.Render("umbra_frame_duration_seconds", "camera=\"" + LabelValue(c->camera) + "\"", &out);

  Header(&out, "umbra_mqtt_enabled", "gauge", "1 when an mqtt: section is configured.");
  Sample(&out, "umbra_mqtt_enabled", "", mqtt_.enabled.load(kRelaxed));
  Header(&out, "umbra_mqtt_connected", "gauge", "1 while connected to the MQTT broker.");
  Sample(&out, "umbra_mqtt_connected", "", mqtt_.connected.load(kRelaxed));
  Header(&out, "umbra_mqtt_queue_depth", "gauge", "Event lines not yet acknowledged by the broker.");
  Sample(&out, "umbra_mqtt_queue_depth", "", u(mqtt_.queue_depth));
  Header(&out, "umbra_mqtt_dropped_total", "counter", "Event lines dropped because the MQTT queue was full.");
  Sample(&out, "umbra_mqtt_dropped_total", "", u(mqtt_.dropped));
  Header(&out, "umbra_mqtt_connects_total", "counter", "Successful connections to the broker (first and reconnects).");
  Sample(&out, "umbra_mqtt_connects_total", "", u(mqtt_.connects));
  return out;
}

}  // namespace umbra
