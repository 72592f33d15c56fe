#include "common/listen_socket.h"

#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace omnid {
namespace {

bool SplitHostPort(const std::string& listen, std::string* host, std::string* port) {
  const size_t colon = listen.rfind(':');
  if (colon == std::string::npos || colon + 1 == listen.size()) return false;
  *host = listen.substr(0, colon);
  *port = listen.substr(colon + 1);
  if (host->size() >= 2 && host->front() == '[' && host->back() == ']')
    *host = host->substr(1, host->size() - 2);
  for (char c : *port)
    if (c < '0' || c > '9') return false;
  return port->size() <= 5 && std::stoi(*port) <= 65535;
}

}  // namespace

Status OpenListenSocket(const std::string& listen, const std::string& key, int backlog, int* fd,
                        int* port) {
  std::string host, service;
  if (!SplitHostPort(listen, &host, &service))
    return InvalidArgument(key + ": expected HOST:PORT, got '" + listen + "'");
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* found = nullptr;
  if (int rc = getaddrinfo(host.empty() ? nullptr : host.c_str(), service.c_str(), &hints, &found);
      rc != 0)
    return InvalidArgument(key + ": cannot resolve '" + host + "': " + gai_strerror(rc));
  std::string why = "no address";
  *fd = -1;
  for (addrinfo* a = found; a != nullptr && *fd < 0; a = a->ai_next) {
    const int s = socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
    if (s < 0) continue;
    const int one = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    if (bind(s, a->ai_addr, a->ai_addrlen) == 0 && ::listen(s, backlog) == 0) {
      *fd = s;
    } else {
      why = std::strerror(errno);
      close(s);
    }
  }
  freeaddrinfo(found);
  if (*fd < 0) return Internal(key + ": cannot listen on " + listen + ": " + why);
  sockaddr_storage addr{};
  socklen_t len = sizeof(addr);
  getsockname(*fd, reinterpret_cast<sockaddr*>(&addr), &len);
  *port = addr.ss_family == AF_INET6 ? ntohs(reinterpret_cast<sockaddr_in6*>(&addr)->sin6_port)
                                     : ntohs(reinterpret_cast<sockaddr_in*>(&addr)->sin_port);
  return Status::Ok();
}

}  // namespace omnid
