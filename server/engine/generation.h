// Generation: one loaded set of policies (and the experiment layer's arm resolver) that requests
// are planned against. A reload builds the next generation beside the current one and swaps it
// in atomically; a request holds its generation until it is answered.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "engine/policy.h"

namespace omnid {

// An experiment arm for one request: weights (expert order), or the policy's gates.
struct ArmChoice {
  bool in_arm = false;
  bool gate = false;
  std::vector<float> weights;
  std::string experiment, arm;
};

// Assigns the request's episode an arm of `experiment` (the request's, else the policy's
// default experiment; in_arm false when neither names one).
using ArmResolver = std::function<Status(const Policy& policy, const std::string& experiment,
                                         const std::string& robot_id, const std::string& episode_id,
                                         ArmChoice* out)>;

// The one answer to a request for a policy that is not loaded (service, batcher, planner).
inline Status NoSuchPolicy(const std::string& name) {
  return NotFound("policy: no policy named '" + name + "'");
}

struct Generation {
  uint64_t id = 0;
  std::map<std::string, std::shared_ptr<Policy>> policies;
  ArmResolver arms;  // null without experiments

  std::shared_ptr<Policy> Find(const std::string& name) const {
    auto it = policies.find(name);
    return it == policies.end() ? nullptr : it->second;
  }
  std::vector<std::string> Names() const {
    std::vector<std::string> out;
    for (const auto& kv : policies) out.push_back(kv.first);
    return out;
  }
};

}  // namespace omnid
