// umbrad's live web view (docs/WEB.md): one page at `/` and a small JSON
// API on an HttpServer (daemon/http_server.h), read only:
//   GET /                              the page (daemon/web_assets/, built into the binary)
//   GET /assets/NAME                   its script and style sheet
//   GET /api/status                    {"cameras":[STATE...]}: per camera the MQTT state object
//                                      (daemon/pipeline/monitor_sink.h) plus latency_ms,
//                                      filter_latency_s and map_plot {x, y, w, h} (where the
//                                      map sits in diff.png, pixels)
//   GET /api/events?since=ID           {"next":N,"events":[{"seq":K,"event":LINE}...]}: the ring's
//                                      lines with seq > ID (the ring keeps the last kRingLines)
//   GET /api/events/stream?since=ID    Server-Sent Events: "id: K" + "data: LINE" per event line
//   GET /api/cameras/NAME/frame.png    the latest camera frame (8-bit, at most kFrameWidthPx wide)
//   GET /api/cameras/NAME/diff.png     the latest differential map (io/ preview: blue blocked,
//                                      red revealed) with azimuth / elevation labels and the horizon
// The pipeline offers frames and maps on every frame; they are copied at
// most every kSnapshotIntervalS per camera and only while a client is
// connected (an open event stream, or any request in the last kClientIdleS),
// and PNGs are encoded lazily on request, cached kSnapshotIntervalS.
//
// Thread-safety: every method may be called from any thread (one mutex for
// the ring and one per camera); Register before the server starts.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "daemon/http_server.h"
#include "io/exr_io.h"

namespace umbra {

class WebView {
 public:
  static constexpr double kSnapshotIntervalS = 0.5;  // frame / map copies and PNG cache, per camera
  static constexpr double kClientIdleS = 5;          // a plain request keeps snapshots coming this long
  static constexpr std::size_t kRingLines = 1000;    // event lines kept for /api/events
  static constexpr int kFrameWidthPx = 640;

  // `cameras`: (name, state_dir) of every configured camera; the diff
  // preview is drawn through a scratch file STATE_DIR/.web_diff.png.
  explicit WebView(std::vector<std::pair<std::string, std::string>> cameras);
  ~WebView();  // Stop()

  // Adds the routes to `server`; with a non-empty `password_file` (lines
  // user:password) every path needs HTTP basic auth. Throws
  // std::runtime_error when the file cannot be read or holds no credential.
  void Register(HttpServer* server, const std::string& password_file);
  // Ends the event streams (before the server stops: their threads return within a second).
  void Stop();

  // An event line (EventToJson) for the ring and the streams.
  void AddEvent(const std::string& line);
  // The camera's status object (a JSON object text), replaced whole.
  void SetStatus(const std::string& camera, const std::string& json_object);
  // True when a frame or map offered now would be kept (a client is
  // connected and the camera's last copy is older than kSnapshotIntervalS).
  bool WantsFrame(const std::string& camera, double now_s) const;
  bool WantsMap(const std::string& camera, double now_s) const;
  // Copies the source frame (8U/16U grey or BGR, or 32F linear), scaled down.
  void OfferFrame(const std::string& camera, const cv::Mat& image, bool is_linear_float, double now_s);
  // Keeps the differential env map (luminance sign: < 0 blocked).
  void OfferMap(const std::string& camera, EnvImage diff, double now_s);

  // Connected clients: open event streams, and whether any request came in the last kClientIdleS.
  int stream_clients() const { return streams_.load(); }
  bool client_connected() const;

 private:
  struct Camera;
  struct Ring {
    std::uint64_t seq = 0;                                     // of the last line added
    std::vector<std::pair<std::uint64_t, std::string>> lines;  // oldest first, at most kRingLines
  };

  Camera* Find(const std::string& name) const;
  void Touch() const;  // a request arrived
  HttpResponse Frame(const std::string& name);
  HttpResponse Diff(const std::string& name);
  HttpResponse Status() const;
  HttpResponse Events(const HttpRequest& request) const;
  HttpServer::StreamStep Stream(const HttpRequest& request);
  // Lines with seq > since (appended to *out), and the last seq.
  std::uint64_t LinesAfter(std::uint64_t since, std::vector<std::pair<std::uint64_t, std::string>>* out) const;

  std::vector<std::unique_ptr<Camera>> cameras_;
  mutable std::mutex ring_mutex_;
  std::condition_variable ring_changed_;
  Ring ring_;
  bool stopping_ = false;  // under ring_mutex_
  std::atomic<int> streams_{0};
  mutable std::atomic<double> last_request_s_{-1e9};  // steady clock seconds
};

// Steady-clock seconds, the clock WebView's now_s arguments use.
double WebNowS();

}  // namespace umbra
