// `faulty`: a test expert that fails or stalls on demand, to pin the server's behaviour when a
// plugin misbehaves. Its yaml: state_dim, action_dim, horizon, n_obs_steps, and optionally
//   fail_encode_on: V    encode fails for rows whose proprio[0] == V
//   fail_predict_on: V   predict fails for rows whose proprio[0] == V
//   sleep_ms: N          every predict call sleeps N ms (deadline, cancel and drain tests)
// It predicts epsilon = x_t (so samples shrink towards 0).
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cmath>
#include <thread>

#include "omnid_plugin.hpp"

namespace {

class FaultyExpert final : public omnid::sdk::Expert {
 public:
  explicit FaultyExpert(const omnid_create_args& args) {
    YAML::Node c = YAML::LoadFile(args.config_path);
    if (c["fail_create"] && c["fail_create"].as<bool>())
      throw std::runtime_error("faulty: asked to fail at create");
    state_dim_ = c["state_dim"].as<int>();
    fail_encode_ = c["fail_encode_on"] ? c["fail_encode_on"].as<float>() : NAN;
    fail_predict_ = c["fail_predict_on"] ? c["fail_predict_on"].as<float>() : NAN;
    sleep_ms_ = c["sleep_ms"] ? c["sleep_ms"].as<int>() : 0;
    spec_ = omnid_input_spec{OMNID_INPUT_PROPRIO, "proprio", nullptr,   0,        0,
                             state_dim_,          0,         {0, 0, 0}, {0, 0, 0}};
    info_.modality = "state";
    info_.action_dim = c["action_dim"].as<int>();
    info_.horizon = c["horizon"].as<int>();
    info_.n_obs_steps = c["n_obs_steps"].as<int>();
    info_.n_action_steps = info_.horizon;
    info_.dt = c["dt"] ? c["dt"].as<float>() : 0.1f;
    info_.cond_dim = 1;
    info_.schedule = omnid_schedule{
        100, OMNID_BETA_SQUAREDCOS_CAP_V2, 1e-4f, 2e-2f, OMNID_PREDICT_EPSILON, 1, 1.0f};
    info_.n_inputs = 1;
    info_.inputs = &spec_;
  }
  const omnid_expert_info& info() const override { return info_; }

  void encode(const omnid_observation_batch& obs, float* out_cond) override {
    const omnid_tensor& p = omnid::sdk::input(obs, "proprio");
    const auto* v = static_cast<const float*>(p.data);
    const int64_t per_row = p.shape[1] * p.shape[2];
    for (int64_t b = 0; b < obs.batch; ++b) {
      out_cond[b] = v[b * per_row];  // proprio[0] of the oldest step
      if (out_cond[b] == fail_encode_) throw std::runtime_error("faulty: encode trigger hit");
    }
  }

  void predict(int64_t batch, const float* x_t, const int64_t*, const float* cond,
               float* out) override {
    if (sleep_ms_ > 0) std::this_thread::sleep_for(std::chrono::milliseconds(sleep_ms_));
    const int64_t n = int64_t(info_.horizon) * info_.action_dim;
    for (int64_t b = 0; b < batch; ++b) {
      if (cond[b] == fail_predict_) throw std::runtime_error("faulty: predict trigger hit");
      for (int64_t i = 0; i < n; ++i) out[b * n + i] = x_t[b * n + i];
    }
  }

 private:
  int state_dim_ = 0, sleep_ms_ = 0;
  float fail_encode_, fail_predict_;
  omnid_input_spec spec_{};
  omnid_expert_info info_{};
};

}  // namespace

OMNID_EXPERT_PLUGIN(FaultyExpert, "faulty", "1.0.0", 1)
