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
  // SO_REUSEADDR only: cpp-httplib's default adds SO_REUSEPORT, which would let a
  // second daemon share the port silently instead of failing to bind.
  impl_->server.set_socket_options([](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Get(const std::string& path, Handler handler) {
  // cpp-httplib takes a regular expression: escape the path so it matches exactly.
  std::string pattern;
  for (char c : path) {
    if (std::string("\\^$.|?*+()[]{}").find(c) != std::string::npos) pattern += '\\';
    pattern += c;
  }
  impl_->server.Get(pattern, [handler = std::move(handler)](const httplib::Request&, httplib::Response& res) {
    const HttpResponse r = handler();
    res.status = r.status;
    res.set_content(r.body, r.content_type.c_str());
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
