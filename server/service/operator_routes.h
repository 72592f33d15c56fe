// OperatorRoutes: what the metrics port answers (server/http is the listener). GET /metrics is
// Prometheus text (open, as Prometheus scrapes it); /status and /experiments/<name> are the
// operator's pages (service/status_pages.h), read-only, off with server.yaml `status_pages:
// false`; where the server has tokens they need one, sent in the authorization header (any scope
// for /status, report or admin for an experiment), and a token with a robot prefix sees only its
// robots. Everything else is 404 in plain text.
#pragma once

#include <functional>
#include <memory>

#include "engine/batcher.h"
#include "experiment/experiment.h"
#include "http/http_server.h"
#include "metrics/metrics.h"
#include "service/auth.h"

namespace omnid {

struct OperatorSources {
  const Metrics* metrics = nullptr;
  const Batcher* batcher = nullptr;
  std::function<size_t()> sessions;  // open StreamPredict sessions
  std::function<std::shared_ptr<ExperimentRegistry>()> experiments;
  std::function<bool()> serving;
  TokenAuth* auth = nullptr;  // null: the pages are open
  bool pages = true;
};

class OperatorRoutes {
 public:
  explicit OperatorRoutes(OperatorSources sources) : s_(std::move(sources)) {}
  explicit OperatorRoutes(const Metrics* metrics) { s_.metrics = metrics; }
  HttpResponse Handle(const HttpRequest& request) const;

 private:
  HttpResponse Status(const std::string& robot_prefix) const;
  HttpResponse Experiment(const std::string& name) const;
  // Ok, or the 401 / 403 answer for a request without the right token.
  bool Admit(const HttpRequest& request, bool experiment, HttpResponse* refusal,
             std::string* robot_prefix) const;
  OperatorSources s_;
};

}  // namespace omnid
