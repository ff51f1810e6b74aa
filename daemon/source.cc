#include "daemon/source.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <stdexcept>
#include <thread>

#include "daemon/config.h"
#include "daemon/ip_source.h"
#include "daemon/outputs.h"
#include "daemon/v4l2_capture.h"
#include "daemon/v4l2_device.h"
#include "io/recording.h"

namespace umbra {
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

// Sleeps until `deadline`, in slices that honour `stop`; false if stopped.
bool SleepUntil(std::chrono::steady_clock::time_point deadline, const std::atomic<bool>& stop) {
  while (std::chrono::steady_clock::now() < deadline) {
    if (stop.load()) return false;
    const auto left = deadline - std::chrono::steady_clock::now();
    std::this_thread::sleep_for(std::min<std::chrono::steady_clock::duration>(left, std::chrono::milliseconds(50)));
  }
  return !stop.load();
}

class RecordingSource final : public FrameSource {
 public:
  RecordingSource(const std::string& path, double fps_override, bool realtime, bool loop)
      : path_(path), fps_override_(fps_override), realtime_(realtime), loop_(loop),
        reader_(RecordingReader::Open(path, fps_override)) {
    reader_.set_read_ahead(ReadAhead());
    double start = 0;
    start_unix_ = (!reader_.info().start_time.empty() && ParseIsoTime(reader_.info().start_time, &start)) ? start
                                                                                                         : NowUnix();
    Log()->info("source '{}': {} frames at {} fps{}{}", path_, reader_.frame_count(), reader_.fps(),
                realtime_ ? ", paced in real time" : ", as fast as possible", loop_ ? ", looping" : "");
  }

  SourceStatus Next(SourceFrame* out, const std::atomic<bool>& stop) override {
    if (stop.load()) return SourceStatus::kStopped;
    Frame f;
    try {
      if (!reader_.Next(&f)) {
        if (!loop_) return SourceStatus::kEnd;
        loop_offset_s_ += reader_.frame_count() / reader_.fps();
        reader_ = RecordingReader::Open(path_, fps_override_);
        reader_.set_read_ahead(ReadAhead());
        if (!reader_.Next(&f)) return SourceStatus::kEnd;
      }
    } catch (const std::exception& e) {
      ++bad_;
      Log()->warn("source '{}': {}", path_, e.what());
      return SourceStatus::kRetry;
    }
    const double t = loop_offset_s_ + f.timestamp;
    if (realtime_) {
      if (!started_) {
        started_ = true;
        t0_ = std::chrono::steady_clock::now() - std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                      std::chrono::duration<double>(t));
      }
      const auto due = t0_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                 std::chrono::duration<double>(t));
      if (!SleepUntil(due, stop)) return SourceStatus::kStopped;
    }
    out->image = std::move(f.image);
    out->is_linear_float = f.is_linear_float;
    out->index = index_++;
    out->timestamp_s = t;
    out->wall_time = start_unix_ + t;
    out->name = f.source;
    out->dropped_before = 0;
    return SourceStatus::kFrame;
  }

  std::string Describe() const override { return "recording '" + path_ + "'"; }
  bool live() const override { return realtime_; }
  double fps() const override { return reader_.fps(); }
  long bad_frames() const override { return bad_; }
  const RecordingInfo* recording() const override {
    return reader_.info().source == RecordingInfo::Source::kRecording ? &reader_.info() : nullptr;
  }

 private:
  std::string path_;
  double fps_override_;
  bool realtime_, loop_;
  // As fast as possible: decode 16 frames at a time on every core (paced: one at a time).
  int ReadAhead() const { return realtime_ ? 1 : 16; }

  RecordingReader reader_;
  double start_unix_ = 0, loop_offset_s_ = 0;
  long index_ = 0, bad_ = 0;
  bool started_ = false;
  std::chrono::steady_clock::time_point t0_;
};

class V4l2Source final : public FrameSource {
 public:
  V4l2Source(const CameraConfig& c, std::unique_ptr<V4l2Device> device) : path_(c.v4l2_path()), fps_(c.fps) {
    const V4l2Options o = c.v4l2_options();
    capture_ = std::make_unique<V4l2Capture>(o, std::move(device));
    capture_->Open();
    Log()->info("source '{}': {}", path_, capture_->Describe());
  }

  SourceStatus Next(SourceFrame* out, const std::atomic<bool>& stop) override {
    CapturedFrame f;
    switch (capture_->Read(&f, stop)) {
      case CaptureResult::kFrame:
        break;
      case CaptureResult::kRetry:
        return SourceStatus::kRetry;
      case CaptureResult::kLost:
        return SourceStatus::kLost;
      case CaptureResult::kStopped:
        return SourceStatus::kStopped;
    }
    out->image = std::move(f.image);
    out->is_linear_float = false;
    out->index = index_++;
    out->timestamp_s = f.timestamp_s;
    out->wall_time = NowUnix();
    out->name = "v4l2 seq " + std::to_string(f.sequence);
    out->dropped_before = f.dropped_before;
    return SourceStatus::kFrame;
  }
  bool Reconnect(const std::atomic<bool>& stop) override {
    const bool ok = capture_->Reconnect(stop);
    if (ok) Log()->info("source '{}': reopened: {}", path_, capture_->Describe());
    return ok;
  }
  std::string Describe() const override { return "V4L2 '" + path_ + "' (" + capture_->Describe() + ")"; }
  bool live() const override { return true; }
  double fps() const override { return fps_; }
  long reconnects() const override { return static_cast<long>(capture_->stats().reconnects); }
  long dropped() const override { return static_cast<long>(capture_->stats().dropped); }
  long bad_frames() const override {
    return static_cast<long>(capture_->stats().error_buffers + capture_->stats().decode_failures);
  }

 private:
  std::string path_;
  double fps_;
  std::unique_ptr<V4l2Capture> capture_;
  long index_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> OpenV4l2Source(const CameraConfig& camera, std::unique_ptr<V4l2Device> device) {
  return std::make_unique<V4l2Source>(camera, std::move(device));
}

bool ParseIsoTime(const std::string& text, double* unix_seconds) {
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, consumed = 0;
  double s = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2d%n", &y, &mo, &d, &consumed) != 3 || consumed != 10) return false;
  size_t pos = 10;
  double offset_s = 0;
  if (pos < text.size()) {
    if (text[pos] != 'T' && text[pos] != ' ') return false;
    int n = 0;
    if (std::sscanf(text.c_str() + pos + 1, "%2d:%2d:%lf%n", &h, &mi, &s, &n) != 3) return false;
    pos += 1 + n;
    if (pos < text.size()) {
      if (text[pos] == 'Z' && pos + 1 == text.size()) {
        ++pos;
      } else if (text[pos] == '+' || text[pos] == '-') {
        int oh = 0, om = 0, m = 0;
        if (std::sscanf(text.c_str() + pos + 1, "%2d:%2d%n", &oh, &om, &m) != 2 || pos + 1 + m != text.size())
          return false;
        offset_s = (text[pos] == '+' ? 1 : -1) * (oh * 3600.0 + om * 60.0);
        pos = text.size();
      } else {
        return false;
      }
    }
  }
  if (mo < 1 || mo > 12 || d < 1 || d > 31 || h > 23 || mi > 59 || !(s >= 0 && s < 61)) return false;
  std::tm tm{};
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  const double whole = std::floor(s);
  tm.tm_sec = static_cast<int>(whole);
  *unix_seconds = static_cast<double>(timegm(&tm)) + (s - whole) - offset_s;
  return true;
}

std::unique_ptr<FrameSource> OpenSource(const CameraConfig& camera) {
  if (camera.is_v4l2()) return std::make_unique<V4l2Source>(camera, MakeSystemV4l2Device());
  if (camera.is_ip()) return OpenIpSource(camera);
  return std::make_unique<RecordingSource>(camera.source, camera.fps, camera.realtime, camera.loop);
}

}  // namespace umbra
