#include "daemon/http_server.h"

#include <sys/socket.h>

#include <chrono>
#include <stdexcept>
#include <thread>

#include <httplib.h>

namespace umbra {

struct HttpServer::Impl {
  httplib::Server server;
};

HttpServer::HttpServer() : impl_(std::make_unique<Impl>()) {
  // Each open event stream holds a thread of the pool: more than the default
  // (max(8, cores - 1)) so that a few browser tabs leave room for /metrics.
  impl_->server.new_task_queue = [] { return new httplib::ThreadPool(16); };
  // SO_REUSEADDR only: cpp-httplib's default adds SO_REUSEPORT, which would let a
  // second daemon share the port silently instead of failing to bind.
  impl_->server.set_socket_options([](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
}

HttpServer::~HttpServer() { Stop(); }

namespace {

// cpp-httplib takes a regular expression: escape the path so it matches exactly.
std::string EscapePath(const std::string& path) {
  std::string pattern;
  for (char c : path) {
    if (std::string("\\^$.|?*+()[]{}").find(c) != std::string::npos) pattern += '\\';
    pattern += c;
  }
  return pattern;
}

HttpRequest ToRequest(const httplib::Request& req) {
  HttpRequest r;
  r.path = req.path;
  for (std::size_t i = 1; i < req.matches.size(); ++i) r.matches.push_back(req.matches[i].str());
  for (const auto& [key, value] : req.params) r.params[key] = value;
  for (const auto& [key, value] : req.headers) r.headers[key] = value;
  return r;
}

std::string DecodeBase64(const std::string& in) {
  static const std::string kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  int bits = 0, value = 0;
  for (char c : in) {
    if (c == '=') break;
    const std::size_t d = kAlphabet.find(c);
    if (d == std::string::npos) return "";  // not base64: no credential matches ""
    value = (value << 6) | static_cast<int>(d);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((value >> bits) & 0xff);
    }
  }
  return out;
}

// Equal strings, in a time that depends on the lengths only (no early exit on the first difference).
bool ConstantTimeEqual(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (std::size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

void HttpServer::Get(const std::string& path, Handler handler) {
  impl_->server.Get(EscapePath(path), [handler = std::move(handler)](const httplib::Request&, httplib::Response& res) {
    const HttpResponse r = handler();
    res.status = r.status;
    res.set_content(r.body, r.content_type.c_str());
  });
}

void HttpServer::GetPattern(const std::string& pattern, RequestHandler handler) {
  impl_->server.Get(pattern, [handler = std::move(handler)](const httplib::Request& req, httplib::Response& res) {
    const HttpResponse r = handler(ToRequest(req));
    res.status = r.status;
    res.set_content(r.body, r.content_type.c_str());
  });
}

void HttpServer::GetStream(const std::string& path, const std::string& content_type, StreamHandler handler) {
  impl_->server.Get(EscapePath(path), [handler = std::move(handler), content_type](const httplib::Request& req,
                                                                                    httplib::Response& res) {
    // Shared: cpp-httplib may copy the provider; the step (and what it owns) lives until the releaser.
    auto step = std::make_shared<StreamStep>(handler(ToRequest(req)));
    res.set_header("Cache-Control", "no-cache");
    res.set_chunked_content_provider(
        content_type,
        [step](std::size_t, httplib::DataSink& sink) {
          if (!*step) return false;
          const StreamWrite write = [&sink](const std::string& chunk) {
            return sink.is_writable() && sink.write(chunk.data(), chunk.size());
          };
          if ((*step)(write) && sink.is_writable()) return true;
          sink.done();
          return true;
        },
        [step](bool) { *step = nullptr; });
  });
}

void HttpServer::RequireBasicAuth(std::vector<std::string> credentials, const std::string& realm) {
  impl_->server.set_pre_routing_handler([credentials = std::move(credentials), realm](const httplib::Request& req,
                                                                                     httplib::Response& res) {
    const std::string header = req.get_header_value("Authorization");
    const std::string prefix = "Basic ";
    if (header.rfind(prefix, 0) == 0) {
      const std::string given = DecodeBase64(header.substr(prefix.size()));
      bool ok = false;
      for (const std::string& c : credentials) ok |= !given.empty() && ConstantTimeEqual(given, c);
      if (ok) return httplib::Server::HandlerResponse::Unhandled;
    }
    res.status = 401;
    res.set_header("WWW-Authenticate", "Basic realm=\"" + realm + "\", charset=\"UTF-8\"");
    res.set_content("authentication required\n", "text/plain; charset=utf-8");
    return httplib::Server::HandlerResponse::Handled;
  });
}

void HttpServer::Start(const std::string& host, int port) {
  if (thread_.joinable()) throw std::logic_error("HttpServer::Start called twice");
  const int bound = port == 0 ? impl_->server.bind_to_any_port(host.c_str()) : impl_->server.bind_to_port(host.c_str(), port)
                                                                                  ? port
                                                                                  : -1;
  if (bound <= 0) throw std::runtime_error("http: cannot listen on " + host + ":" + std::to_string(port));
  port_ = bound;
  thread_ = std::thread([this] { impl_->server.listen_after_bind(); });
  // Stop() before the loop runs would not reach it (cpp-httplib stops only a running server).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (!impl_->server.is_running() && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

void HttpServer::Stop() {
  if (!thread_.joinable()) return;
  impl_->server.stop();
  thread_.join();
}

}  // namespace umbra
