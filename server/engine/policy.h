// Policy: a loaded composition of experts (and optionally a chain of gates) with its defaults.
// Loading refuses experts that disagree on action dim, horizon, n_obs_steps, normalization,
// schedule, dt or proprio length, and experts whose families cannot be composed exactly, naming
// the mismatch.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/composer.h"
#include "engine/sampler.h"
#include "plugin/expert.h"
#include "plugin/gate.h"

namespace omnid {

class Policy {
 public:
  // `state_limits` bounds the per-robot state its gates keep (server.yaml limits).
  static Status Load(const PolicyConfig& config, const std::vector<std::string>& plugin_dirs,
                     std::shared_ptr<Policy>* out, const RobotStateLimits& state_limits = {});

  const std::string& name() const { return config_.name; }
  const PolicyConfig& config() const { return config_; }
  size_t num_experts() const { return experts_.size(); }
  Expert& expert(size_t i) const { return *experts_[i]; }
  int ExpertIndex(const std::string& name) const;  // -1 if absent
  const std::vector<std::unique_ptr<Gate>>& gates() const { return gates_; }

  // Shared by all experts (checked at load).
  int action_dim() const { return action_dim_; }
  int horizon() const { return horizon_; }
  int n_obs_steps() const { return n_obs_steps_; }
  int n_action_steps() const { return n_action_steps_; }
  float dt() const { return dt_; }
  int proprio_dim() const { return proprio_dim_; }
  const FamilySchedule& family() const { return family_; }
  // DDPM experts whose prediction type differs from family().ddpm.prediction_type: their outputs
  // are converted to it (epsilon) before composing, which is exact at one alpha-bar.
  bool converts(size_t expert) const { return converts_[expert]; }
  // DDPM: alphas_cumprod of the shared schedule (for those conversions).
  const std::vector<double>& alphas_cumprod() const { return alphas_cumprod_; }
  const std::vector<float>& action_min() const { return action_min_; }
  const std::vector<float>& action_max() const { return action_max_; }

  CompositionMode composition() const { return composition_; }
  const SamplerSpec& sampler() const { return sampler_; }
  // Weights in expert order.
  const std::vector<float>& default_weights() const { return default_weights_; }
  const std::map<std::string, std::vector<float>>& profiles() const { return profiles_; }

  // Robot units from the normalized space the experts share (identity without normalization),
  // and back, for `steps` steps of actions.
  void Unnormalize(float* chunk) const;
  void Normalize(float* actions, int steps) const;
  // Real-time chunking: the method a request gets when it names none (rtc where every expert
  // offers vjp, else inpaint, unless real_time.method says), and the methods it can run.
  const std::string& real_time_method() const { return real_time_method_; }
  std::vector<std::string> real_time_methods() const;

 private:
  Policy() = default;
  Status LoadExperts(const std::vector<std::string>& plugin_dirs);
  Status CheckExperts();
  Status CheckFamilies();
  Status LoadDefaults();
  Status LoadGates(const std::vector<std::string>& plugin_dirs, const RobotStateLimits& limits);
  Status CheckRealTime();
  bool all_vjp() const;

  PolicyConfig config_;
  std::vector<std::unique_ptr<Expert>> experts_;
  std::vector<std::unique_ptr<Gate>> gates_;
  int action_dim_ = 0, horizon_ = 0, n_obs_steps_ = 0, n_action_steps_ = 0, proprio_dim_ = -1;
  float dt_ = 0.1f;
  FamilySchedule family_;
  std::vector<bool> converts_;
  std::vector<double> alphas_cumprod_;
  std::vector<float> action_min_, action_max_;
  CompositionMode composition_ = CompositionMode::kConvex;
  SamplerSpec sampler_;
  std::string real_time_method_;
  std::vector<float> default_weights_;
  std::map<std::string, std::vector<float>> profiles_;
};

// The sampler a policy's config names, as a spec.
Status SamplerSpecFrom(const SamplerConfig& config, SamplerSpec* out);

}  // namespace omnid
