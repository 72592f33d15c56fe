#include "plugin/gate.h"

#include <algorithm>
#include <filesystem>

namespace omnid {

Status Gate::Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                    const std::string& config_path, const std::vector<const Expert*>& experts,
                    int n_obs_steps, const RobotStateLimits& limits, std::unique_ptr<Gate>* out) {
  const omnid_plugin& t = library->table();
  if (t.kind != OMNID_PLUGIN_GATE)
    return Internal("plugin " + library->path() + " is not a gate plugin");
  auto g = std::unique_ptr<Gate>(new Gate(name, library, t.gate->destroy));
  g->api_ = t.gate;
  std::vector<const char*> names, modalities;
  std::vector<int32_t> dims;
  for (const Expert* e : experts) {
    names.push_back(e->name().c_str());
    modalities.push_back(e->spec().modality.c_str());
    dims.push_back(e->spec().cond_dim);
  }
  const std::string model_dir = std::filesystem::path(config_path).parent_path().string();
  omnid_create_args args{};
  args.config_path = config_path.c_str();
  args.model_dir = model_dir.c_str();
  args.n_experts = int32_t(experts.size());
  args.expert_names = names.data();
  args.expert_modalities = modalities.data();
  args.expert_cond_dims = dims.data();
  args.n_obs_steps = n_obs_steps;
  args.max_robot_states = limits.max_robots;
  args.robot_state_idle_s = limits.idle_s;
  g->has_state_stats_ = t.abi_minor >= 2 && t.gate->state_stats != nullptr;
  if (Status s = g->CreateInstance(g->api_->create, args, "gate"); !s.ok()) return s;
  omnid_gate_info info{};
  PluginError pe;
  if (g->api_->describe(g->instance_, &info, &pe.err) != OMNID_OK)
    return Internal("gate '" + name + "': describe failed: " + pe.str());
  g->needs_conditions_ = info.needs_conditions != 0;
  if (Status st = CopyInputSpecs(info.inputs, info.n_inputs, &g->inputs_); !st.ok())
    return Internal("gate '" + name + "': " + st.message());
  *out = std::move(g);
  return Status::Ok();
}

Status Gate::Weights(const omnid_observation_batch& obs, const float* const* conds,
                     float* out_weights) {
  return Call("weights", [&](void* i, omnid_error* err) {
    return api_->weights(i, &obs, conds, out_weights, err);
  });
}

void Gate::NewEvictions(int64_t* lru, int64_t* ttl) {
  *lru = *ttl = 0;
  if (!has_state_stats_) return;
  omnid_state_stats st{};
  if (!Call("state_stats", [&](void* i, omnid_error* err) {
         return api_->state_stats(i, &st, err);
       }).ok())
    return;
  std::lock_guard<std::mutex> lock(stats_mu_);
  *lru = std::max<int64_t>(0, st.evicted_lru - seen_lru_);
  *ttl = std::max<int64_t>(0, st.evicted_ttl - seen_ttl_);
  seen_lru_ = std::max(seen_lru_, st.evicted_lru);
  seen_ttl_ = std::max(seen_ttl_, st.evicted_ttl);
}

}  // namespace omnid
