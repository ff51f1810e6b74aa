// The status snapshot (status.json) and the latency percentiles it reports.
#include "daemon/outputs.h"

#include <fcntl.h>
#include <malloc.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <system_error>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "io/atomic_file.h"
#include "daemon/outputs_internal.h"

// Under AddressSanitizer malloc is ASan's allocator, which glibc's mallinfo2 never sees (it reports 0):
// the heap in use is then ASan's own count.
#if defined(__SANITIZE_ADDRESS__)
#define UMBRA_ASAN_HEAP 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define UMBRA_ASAN_HEAP 1
#endif
#endif
#ifdef UMBRA_ASAN_HEAP
// clang ships the sanitizer's public headers; Debian's GCC 12 does not (its
// libasan has the function all the same), so declare it then.
#if __has_include(<sanitizer/allocator_interface.h>)
#include <sanitizer/allocator_interface.h>
#else
extern "C" size_t __sanitizer_get_current_allocated_bytes();
#endif
#endif

namespace umbra {

using outputs_internal::HasEndFields;
using outputs_internal::HasMessage;
using outputs_internal::JsonObject;
using outputs_internal::Log;
using outputs_internal::ShortNumberOrEmpty;
using outputs_internal::SignName;
using outputs_internal::SuppressedSuffix;
namespace fs = std::filesystem;

// ---------------------------------------------------------------------------
// Status
// ---------------------------------------------------------------------------

void ProcessMemory(double* resident_mb, double* heap_in_use_mb) {
  *resident_mb = *heap_in_use_mb = 0;
  if (std::FILE* f = std::fopen("/proc/self/statm", "r")) {
    long pages = 0, resident = 0;
    if (std::fscanf(f, "%ld %ld", &pages, &resident) == 2) *resident_mb = resident * double(sysconf(_SC_PAGESIZE)) / 1e6;
    std::fclose(f);
  }
#ifdef UMBRA_ASAN_HEAP
  *heap_in_use_mb = static_cast<double>(__sanitizer_get_current_allocated_bytes()) / 1e6;
#else
  const struct mallinfo2 m = mallinfo2();
  *heap_in_use_mb = (static_cast<double>(m.uordblks) + static_cast<double>(m.hblkhd)) / 1e6;
#endif
}

std::string StatusToJson(const StatusSnapshot& s) {
  JsonObject json;
  json.Str("camera", s.camera)
      .Str("state", s.state)
      .Num("fps_in", s.fps_in)
      .Num("fps_solved", s.fps_solved)
      .Int("frames_in", s.frames_in)
      .Int("frames_solved", s.frames_solved)
      .Int("frames_skipped", s.frames_skipped)
      .Int("frames_invalid", s.frames_invalid)
      .Int("frames_dropped", s.frames_dropped)
      .Int("reconnects", s.reconnects)
      .Int("events", s.events)
      .Int("open_events", s.open_events)
      .Num("solve_ms_p50", s.solve_ms_p50)
      .Num("solve_ms_p99", s.solve_ms_p99)
      .Num("frame_ms_p50", s.frame_ms_p50)
      .Num("frame_ms_p99", s.frame_ms_p99)
      .Num("noise_sigma", s.noise_sigma)
      .Num("condition_estimate", s.condition_estimate)
      .Num("filter_latency_s", s.filter_latency_s)
      .Num("false_alarm_configured", s.false_alarm_configured)
      .Num("false_alarm_measured", s.false_alarm_measured)
      .Num("threshold_z", s.threshold_z)
      .Str("threshold_method", s.threshold_method)
      .Int("null_maps", s.null_maps)
      .Num("null_z_sd", s.null_z_sd)
      .Num("coarse_threshold_z", s.coarse_threshold_z)
      .Num("resident_mb", s.resident_mb)
      .Num("heap_in_use_mb", s.heap_in_use_mb);
  // last_event is a line EventToJson made: embed it as an object, not a string to decode twice.
  const bool object = s.last_event.size() >= 2 && s.last_event.front() == '{' && s.last_event.back() == '}' &&
                      s.last_event.find('\n') == std::string::npos;
  if (object) {
    json.Raw("last_event", s.last_event);
  } else {
    json.Null("last_event");
  }
  if (!s.mqtt_json.empty()) json.Raw("mqtt", s.mqtt_json);
  json.TimeOrNull("updated", IsoTimeUtc(s.updated_wall_time));
  json.Num("updated_wall_time", s.updated_wall_time);
  return json.Done();
}

void WriteStatusJson(const std::string& path, const StatusSnapshot& s) {
  // One limiter per process for this function: status writes are periodic and
  // a full disk would otherwise log on every one.
  static RateLimitedLog rate(60);
  try {
    const std::string text = StatusToJson(s) + "\n";
    const fs::path parent = fs::path(path).parent_path();
    if (!parent.empty()) {
      std::error_code ignored;  // the write below reports the real problem
      fs::create_directories(parent, ignored);
    }
    WriteFileAtomically(path, text.data(), text.size());
  } catch (const std::exception& error) {
    long suppressed = 0;
    if (rate.ShouldLog(path, &suppressed))
      Log()->error("status file: {}{}", error.what(), SuppressedSuffix(suppressed));
  }
}

// ---------------------------------------------------------------------------
// LatencyWindow
// ---------------------------------------------------------------------------

LatencyWindow::LatencyWindow(int n) {
  if (n < 1) throw std::invalid_argument("LatencyWindow: n must be >= 1, got " + std::to_string(n));
  capacity_ = static_cast<std::size_t>(n);
  samples_.reserve(capacity_);
}

void LatencyWindow::Add(double v) {
  if (!std::isfinite(v)) return;
  ++total_;
  if (samples_.size() < capacity_) {
    samples_.push_back(v);
    return;
  }
  samples_[next_] = v;
  next_ = (next_ + 1) % capacity_;
}

double LatencyWindow::Percentile(double p) const {
  if (samples_.empty()) return std::numeric_limits<double>::quiet_NaN();
  if (std::isnan(p)) return std::numeric_limits<double>::quiet_NaN();
  p = std::clamp(p, 0.0, 100.0);
  std::vector<double> sorted = samples_;
  std::sort(sorted.begin(), sorted.end());
  const double rank = p / 100.0 * static_cast<double>(sorted.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(rank));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  const double t = rank - static_cast<double>(lo);
  return sorted[lo] + t * (sorted[hi] - sorted[lo]);
}

long LatencyWindow::count() const { return static_cast<long>(samples_.size()); }

long LatencyWindow::total() const { return total_; }

}  // namespace umbra
