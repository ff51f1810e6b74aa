#include "daemon/web_view.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "daemon/logging.h"
#include "daemon/web_assets.h"
#include "io/image_codec.h"
#include "io/image_io.h"

namespace umbra {
namespace fs = std::filesystem;

double WebNowS() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

// Where the map sits in diff.png: the preview's scale and the margins for the labels.
constexpr int kMapScale = 8;
constexpr int kMarginLeftPx = 44, kMarginTopPx = 10, kMarginRightPx = 16, kMarginBottomPx = 30;

HttpResponse Text(int status, const std::string& body) {
  HttpResponse r;
  r.status = status;
  r.body = body;
  return r;
}

HttpResponse Png(std::string bytes) {
  HttpResponse r;
  r.content_type = "image/png";
  r.body = std::move(bytes);
  return r;
}

// The source frame as 8-bit for a PNG, at most kFrameWidthPx wide. Linear
// float frames get a 1/2.2 power so that they look like the camera's own.
cv::Mat ToDisplay8(const cv::Mat& image, bool is_linear_float) {
  cv::Mat small = image;
  if (image.cols > WebView::kFrameWidthPx) {
    const double f = static_cast<double>(WebView::kFrameWidthPx) / image.cols;
    cv::resize(image, small, cv::Size(), f, f, cv::INTER_AREA);
  }
  cv::Mat out;
  if (small.depth() == CV_8U) {
    out = small.clone();
  } else if (small.depth() == CV_16U) {
    small.convertTo(out, CV_8U, 1.0 / 257);
  } else {
    cv::Mat f;
    small.convertTo(f, CV_32F);
    cv::max(f, 0.0, f);
    cv::min(f, 1.0, f);
    if (is_linear_float) cv::pow(f, 1 / 2.2, f);
    f.convertTo(out, CV_8U, 255);
  }
  return out;
}

// The io/ preview (scaled kMapScale) framed by azimuth / elevation labels and the horizon.
cv::Mat Annotate(const cv::Mat& preview) {
  const int w = preview.cols, h = preview.rows;
  cv::Mat canvas(h + kMarginTopPx + kMarginBottomPx, w + kMarginLeftPx + kMarginRightPx, CV_8UC3,
                 cv::Scalar(32, 32, 32));
  preview.copyTo(canvas(cv::Rect(kMarginLeftPx, kMarginTopPx, w, h)));
  const cv::Scalar text(220, 220, 220), grid(90, 90, 90), horizon(0, 215, 255);  // BGR: horizon amber
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  // Azimuth: column j spans phi in [j, j+1] * 360 / W degrees from +X towards +Y (estimator/conventions.h).
  for (int az = 0; az <= 360; az += 45) {
    const int x = kMarginLeftPx + static_cast<int>(std::lround(az / 360.0 * w));
    cv::line(canvas, {x, kMarginTopPx}, {x, kMarginTopPx + h}, grid, 1);
    const std::string label = std::to_string(az);
    int base = 0;
    const cv::Size size = cv::getTextSize(label, font, 0.4, 1, &base);
    cv::putText(canvas, label, {x - size.width / 2, kMarginTopPx + h + 14}, font, 0.4, text, 1, cv::LINE_AA);
  }
  cv::putText(canvas, "azimuth (deg)", {kMarginLeftPx + w / 2 - 40, kMarginTopPx + h + 27}, font, 0.4, text, 1,
              cv::LINE_AA);
  // Elevation: row 0 is the zenith (+90), the last row the nadir (-90).
  for (int el = 90; el >= -90; el -= 45) {
    const int y = kMarginTopPx + static_cast<int>(std::lround((90.0 - el) / 180.0 * h));
    if (el != 0) cv::line(canvas, {kMarginLeftPx, y}, {kMarginLeftPx + w, y}, grid, 1);
    cv::putText(canvas, std::to_string(el), {4, y + 4}, font, 0.4, text, 1, cv::LINE_AA);
  }
  const int y0 = kMarginTopPx + h / 2;
  cv::line(canvas, {kMarginLeftPx, y0}, {kMarginLeftPx + w, y0}, horizon, 2);
  cv::putText(canvas, "horizon", {kMarginLeftPx + 4, y0 - 5}, font, 0.4, horizon, 1, cv::LINE_AA);
  return canvas;
}

std::string PngString(const cv::Mat& image) {
  const std::vector<std::uint8_t> bytes = EncodePng(image, "the web view's map");
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace

struct WebView::Camera {
  std::string name, state_dir;
  mutable std::mutex mutex;
  std::string status = "{}";
  cv::Mat frame;  // 8-bit, ready to encode
  EnvImage map;
  bool has_map = false;
  double frame_at_s = -1e9, map_at_s = -1e9;  // when the copies were made
  long frame_version = 0, map_version = 0;
  // The PNG cache: the bytes, the version they show and when they were made.
  std::string frame_png, diff_png;
  long frame_png_version = -1, diff_png_version = -1;
  double frame_png_at_s = -1e9, diff_png_at_s = -1e9;
  std::mutex encode_mutex;  // one diff drawing at a time (the scratch file)
};

WebView::WebView(std::vector<std::pair<std::string, std::string>> cameras) {
  for (auto& [name, dir] : cameras) {
    auto c = std::make_unique<Camera>();
    c->name = std::move(name);
    c->state_dir = std::move(dir);
    cameras_.push_back(std::move(c));
  }
}

WebView::~WebView() { Stop(); }

void WebView::Stop() {
  {
    std::lock_guard lock(ring_mutex_);
    stopping_ = true;
  }
  ring_changed_.notify_all();
}

WebView::Camera* WebView::Find(const std::string& name) const {
  for (const auto& c : cameras_)
    if (c->name == name) return c.get();
  return nullptr;
}

void WebView::Touch() const { last_request_s_ = WebNowS(); }

bool WebView::client_connected() const {
  return streams_.load() > 0 || WebNowS() - last_request_s_.load() < kClientIdleS;
}

void WebView::Register(HttpServer* server, const std::string& password_file) {
  if (!password_file.empty()) {
    std::ifstream in(password_file);
    if (!in) throw std::runtime_error("http.password_file: cannot read '" + password_file + "'");
    std::vector<std::string> credentials;
    std::string line;
    while (std::getline(in, line)) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      if (line.empty() || line[0] == '#') continue;
      if (line.find(':') == std::string::npos || line.find(':') == 0)
        throw std::runtime_error("http.password_file '" + password_file + "': a line is not user:password");
      credentials.push_back(line);
    }
    if (credentials.empty())
      throw std::runtime_error("http.password_file '" + password_file + "' holds no user:password");
    server->RequireBasicAuth(std::move(credentials), "umbrad");
  }
  for (const WebAsset& a : WebAssets()) {
    const std::string body(reinterpret_cast<const char*>(a.data), a.size);
    const std::string type = a.content_type;
    auto serve = [this, body, type] {
      Touch();
      HttpResponse r;
      r.content_type = type;
      r.body = body;
      return r;
    };
    server->Get(a.path, serve);
    if (std::string(a.path) == "/assets/index.html") server->Get("/", serve);
  }
  server->Get("/api/status", [this] { return Status(); });
  server->GetPattern("/api/events", [this](const HttpRequest& r) { return Events(r); });
  server->GetStream("/api/events/stream", "text/event-stream", [this](const HttpRequest& r) { return Stream(r); });
  server->GetPattern("/api/cameras/([A-Za-z0-9_-]+)/frame\\.png",
                     [this](const HttpRequest& r) { return Frame(r.matches.at(0)); });
  server->GetPattern("/api/cameras/([A-Za-z0-9_-]+)/diff\\.png",
                     [this](const HttpRequest& r) { return Diff(r.matches.at(0)); });
}

void WebView::AddEvent(const std::string& line) {
  {
    std::lock_guard lock(ring_mutex_);
    ring_.lines.emplace_back(++ring_.seq, line);
    if (ring_.lines.size() > kRingLines) ring_.lines.erase(ring_.lines.begin());
  }
  ring_changed_.notify_all();
}

void WebView::SetStatus(const std::string& camera, const std::string& json_object) {
  Camera* c = Find(camera);
  if (!c) return;
  std::lock_guard lock(c->mutex);
  c->status = json_object;
}

bool WebView::WantsFrame(const std::string& camera, double now_s) const {
  const Camera* c = Find(camera);
  if (!c || !client_connected()) return false;
  std::lock_guard lock(c->mutex);
  return now_s - c->frame_at_s >= kSnapshotIntervalS;
}

bool WebView::WantsMap(const std::string& camera, double now_s) const {
  const Camera* c = Find(camera);
  if (!c || !client_connected()) return false;
  std::lock_guard lock(c->mutex);
  return now_s - c->map_at_s >= kSnapshotIntervalS;
}

void WebView::OfferFrame(const std::string& camera, const cv::Mat& image, bool is_linear_float, double now_s) {
  Camera* c = Find(camera);
  if (!c || image.empty() || !WantsFrame(camera, now_s)) return;
  cv::Mat display = ToDisplay8(image, is_linear_float);  // outside the lock: requests are not held up
  std::lock_guard lock(c->mutex);
  c->frame = std::move(display);
  c->frame_at_s = now_s;
  ++c->frame_version;
}

void WebView::OfferMap(const std::string& camera, EnvImage diff, double now_s) {
  Camera* c = Find(camera);
  if (!c) return;
  std::lock_guard lock(c->mutex);
  c->map = std::move(diff);
  c->has_map = true;
  c->map_at_s = now_s;
  ++c->map_version;
}

HttpResponse WebView::Frame(const std::string& name) {
  Touch();
  Camera* c = Find(name);
  if (!c) return Text(404, "no camera '" + name + "'\n");
  std::lock_guard lock(c->mutex);
  if (c->frame.empty()) return Text(404, "no frame yet\n");
  const double now = WebNowS();
  if (c->frame_png_version != c->frame_version && now - c->frame_png_at_s >= kSnapshotIntervalS) {
    c->frame_png = PngString(c->frame);
    c->frame_png_version = c->frame_version;
    c->frame_png_at_s = now;
  }
  return Png(c->frame_png);
}

HttpResponse WebView::Diff(const std::string& name) {
  Touch();
  Camera* c = Find(name);
  if (!c) return Text(404, "no camera '" + name + "'\n");
  std::lock_guard encode(c->encode_mutex);
  EnvImage map;
  long version = 0;
  {
    std::lock_guard lock(c->mutex);
    if (!c->has_map) return Text(404, "no map yet\n");
    const double now = WebNowS();
    if (c->diff_png_version == c->map_version || now - c->diff_png_at_s < kSnapshotIntervalS) return Png(c->diff_png);
    map = c->map;
    version = c->map_version;
  }
  // io/ draws the preview into a file (the same code as maps/diff_*.png); the labels are added here.
  const std::string scratch = (fs::path(c->state_dir) / ".web_diff.png").string();
  std::string png;
  try {
    WriteEnvPreviewPng(scratch, map, PreviewKind::kDifferential, kMapScale);
    const cv::Mat preview = DecodeImageFile(scratch, ImageColour::kBgr, "map preview");
    png = PngString(Annotate(preview));
  } catch (const std::exception& e) {
    Log()->warn("web: camera '{}': cannot draw the map: {}", name, e.what());
    return Text(500, "cannot draw the map\n");
  }
  std::lock_guard lock(c->mutex);
  c->diff_png = png;
  c->diff_png_version = version;
  c->diff_png_at_s = WebNowS();
  return Png(std::move(png));
}

HttpResponse WebView::Status() const {
  Touch();
  std::string body = "{\"cameras\":[";
  for (std::size_t i = 0; i < cameras_.size(); ++i) {
    const Camera& c = *cameras_[i];
    std::lock_guard lock(c.mutex);
    std::string s = c.status;
    // The map's place in diff.png, so that the page can put the events over it.
    if (c.has_map) {
      const int w = c.map.width * kMapScale, h = c.map.height * kMapScale;
      const std::string plot = "\"map_plot\":{\"x\":" + std::to_string(kMarginLeftPx) +
                               ",\"y\":" + std::to_string(kMarginTopPx) + ",\"w\":" + std::to_string(w) +
                               ",\"h\":" + std::to_string(h) + "}";
      s = s.size() > 2 ? s.substr(0, s.size() - 1) + "," + plot + "}" : "{" + plot + "}";
    }
    body += (i ? "," : "") + s;
  }
  body += "]}\n";
  HttpResponse r;
  r.content_type = "application/json";
  r.body = std::move(body);
  return r;
}

std::uint64_t WebView::LinesAfter(std::uint64_t since, std::vector<std::pair<std::uint64_t, std::string>>* out) const {
  std::lock_guard lock(ring_mutex_);
  for (const auto& line : ring_.lines)
    if (line.first > since) out->push_back(line);
  return ring_.seq;
}

HttpResponse WebView::Events(const HttpRequest& request) const {
  Touch();
  std::uint64_t since = 0;
  if (const auto it = request.params.find("since"); it != request.params.end()) {
    try {
      since = std::stoull(it->second);
    } catch (const std::exception&) {
      return Text(400, "since must be a non-negative integer\n");
    }
  }
  std::vector<std::pair<std::uint64_t, std::string>> lines;
  const std::uint64_t last = LinesAfter(since, &lines);
  std::string body = "{\"next\":" + std::to_string(last) + ",\"events\":[";
  for (std::size_t i = 0; i < lines.size(); ++i)
    body += (i ? "," : "") + std::string("{\"seq\":") + std::to_string(lines[i].first) +
            ",\"event\":" + lines[i].second + "}";
  body += "]}\n";
  HttpResponse r;
  r.content_type = "application/json";
  r.body = std::move(body);
  return r;
}

HttpServer::StreamStep WebView::Stream(const HttpRequest& request) {
  Touch();
  // Counts the client for as long as the step lives (the server destroys it when the response ends).
  struct Session {
    WebView* view;
    std::uint64_t last_seq = 0;
    bool started = false;
    double last_write_s = 0;
    explicit Session(WebView* v) : view(v) { ++view->streams_; }
    ~Session() { --view->streams_; }
  };
  auto session = std::make_shared<Session>(this);
  {
    std::lock_guard lock(ring_mutex_);
    session->last_seq = ring_.seq;  // only new lines, unless since= asks for the ring's
  }
  // A reconnecting EventSource sends the last id it saw; a first connection may ask with since=.
  std::string from;
  if (const auto h = request.headers.find("Last-Event-ID"); h != request.headers.end()) {
    from = h->second;
  } else if (const auto p = request.params.find("since"); p != request.params.end()) {
    from = p->second;
  }
  if (!from.empty()) {
    try {
      session->last_seq = std::stoull(from);
    } catch (const std::exception&) {
      // not a number: only new lines
    }
  }
  return [this, session](const HttpServer::StreamWrite& write) {
    if (!session->started) {
      session->started = true;
      session->last_write_s = WebNowS();
      if (!write("retry: 2000\n\n")) return false;
    }
    {
      std::unique_lock lock(ring_mutex_);
      ring_changed_.wait_for(lock, std::chrono::seconds(1), [&] { return stopping_ || ring_.seq > session->last_seq; });
      if (stopping_) return false;
    }
    std::vector<std::pair<std::uint64_t, std::string>> lines;
    LinesAfter(session->last_seq, &lines);
    std::string chunk;
    for (const auto& [seq, line] : lines) {
      chunk += "id: " + std::to_string(seq) + "\ndata: " + line + "\n\n";
      session->last_seq = seq;
    }
    // A comment now and then: a client that left is noticed when the write fails.
    const double now = WebNowS();
    if (chunk.empty() && now - session->last_write_s >= 5) chunk = ": keep-alive\n\n";
    if (chunk.empty()) return true;
    session->last_write_s = now;
    Touch();
    return write(chunk);
  };
}

}  // namespace umbra
