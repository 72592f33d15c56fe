// Gate: the C++ owner of one gate plugin instance (weights per row over a policy's experts).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"
#include "plugin/expert.h"
#include "plugin/plugin_object.h"

namespace omnid {

// The bound the server sets on per-robot state a plugin keeps (server.yaml limits).
struct RobotStateLimits {
  int64_t max_robots = 0;  // 0: the plugin's own
  double idle_s = 0;
};

class Gate final : public PluginObject {
 public:
  static Status Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                       const std::string& config_path, const std::vector<const Expert*>& experts,
                       int n_obs_steps, const RobotStateLimits& limits, std::unique_ptr<Gate>* out);

  const std::vector<InputSpec>& inputs() const { return inputs_; }
  bool needs_conditions() const { return needs_conditions_; }

  // out_weights: [obs.batch, n_experts].
  Status Weights(const omnid_observation_batch& obs, const float* const* conds, float* out_weights);

  // Evictions of the gate's per-robot state since the previous call (ABI 1.2 gates; 0 otherwise).
  void NewEvictions(int64_t* lru, int64_t* ttl);

 private:
  using PluginObject::PluginObject;
  std::string kind_name() const override { return "gate"; }
  const omnid_gate_api* api_ = nullptr;
  std::vector<InputSpec> inputs_;
  bool needs_conditions_ = false;
  bool has_state_stats_ = false;
  std::mutex stats_mu_;
  int64_t seen_lru_ = 0, seen_ttl_ = 0;
};

}  // namespace omnid
