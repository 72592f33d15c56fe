#include "service/health_agent.h"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>

#include "common/listen_socket.h"

namespace omnid {

HealthAgent::~HealthAgent() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (fd_ >= 0) close(fd_);
}

Status HealthAgent::Start(const std::string& listen, int* port) {
  if (Status s = OpenListenSocket(listen, "health_agent_listen", 16, &fd_, port); !s.ok()) return s;
  thread_ = std::thread([this] { Loop(); });
  return Status::Ok();
}

void HealthAgent::Loop() {
  while (!stop_) {
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, 200) <= 0) continue;
    const int c = accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) continue;
    const char* line = serving_ ? "up\n" : "down\n";
    (void)!write(c, line, std::strlen(line));
    close(c);
  }
}

}  // namespace omnid
