// Expert and Gate: C++ owners of one plugin instance each. They copy what the plugin describes
// into C++ values at creation and turn the ABI's status + message into Status.
#pragma once

#include <array>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"
#include "omnid_plugin.h"
#include "plugin/plugin_library.h"

namespace omnid {

struct InputSpec {
  omnid_input_kind kind = OMNID_INPUT_PROPRIO;
  std::string name;
  std::vector<std::string> cameras;  // one for RGB/DEPTH/CAMERA, one or more for POINTCLOUD
  int height = 0, width = 0, length = 0, num_points = 0;
  std::array<float, 3> bounds_min{}, bounds_max{};
};

struct ExpertSpec {
  std::string modality;
  int action_dim = 0, horizon = 0, n_obs_steps = 0, n_action_steps = 0;
  float dt = 0.1f;
  int cond_dim = 0;
  omnid_schedule schedule{};
  std::vector<float> action_min, action_max;  // empty: no normalization
  std::vector<InputSpec> inputs;
};

// Copies a plugin's input specs, rejecting ones the server cannot prepare.
Status CopyInputSpecs(const omnid_input_spec* specs, int32_t n, std::vector<InputSpec>* out);

class Expert {
 public:
  ~Expert();
  // Creates an instance of `library` (an expert plugin) from its expert.yaml. A create failure
  // carries the plugin's own message.
  static Status Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                       const std::string& config_path, std::unique_ptr<Expert>* out);

  const std::string& name() const { return name_; }
  const std::string& plugin_name() const { return plugin_name_; }
  const ExpertSpec& spec() const { return spec_; }

  Status Encode(const omnid_observation_batch& obs, float* out_cond);
  Status Predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond, float* out);

 private:
  Expert() = default;
  std::string name_, plugin_name_;
  std::shared_ptr<PluginLibrary> library_;  // outlives instance_
  const omnid_expert_api* api_ = nullptr;
  void* instance_ = nullptr;
  bool thread_safe_ = false;
  std::mutex mu_;  // serializes calls when the plugin is not thread-safe
  ExpertSpec spec_;
};

class Gate {
 public:
  ~Gate();
  static Status Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                       const std::string& config_path, const std::vector<const Expert*>& experts,
                       int n_obs_steps, std::unique_ptr<Gate>* out);

  const std::string& name() const { return name_; }
  const std::vector<InputSpec>& inputs() const { return inputs_; }
  bool needs_conditions() const { return needs_conditions_; }

  // out_weights: [obs.batch, n_experts].
  Status Weights(const omnid_observation_batch& obs, const float* const* conds, float* out_weights);

 private:
  Gate() = default;
  std::string name_;
  std::shared_ptr<PluginLibrary> library_;
  const omnid_gate_api* api_ = nullptr;
  void* instance_ = nullptr;
  bool thread_safe_ = false;
  std::mutex mu_;
  std::vector<InputSpec> inputs_;
  bool needs_conditions_ = false;
};

}  // namespace omnid
