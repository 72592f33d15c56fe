// The operator's pages on the metrics port (docs/operations.md): a status overview and one page
// per experiment, plain HTML with the pictures drawn here as SVG, refreshing themselves every 2 s
// (a meta refresh: no script, nothing fetched from the network). Every client-supplied string
// (robot ids, policy and experiment names, error messages, metric labels) is HTML-escaped.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "experiment/experiment_types.h"
#include "metrics/metrics.h"

namespace omnid {

struct StatusView {
  uint64_t generation = 0;
  bool serving = true;
  struct Expert {
    std::string name, model, plugin, family;
    bool vjp = false;
  };
  struct Policy {
    std::string name, sampler, composition, gates, real_time;
    std::vector<Expert> experts;
  };
  std::vector<Policy> policies;
  int inflight = 0;
  size_t sessions = 0;
  std::vector<RobotActivity> robots;  // those the reader may see
  std::vector<LatencySummary> latencies;
  std::vector<CounterSample> stages;    // omnid_stage_seconds_total
  std::vector<CounterSample> requests;  // omnid_requests_total
  std::vector<ErrorRecord> errors;
  std::vector<std::string> experiments;
  double now = 0;  // unix seconds
};

std::string RenderStatusPage(const StatusView& v);

struct ExperimentView {
  ExperimentSummary report;
  std::vector<std::string> arms;                // in index order
  std::vector<std::pair<double, int>> history;  // (unix time, arm) of this replica's assignments
  double now = 0;
};

std::string RenderExperimentPage(const ExperimentView& v);

// Each arm's probability of having the highest success rate under independent Beta(1 + s,
// 1 + f) posteriors (numerical integration), in `arms` order.
std::vector<double> ProbabilityBest(
    const std::vector<std::pair<int64_t, int64_t>>& successes_trials);

}  // namespace omnid
