// HealthAgent: HAProxy's agent-check protocol on a TCP port (server.yaml `health_agent_listen`).
// On each connection it writes the server's grpc.health.v1 status as one line, "up" while
// SERVING and "down" while loading or draining, then closes. HAProxy 2.6 cannot send the binary
// body of a gRPC health request, so deploy/haproxy checks each replica's gRPC port at the
// connection level and asks this agent for the service's state (docs/deploy.md).
#pragma once

#include <atomic>
#include <string>
#include <thread>

#include "common/status.h"

namespace omnid {

class HealthAgent {
 public:
  ~HealthAgent();
  // Listens on host:port (port 0 picks one); *port gets the bound port.
  Status Start(const std::string& listen, int* port);
  void SetServing(bool serving) { serving_ = serving; }

 private:
  void Loop();
  int fd_ = -1;
  std::atomic<bool> serving_{false}, stop_{false};
  std::thread thread_;
};

}  // namespace omnid
