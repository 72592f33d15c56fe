#include "http/http_server.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstring>

#include "common/listen_socket.h"

namespace omnid {
namespace {

using Clock = std::chrono::steady_clock;

int MillisLeft(Clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
  return left.count() <= 0 ? 0 : int(left.count());
}

void WriteAll(int fd, const std::string& data, Clock::time_point deadline) {
  size_t off = 0;
  while (off < data.size()) {
    pollfd p{fd, POLLOUT, 0};
    const int wait = MillisLeft(deadline);
    if (wait == 0 || poll(&p, 1, wait) <= 0) return;
    const ssize_t n = send(fd, data.data() + off, data.size() - off, MSG_NOSIGNAL);
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) continue;
    if (n <= 0) return;
    off += size_t(n);
  }
}

std::string Serialize(const HttpResponse& r, bool with_body) {
  std::string out = "HTTP/1.1 " + std::to_string(r.status) + " " + HttpReason(r.status) + "\r\n";
  out += "Content-Type: " + r.content_type + "\r\n";
  out += "Content-Length: " + std::to_string(r.body.size()) + "\r\n";
  out += "Connection: close\r\nX-Content-Type-Options: nosniff\r\n";
  for (const auto& [k, v] : r.headers) out += k + ": " + v + "\r\n";
  out += "\r\n";
  if (with_body) out += r.body;
  return out;
}

HttpResponse Plain(int status, const std::string& text) {
  HttpResponse r;
  r.status = status;
  r.body = text + "\n";
  return r;
}

// Where the head ends in `buf` (the index of the blank line) and how long the terminator is.
bool FindHeadEnd(const std::string& buf, size_t* end, size_t* skip) {
  const size_t crlf = buf.find("\r\n\r\n"), lf = buf.find("\n\n");
  if (crlf == std::string::npos && lf == std::string::npos) return false;
  if (lf == std::string::npos || (crlf != std::string::npos && crlf < lf)) {
    *end = crlf;
    *skip = 4;
  } else {
    *end = lf;
    *skip = 2;
  }
  return true;
}

}  // namespace

struct HttpServer::Reading {
  int fd = -1;
  Clock::time_point deadline;
  std::string buf;
  bool head_done = false;
  HttpRequest request;
  size_t body_have = 0;
};

const char* HttpReason(int status) {
  switch (status) {
    case 200: return "OK";
    case 302: return "Found";
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 403: return "Forbidden";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 408: return "Request Timeout";
    case 413: return "Content Too Large";
    case 414: return "URI Too Long";
    case 431: return "Request Header Fields Too Large";
    case 500: return "Internal Server Error";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    case 505: return "HTTP Version Not Supported";
  }
  return "Unknown";
}

HttpServer::~HttpServer() {
  Stop();
}

Status HttpServer::Start(const std::string& listen, const std::string& key, HttpHandler handler,
                         const HttpServerOptions& options, int* port) {
  handler_ = std::move(handler);
  options_ = options;
  if (Status s = OpenListenSocket(listen, key, 256, &listen_fd_, port); !s.ok()) return s;
  fcntl(listen_fd_, F_SETFL, fcntl(listen_fd_, F_GETFL) | O_NONBLOCK);
  poller_ = std::thread([this] { PollLoop(); });
  for (int i = 0; i < std::max(1, options_.threads); ++i)
    workers_.emplace_back([this] { WorkerLoop(); });
  return Status::Ok();
}

void HttpServer::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stop_ || listen_fd_ < 0) return;
    stop_ = true;
  }
  cv_.notify_all();
  if (poller_.joinable()) poller_.join();
  for (auto& w : workers_)
    if (w.joinable()) w.join();
  for (const Ready& r : queue_) close(r.fd);
  queue_.clear();
  close(listen_fd_);
  listen_fd_ = -1;
}

void HttpServer::PollLoop() {
  std::vector<Reading> open;
  std::vector<pollfd> fds;
  while (true) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stop_) break;
    }
    fds.assign(1, pollfd{listen_fd_, POLLIN, 0});
    for (const Reading& c : open) fds.push_back(pollfd{c.fd, POLLIN, 0});
    if (poll(fds.data(), nfds_t(fds.size()), 100) < 0 && errno != EINTR) break;
    std::vector<Reading> still;
    const auto now = Clock::now();
    for (size_t i = 0; i < open.size(); ++i) {
      Reading& c = open[i];
      const bool done = (fds[i + 1].revents != 0 && Receive(&c));
      if (done) continue;
      if (now > c.deadline) {
        close(c.fd);  // too slow: a whole request must arrive within head_timeout_s
        continue;
      }
      still.push_back(std::move(c));
    }
    open = std::move(still);
    if (fds[0].revents & POLLIN) Accept(&open);
  }
  for (const Reading& c : open) close(c.fd);
}

void HttpServer::Accept(std::vector<Reading>* open) {
  while (true) {
    const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC | SOCK_NONBLOCK);
    if (fd < 0) return;
    if (int(open->size()) + queued_.load() >= options_.max_connections) {
      const std::string busy = Serialize(Plain(503, "busy: too many connections"), true);
      (void)!send(fd, busy.data(), busy.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      close(fd);
      continue;
    }
    Reading c;
    c.fd = fd;
    c.deadline = Clock::now() + std::chrono::milliseconds(int64_t(options_.head_timeout_s * 1000));
    open->push_back(std::move(c));
  }
}

bool HttpServer::Receive(Reading* c) {
  char chunk[8192];
  const ssize_t n = recv(c->fd, chunk, sizeof(chunk), 0);
  if (n < 0 && (errno == EAGAIN || errno == EINTR)) return false;
  if (n <= 0) {  // closed (or half-closed) before a whole request: nothing to answer
    close(c->fd);
    return true;
  }
  if (c->head_done) {
    c->body_have += size_t(n);
  } else {
    c->buf.append(chunk, size_t(n));
    size_t end = 0, skip = 0;
    if (!FindHeadEnd(c->buf, &end, &skip)) {
      if (c->buf.size() <= options_.limits.max_head_bytes + 4) return false;
      Dispatch(Ready{
          c->fd,
          {},
          431,
          "the request head exceeds " + std::to_string(options_.limits.max_head_bytes) + " bytes"});
      return true;
    }
    Ready r{c->fd, {}, 0, {}};
    r.status = ParseRequestHead(std::string_view(c->buf).substr(0, end), options_.limits,
                                &c->request, &r.error);
    if (r.status == 0 && c->request.content_length > options_.max_body_bytes) {
      r.status = 413;
      r.error = "the body exceeds " + std::to_string(options_.max_body_bytes) + " bytes";
    }
    if (r.status != 0) return Dispatch(std::move(r)), true;
    c->head_done = true;
    c->body_have = c->buf.size() - end - skip;
  }
  if (c->body_have < c->request.content_length) return false;
  Dispatch(Ready{c->fd, std::move(c->request), 0, {}});
  return true;
}

void HttpServer::Dispatch(Ready r) {
  std::lock_guard<std::mutex> lock(mu_);
  queue_.push_back(std::move(r));
  queued_.fetch_add(1);
  cv_.notify_one();
}

void HttpServer::WorkerLoop() {
  while (true) {
    Ready r;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;
      r = std::move(queue_.front());
      queue_.pop_front();
    }
    Answer(r);
    close(r.fd);
    queued_.fetch_sub(1);
  }
}

void HttpServer::Answer(const Ready& r) {
  const auto deadline =
      Clock::now() + std::chrono::milliseconds(int64_t(options_.write_timeout_s * 1000));
  if (r.status != 0) return WriteAll(r.fd, Serialize(Plain(r.status, r.error), true), deadline);
  const HttpRequest& req = r.request;
  const bool head_only = req.method == "HEAD";
  HttpResponse out;
  if (req.method != "GET" && !head_only) {
    out = Plain(405, "method " + req.method + " is not allowed (GET, HEAD)");
    out.headers.emplace_back("Allow", "GET, HEAD");
  } else {
    try {
      out = handler_(req);
    } catch (const std::exception& e) {
      out = Plain(500, std::string("internal error: ") + e.what());
    }
  }
  WriteAll(r.fd, Serialize(out, !head_only), deadline);
}

}  // namespace omnid
