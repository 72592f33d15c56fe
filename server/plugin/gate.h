// Gate: the C++ owner of one gate plugin instance (weights per row over a policy's experts).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "plugin/expert.h"
#include "plugin/plugin_object.h"

namespace omnid {

class Gate final : public PluginObject {
 public:
  static Status Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                       const std::string& config_path, const std::vector<const Expert*>& experts,
                       int n_obs_steps, std::unique_ptr<Gate>* out);

  const std::vector<InputSpec>& inputs() const { return inputs_; }
  bool needs_conditions() const { return needs_conditions_; }

  // out_weights: [obs.batch, n_experts].
  Status Weights(const omnid_observation_batch& obs, const float* const* conds, float* out_weights);

 private:
  using PluginObject::PluginObject;
  std::string kind_name() const override { return "gate"; }
  const omnid_gate_api* api_ = nullptr;
  std::vector<InputSpec> inputs_;
  bool needs_conditions_ = false;
};

}  // namespace omnid
