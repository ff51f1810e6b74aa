// A small HTTP/1.1 server (cpp-httplib) on its own thread, for umbrad's
// GET /metrics and whatever else the daemon serves later: handlers are
// registered by path before Start(), each returns a status, a content type
// and a body. Only GET is routed; anything else is 404/405 as cpp-httplib
// answers it. httplib.h stays out of this header.
//
// Thread-safety: Get() before Start() from one thread; handlers run on the
// server's threads (cpp-httplib's pool) and must be thread-safe. Stop() and
// the destructor may be called from any one thread.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <thread>

namespace umbra {

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

class HttpServer {
 public:
  using Handler = std::function<HttpResponse()>;

  HttpServer();
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Serves GET `path` (exact match) with `handler`. Before Start() only.
  void Get(const std::string& path, Handler handler);
  // Binds HOST:PORT (port 0 = any free port) and starts serving on a thread.
  // Throws std::runtime_error naming the address when it cannot bind.
  void Start(const std::string& host, int port);
  // Stops serving and joins the thread; idempotent.
  void Stop();
  // The bound port (the chosen one when Start was given 0); 0 before Start.
  int port() const { return port_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::thread thread_;
  int port_ = 0;
};

}  // namespace umbra
