// OperatorRoutes: what the metrics port answers (server/http is the listener). GET /metrics is
// Prometheus text; / is an index of the pages; everything else is 404 in plain text.
#pragma once

#include "http/http_server.h"
#include "metrics/metrics.h"

namespace omnid {

class OperatorRoutes {
 public:
  explicit OperatorRoutes(const Metrics* metrics) : metrics_(metrics) {}
  HttpResponse Handle(const HttpRequest& request) const;

 private:
  const Metrics* metrics_;
};

}  // namespace omnid
