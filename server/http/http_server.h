// HttpServer: the server's own small HTTP/1.x listener (metrics, status pages). It replaces
// prometheus-cpp's civetweb Exposer, whose worker threads have a fixed 100 KB stack (Debian builds
// civetweb with USE_STACK_SIZE=102400) from which glibc carves each thread's static TLS: 64 KB in
// omnid-server, 60 KB of it OpenBLAS's (pulled in by OpenCV), so civetweb's 404 page overflowed
// the rest and took the process down (docs/hardening.md, "The metrics listener").
//
// One request per connection (Connection: close). One thread polls every open connection and
// reads its request (head and body, size-limited, each connection with its own deadline, so slow
// or half-closed clients hold no worker); whole requests go to a few worker threads with ordinary
// stacks that run the handler and write the answer. Past max_connections a new connection gets
// 503. Only GET and HEAD reach the handler.
// Thread contract: the handler is called from the worker threads concurrently.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "common/status.h"
#include "http/http_request.h"

namespace omnid {

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // extra headers
};

using HttpHandler = std::function<HttpResponse(const HttpRequest&)>;

struct HttpServerOptions {
  int threads = 2;
  int max_connections = 512;    // open connections (reading or queued); more get 503
  double head_timeout_s = 5.0;  // the whole request head (and body) must arrive within this
  double write_timeout_s = 10.0;
  size_t max_body_bytes = 64 * 1024;
  HttpLimits limits;
};

class HttpServer {
 public:
  HttpServer() = default;
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Listens on `listen` (HOST:PORT; `key` names the setting in errors) and serves with `handler`.
  Status Start(const std::string& listen, const std::string& key, HttpHandler handler,
               const HttpServerOptions& options, int* port);
  // Stops accepting, finishes the connections being served, joins the threads.
  void Stop();

 private:
  struct Reading;  // a connection whose request is still arriving
  struct Ready {   // a whole request, or an early answer (status != 0)
    int fd = -1;
    HttpRequest request;
    int status = 0;
    std::string error;
  };
  void PollLoop();
  void Accept(std::vector<Reading>* open);
  // Reads what arrived on `c`; true when it is done reading (dispatched or closed).
  bool Receive(Reading* c);
  void Dispatch(Ready r);
  void WorkerLoop();
  void Answer(const Ready& r);

  HttpHandler handler_;
  HttpServerOptions options_;
  int listen_fd_ = -1;
  std::thread poller_;
  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Ready> queue_;
  std::atomic<int> queued_{0};
  bool stop_ = false;
};

// The status line's reason phrase ("Not Found").
const char* HttpReason(int status);

}  // namespace omnid
