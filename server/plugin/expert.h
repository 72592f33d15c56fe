// Expert: the C++ owner of one expert plugin instance. It copies what the plugin describes into
// C++ values at creation (ExpertSpec) and exposes the ABI's calls as Status-returning methods.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "omnid_plugin.h"
#include "plugin/plugin_object.h"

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
  omnid_family family = OMNID_FAMILY_DDPM;
  omnid_noise_levels noise{};  // EDM, CONSISTENCY
  int frame_dim = 0;           // > 0: encode_frame / combine_frames
};

const char* FamilyName(omnid_family f);

// Copies a plugin's input specs, rejecting ones the server cannot prepare.
Status CopyInputSpecs(const omnid_input_spec* specs, int32_t n, std::vector<InputSpec>* out);

class Expert final : public PluginObject {
 public:
  // Creates an instance of `library` (an expert plugin) from its expert.yaml. A create failure
  // carries the plugin's own message.
  static Status Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                       const std::string& config_path, std::unique_ptr<Expert>* out);

  const ExpertSpec& spec() const { return spec_; }
  bool encodes_frames() const { return spec_.frame_dim > 0; }

  Status Encode(const omnid_observation_batch& obs, float* out_cond);
  // DDPM: integer train timesteps.
  Status Predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond, float* out);
  // EDM, CONSISTENCY (sigma) and FLOW (t).
  Status PredictLevel(int64_t batch, const float* x, const float* level, const float* cond,
                      float* out);
  Status EncodeFrame(const omnid_observation_batch& obs, float* out_frames);
  Status CombineFrames(int64_t batch, const float* frames, float* out_cond);
  // ABI 1.4: the output's vector-Jacobian product w.r.t. x (level: the DDPM timestep as a float,
  // or the noise level); only when has_vjp().
  bool has_vjp() const { return has_vjp_; }
  Status Vjp(int64_t batch, const float* x, const float* level, const float* cond,
             const float* cotangent, float* out_grad);

 private:
  using PluginObject::PluginObject;
  std::string kind_name() const override { return "expert"; }
  const omnid_expert_api* api_ = nullptr;
  bool has_minor1_ = false;  // the table has the ABI 1.1 calls
  bool has_vjp_ = false;     // ABI 1.4 and the plugin offers vjp
  ExpertSpec spec_;
};

}  // namespace omnid
