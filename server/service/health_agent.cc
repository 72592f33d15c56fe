#include "service/health_agent.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>

namespace omnid {

HealthAgent::~HealthAgent() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (fd_ >= 0) close(fd_);
}

Status HealthAgent::Start(const std::string& listen, int* port) {
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos)
    return InvalidArgument("health_agent_listen: expected HOST:PORT, got '" + listen + "'");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  const std::string host = listen.substr(0, colon);
  if (inet_pton(AF_INET, host == "0.0.0.0" || host.empty() ? "0.0.0.0" : host.c_str(),
                &addr.sin_addr) != 1)
    return InvalidArgument("health_agent_listen: '" + host + "' is not an IPv4 address");
  addr.sin_port = htons(uint16_t(std::stoi(listen.substr(colon + 1))));
  fd_ = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const int one = 1;
  setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  if (fd_ < 0 || bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::listen(fd_, 16) != 0)
    return Internal("health agent: cannot listen on " + listen + ": " + std::strerror(errno));
  socklen_t len = sizeof(addr);
  getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  *port = ntohs(addr.sin_port);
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
