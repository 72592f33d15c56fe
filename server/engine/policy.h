// Policy: a loaded composition of experts (and optionally a gate) with its defaults. Loading
// refuses experts that disagree on action dim, horizon, n_obs_steps, normalization, schedule,
// dt or proprio length, naming the mismatch.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/composer.h"
#include "engine/scheduler.h"
#include "omnid/v1/policy.pb.h"
#include "plugin/expert.h"

namespace omnid {

class Policy {
 public:
  static Status Load(const PolicyConfig& config, const std::vector<std::string>& plugin_dirs,
                     std::shared_ptr<Policy>* out);

  const std::string& name() const { return config_.name; }
  const PolicyConfig& config() const { return config_; }
  size_t num_experts() const { return experts_.size(); }
  Expert& expert(size_t i) const { return *experts_[i]; }
  int ExpertIndex(const std::string& name) const;  // -1 if absent
  Gate* gate() const { return gate_.get(); }

  // Shared by all experts (checked at load).
  int action_dim() const { return action_dim_; }
  int horizon() const { return horizon_; }
  int n_obs_steps() const { return n_obs_steps_; }
  int n_action_steps() const { return n_action_steps_; }
  float dt() const { return dt_; }
  int proprio_dim() const { return proprio_dim_; }
  const omnid_schedule& schedule() const { return schedule_; }
  const std::vector<float>& action_min() const { return action_min_; }
  const std::vector<float>& action_max() const { return action_max_; }

  CompositionMode composition() const { return composition_; }
  SamplerKind sampler_kind() const { return sampler_kind_; }
  // Weights in expert order.
  const std::vector<float>& default_weights() const { return default_weights_; }
  const std::map<std::string, std::vector<float>>& profiles() const { return profiles_; }

  v1::PolicyDescription Describe() const;

  // Robot units from the normalized space the experts share (identity without normalization).
  void Unnormalize(float* chunk) const;

 private:
  Policy() = default;
  PolicyConfig config_;
  std::vector<std::unique_ptr<Expert>> experts_;
  std::unique_ptr<Gate> gate_;
  int action_dim_ = 0, horizon_ = 0, n_obs_steps_ = 0, n_action_steps_ = 0, proprio_dim_ = -1;
  float dt_ = 0.1f;
  omnid_schedule schedule_{};
  std::vector<float> action_min_, action_max_;
  CompositionMode composition_ = CompositionMode::kConvex;
  SamplerKind sampler_kind_ = SamplerKind::kDdim;
  std::vector<float> default_weights_;
  std::map<std::string, std::vector<float>> profiles_;
};

// Weights in expert order from a name -> weight map; unnamed experts get 0. `field` prefixes
// error messages (e.g. "weights"). Refuses unknown experts, non-finite values, negative weights
// (convex, l2) and all-zero weights.
Status WeightsFromMap(const Policy& policy, const std::map<std::string, float>& named,
                      CompositionMode mode, const std::string& field, std::vector<float>* out);

// Drops experts that are unavailable and renormalizes: convex/l2 to sum 1; linear keeps the
// original sum. Fails if no available expert has a non-zero weight.
Status RenormalizeAvailable(CompositionMode mode, const std::vector<bool>& available,
                            std::vector<float>* weights);

}  // namespace omnid
