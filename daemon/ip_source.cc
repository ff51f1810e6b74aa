#include "daemon/ip_source.h"

#include <spdlog/spdlog.h>

#include <cctype>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <opencv2/videoio.hpp>  // the CAP_* constants (the library: io/cv_plugin.h)
#include <stdexcept>
#include <thread>

#include "daemon/config.h"
#include "daemon/outputs.h"
#include "io/cv_plugin.h"

namespace umbra {
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

double SteadyS() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

constexpr double kWarnIntervalS = 60;  // repeated warnings (bad frames, failed reopen attempts)

// The userinfo part's reserved characters, percent-encoded (RFC 3986 unreserved kept).
std::string PercentEncode(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~') {
      out += static_cast<char>(c);
    } else {
      char buf[4];
      std::snprintf(buf, sizeof(buf), "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

// [begin of authority, end of authority) of a scheme://authority/... URL; npos if not one.
std::pair<std::size_t, std::size_t> Authority(const std::string& url) {
  const std::size_t scheme = url.find("://");
  if (scheme == std::string::npos) return {std::string::npos, std::string::npos};
  const std::size_t begin = scheme + 3;
  const std::size_t end = url.find_first_of("/?#", begin);
  return {begin, end == std::string::npos ? url.size() : end};
}

std::string ReadCredentials(const std::string& path, const std::string& redacted_url) {
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line))
    throw std::runtime_error("source '" + redacted_url + "': cannot read credentials_file '" + path + "'");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line.find(':') == std::string::npos || line.find(':') == 0)
    throw std::runtime_error("source '" + redacted_url + "': credentials_file '" + path +
                             "': the first line is not user:password");
  return line;
}

class IpSource final : public FrameSource {
 public:
  explicit IpSource(const CameraConfig& c)
      : url_(c.source),
        redacted_(RedactUrl(c.source)),
        fps_(c.fps),
        timeout_ms_(c.v4l2.timeout_ms),
        initial_s_(c.v4l2.reconnect_initial_s),
        max_s_(c.v4l2.reconnect_max_s) {
    if (!c.credentials_file.empty()) url_ = UrlWithCredentials(url_, ReadCredentials(c.credentials_file, redacted_));
    Open();
    Log()->info("source '{}': {}", redacted_, Describe());
  }

  SourceStatus Next(SourceFrame* out, const std::atomic<bool>& stop) override {
    if (stop.load()) return SourceStatus::kStopped;
    if (!capture_ || !capture_->IsOpened()) return SourceStatus::kLost;
    cv::Mat image;
    // The read blocks at most the read timeout (FFmpeg's), so `stop` is seen within timeout_s.
    const bool ok = capture_->Read(&image);
    if (stop.load()) return SourceStatus::kStopped;
    const double now = SteadyS();
    if (!ok) {
      Log()->warn("source '{}': read failed (the stream ended or the camera went away)", redacted_);
      return Lost();
    }
    if (image.empty() || image.cols != width_ || image.rows != height_) {
      ++bad_;
      if (now - last_bad_warn_s_ >= kWarnIntervalS) {
        last_bad_warn_s_ = now;
        Log()->warn("source '{}': frame {} (bad frames so far: {})", redacted_,
                    image.empty() ? std::string("did not decode")
                                  : fmt::format("is {}x{}, not {}x{}", image.cols, image.rows, width_, height_),
                    bad_);
      }
      // Only bad frames for longer than the timeout: the camera is as good as gone.
      return now - last_frame_s_ > timeout_ms_ / 1000.0 ? Lost() : SourceStatus::kRetry;
    }
    last_frame_s_ = now;
    out->image = std::move(image);
    out->is_linear_float = false;
    out->index = index_++;
    out->timestamp_s = now;
    out->wall_time = NowUnix();
    out->name = "ip frame " + std::to_string(out->index);
    out->dropped_before = 0;
    return SourceStatus::kFrame;
  }

  bool Reconnect(const std::atomic<bool>& stop) override {
    double delay_s = initial_s_, last_warn_s = -1e9;
    for (int attempt = 1;; ++attempt) {
      const auto wake =
          std::chrono::steady_clock::now() +
          std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(delay_s));
      while (std::chrono::steady_clock::now() < wake) {
        if (stop.load()) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      if (stop.load()) return false;
      try {
        Open();
        ++reconnects_;
        Log()->info("source '{}': reconnected after {} attempt(s): {}", redacted_, attempt, Describe());
        return true;
      } catch (const std::exception& e) {
        delay_s = std::min(2 * delay_s, max_s_);
        if (SteadyS() - last_warn_s >= kWarnIntervalS) {
          last_warn_s = SteadyS();
          Log()->warn("source '{}': reconnect attempt {} failed: {}; next in {:.3g} s", redacted_, attempt, e.what(),
                      delay_s);
        }
      }
    }
  }

  std::string Describe() const override {
    return "IP camera '" + redacted_ + "' (" + std::to_string(width_) + "x" + std::to_string(height_) + ", " +
           backend_ + ")";
  }
  bool live() const override { return true; }
  double fps() const override { return fps_ > 0 ? fps_ : stream_fps_; }
  long reconnects() const override { return reconnects_; }
  long bad_frames() const override { return bad_; }

 private:
  // Opens the stream and reads its first frame (which fixes the size); throws naming the redacted URL.
  void Open() {
    if (!capture_) capture_ = NewVideoStream("source '" + redacted_ + "'");
    capture_->Release();
    const std::vector<int> params = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms_, cv::CAP_PROP_READ_TIMEOUT_MSEC,
                                     timeout_ms_};
    if (!capture_->Open(url_, cv::CAP_FFMPEG, params)) throw std::runtime_error("the stream did not open");
    cv::Mat first;
    if (!capture_->Read(&first) || first.empty()) {
      capture_->Release();
      throw std::runtime_error("the stream opened but delivered no frame within " + std::to_string(timeout_ms_) +
                               " ms");
    }
    width_ = first.cols;
    height_ = first.rows;
    stream_fps_ = capture_->Get(cv::CAP_PROP_FPS);
    if (!(stream_fps_ > 0 && stream_fps_ < 1000)) stream_fps_ = 0;
    backend_ = capture_->BackendName();
    last_frame_s_ = SteadyS();
  }

  SourceStatus Lost() {
    if (capture_) capture_->Release();
    return SourceStatus::kLost;
  }

  std::string url_;       // with credentials: never logged
  std::string redacted_;  // for every message
  double fps_;
  int timeout_ms_;
  double initial_s_, max_s_;
  std::unique_ptr<VideoStream> capture_;  // OpenCV's videoio, through the module
  int width_ = 0, height_ = 0;
  double stream_fps_ = 0;
  std::string backend_;
  double last_frame_s_ = 0, last_bad_warn_s_ = -1e9;
  long index_ = 0, bad_ = 0, reconnects_ = 0;
};

}  // namespace

std::string RedactUrl(const std::string& url) {
  const auto [begin, end] = Authority(url);
  if (begin == std::string::npos) return url;
  const std::size_t at = url.rfind('@', end - 1);
  if (at == std::string::npos || at < begin) return url;
  return url.substr(0, begin) + "***" + url.substr(at);
}

std::string UrlWithCredentials(const std::string& url, const std::string& user_password) {
  if (user_password.empty()) return url;
  const auto [begin, end] = Authority(url);
  if (begin == std::string::npos) return url;
  std::size_t host = begin;
  const std::size_t at = url.rfind('@', end - 1);
  if (at != std::string::npos && at >= begin) host = at + 1;
  const std::size_t colon = user_password.find(':');
  const std::string userinfo =
      PercentEncode(user_password.substr(0, colon)) + ":" + PercentEncode(user_password.substr(colon + 1));
  return url.substr(0, begin) + userinfo + "@" + url.substr(host);
}

std::unique_ptr<FrameSource> OpenIpSource(const CameraConfig& camera) { return std::make_unique<IpSource>(camera); }

}  // namespace umbra
