// The experiment layer's own request and report types. The service maps them to and from the
// proto (service/mapping.h); nothing under server/experiment includes a proto header.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace omnid {

// One episode's outcome, as a robot reports it.
struct OutcomeReport {
  std::string experiment, robot_id, episode_id;
  bool success = false;
  double reward = 0;  // in [0, 1]
  std::map<std::string, double> metrics;
};

struct OutcomeAck {
  bool duplicate = false;  // this episode was recorded before (counted once)
  std::string arm;
};

struct ArmSummary {
  std::string name;
  int64_t episodes = 0, successes = 0;
  double success_rate = 0, ci95_low = 0, ci95_high = 0, mean_reward = 0, traffic_share = 0;
  double latency_p50_ms = 0, latency_p95_ms = 0, p_value_vs_control = 1;
  std::map<std::string, float> weights;  // expert -> weight (empty for a gate arm)
};

struct ExperimentSummary {
  std::string name, policy, mode, control_arm;
  std::vector<ArmSummary> arms;  // in the config's order
};

}  // namespace omnid
