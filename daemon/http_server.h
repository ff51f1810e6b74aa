// A small HTTP/1.1 server (cpp-httplib) on its own thread, for umbrad's
// GET /metrics and the web view (daemon/web_view.h): handlers are
// registered by path (or path pattern) before Start(), each returns a
// status, a content type and a body; a stream handler keeps writing a
// chunked body (Server-Sent Events) until it or the client ends. Optional
// HTTP basic auth guards every path. Only GET is routed; anything else is
// 404/405 as cpp-httplib answers it. httplib.h stays out of this header.
//
// Thread-safety: Get() before Start() from one thread; handlers run on the
// server's threads (cpp-httplib's pool) and must be thread-safe. Stop() and
// the destructor may be called from any one thread.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace umbra {

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

struct HttpRequest {
  std::string path;
  std::vector<std::string> matches;           // GetPattern: the pattern's groups (matches[0] = group 1)
  std::map<std::string, std::string> params;  // the query string, decoded (the last value of a repeated key)
  std::map<std::string, std::string> headers;  // request headers as sent (names case as sent)
};

class HttpServer {
 public:
  using Handler = std::function<HttpResponse()>;
  using RequestHandler = std::function<HttpResponse(const HttpRequest&)>;
  // Writes one chunk to the client; false once the client is gone.
  using StreamWrite = std::function<bool(const std::string&)>;
  // One step of a stream: writes what it has (may block briefly, e.g. up to
  // a second waiting for data) and returns false to end the response.
  using StreamStep = std::function<bool(const StreamWrite&)>;
  // Called once per request on a server thread; the step it returns is
  // called until it returns false or the client leaves, then destroyed.
  using StreamHandler = std::function<StreamStep(const HttpRequest&)>;

  HttpServer();
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Serves GET `path` (exact match) with `handler`. Before Start() only.
  void Get(const std::string& path, Handler handler);
  // Serves GET paths matching the ECMAScript regular expression `pattern`
  // (whole path) with `handler`. Before Start() only.
  void GetPattern(const std::string& pattern, RequestHandler handler);
  // Serves GET `path` (exact) as a chunked stream of `content_type`. Before Start() only.
  void GetStream(const std::string& path, const std::string& content_type, StreamHandler handler);
  // Requires HTTP basic auth on every path: `credentials` holds the accepted
  // "user:password" strings. Anything else gets 401 with WWW-Authenticate
  // naming `realm`. Before Start() only; never logs the credentials.
  void RequireBasicAuth(std::vector<std::string> credentials, const std::string& realm);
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
