// `hold`: the plugin author's guide example (README). An expert whose action chunks are
// distributed as N(p, std^2 I), p = the newest proprio (e.g. "stay where you are"), with the
// exact epsilon prediction under its squaredcos_cap_v2 schedule. The condition is p itself.
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <vector>

#include "omnid_plugin.hpp"
#include "omnid_schedule.hpp"

namespace {

class HoldExpert final : public omnid::sdk::Expert {
 public:
  explicit HoldExpert(const omnid_create_args& args) {
    const YAML::Node cfg = YAML::LoadFile(args.config_path);  // throws -> create fails
    dim_ = cfg["action_dim"].as<int>();
    std_ = cfg["std"].as<double>(0.05);
    input_ = {OMNID_INPUT_PROPRIO, "proprio", nullptr, 0, 0, dim_, 0, {0, 0, 0}, {0, 0, 0}};
    info_.modality = "state";
    info_.action_dim = dim_;
    info_.horizon = cfg["horizon"].as<int>(16);
    info_.n_obs_steps = 1;
    info_.n_action_steps = info_.horizon / 2;
    info_.dt = 0.1f;
    info_.cond_dim = dim_;
    info_.schedule = {100, OMNID_BETA_SQUAREDCOS_CAP_V2, 0, 0, OMNID_PREDICT_EPSILON, 1, 1.0f};
    info_.n_inputs = 1;
    info_.inputs = &input_;
    alphas_cumprod_ = omnid::sdk::alphas_cumprod(info_.schedule);
  }

  const omnid_expert_info& info() const override { return info_; }

  // obs "proprio" is [B, 1, dim]: the condition is the newest proprio.
  void encode(const omnid_observation_batch& obs, float* cond) override {
    const omnid_tensor& p = omnid::sdk::input(obs, "proprio");
    const auto* v = static_cast<const float*>(p.data);
    for (int64_t i = 0; i < obs.batch * dim_; ++i) cond[i] = v[i];
  }

  // E[eps | x_t] for x_0 ~ N(cond, std^2): sqrt(1-a) (x_t - sqrt(a) mu) / (a std^2 + 1 - a).
  void predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond,
               float* out) override {
    const int64_t n = int64_t(info_.horizon) * dim_;
    for (int64_t b = 0; b < batch; ++b) {
      const double a = alphas_cumprod_.at(size_t(t[b]));
      const double denom = a * std_ * std_ + 1.0 - a;
      for (int64_t i = 0; i < n; ++i) {
        const double mu = cond[b * dim_ + i % dim_];
        out[b * n + i] = float(std::sqrt(1.0 - a) * (x_t[b * n + i] - std::sqrt(a) * mu) / denom);
      }
    }
  }

 private:
  int dim_ = 0;
  double std_ = 0.05;
  omnid_input_spec input_{};
  omnid_expert_info info_{};
  std::vector<double> alphas_cumprod_;
};

}  // namespace

// Exports omnid_plugin_entry: kind expert, name "hold", thread-safe (no mutable state).
OMNID_EXPERT_PLUGIN(HoldExpert, "hold", "1.0.0", 1)
