#include "engine/policy.h"

#include <cmath>
#include <numeric>

#include "omnid_schedule.hpp"

namespace omnid {
namespace {

std::string Mismatch(const std::string& policy, const std::string& a, const std::string& b,
                     const std::string& what, const std::string& va, const std::string& vb) {
  return "policy '" + policy + "': experts '" + a + "' and '" + b + "' disagree on " + what +
         " (" + va + " vs " + vb + ")";
}

bool SameSchedule(const omnid_schedule& a, const omnid_schedule& b, std::string* what) {
  if (a.num_train_timesteps != b.num_train_timesteps) return *what = "num_train_timesteps", false;
  if (a.beta_schedule != b.beta_schedule) return *what = "beta_schedule", false;
  if (a.beta_schedule != OMNID_BETA_SQUAREDCOS_CAP_V2 &&
      (a.beta_start != b.beta_start || a.beta_end != b.beta_end))
    return *what = "beta_start/beta_end", false;
  if (a.prediction_type != b.prediction_type) return *what = "prediction_type", false;
  if (a.clip_sample != b.clip_sample) return *what = "clip_sample", false;
  if (a.clip_sample && a.clip_sample_range != b.clip_sample_range)
    return *what = "clip_sample_range", false;
  return true;
}

std::string ScheduleValue(const omnid_schedule& s, const std::string& what) {
  if (what == "num_train_timesteps") return std::to_string(s.num_train_timesteps);
  if (what == "beta_schedule") return sdk::beta_schedule_name(s.beta_schedule);
  if (what == "prediction_type") return sdk::prediction_type_name(s.prediction_type);
  if (what == "clip_sample") return s.clip_sample ? "true" : "false";
  if (what == "clip_sample_range") return std::to_string(s.clip_sample_range);
  return std::to_string(s.beta_start) + "/" + std::to_string(s.beta_end);
}

}  // namespace

Status Policy::Load(const PolicyConfig& config, const std::vector<std::string>& plugin_dirs,
                    std::shared_ptr<Policy>* out) {
  auto p = std::shared_ptr<Policy>(new Policy());
  p->config_ = config;
  const std::string& pname = config.name;
  for (const ExpertRef& ref : config.experts) {
    std::string path;
    if (Status s = FindPlugin(ref.plugin, plugin_dirs, &path); !s.ok())
      return Internal("policy '" + pname + "', expert '" + ref.name + "': " + s.message());
    std::shared_ptr<PluginLibrary> lib;
    if (Status s = PluginLibrary::Open(path, &lib); !s.ok())
      return Internal("policy '" + pname + "', expert '" + ref.name + "': " + s.message());
    std::unique_ptr<Expert> e;
    if (Status s = Expert::Create(ref.name, lib, ref.config_path, &e); !s.ok())
      return Internal("policy '" + pname + "': " + s.message());
    p->experts_.push_back(std::move(e));
  }

  const Expert& first = *p->experts_[0];
  const ExpertSpec& f = first.spec();
  p->action_dim_ = f.action_dim;
  p->horizon_ = f.horizon;
  p->n_obs_steps_ = f.n_obs_steps;
  p->n_action_steps_ = f.n_action_steps;
  p->dt_ = f.dt;
  p->schedule_ = f.schedule;
  p->action_min_ = f.action_min;
  p->action_max_ = f.action_max;
  for (const auto& ep : p->experts_) {
    const Expert* e = ep.get();
    const ExpertSpec& s = e->spec();
    const std::string &a = first.name(), &b = e->name();
    auto num = [](auto v) { return std::to_string(v); };
    if (s.action_dim != f.action_dim)
      return InvalidArgument(Mismatch(pname, a, b, "action_dim", num(f.action_dim), num(s.action_dim)));
    if (s.horizon != f.horizon)
      return InvalidArgument(Mismatch(pname, a, b, "horizon", num(f.horizon), num(s.horizon)));
    if (s.n_obs_steps != f.n_obs_steps)
      return InvalidArgument(Mismatch(pname, a, b, "n_obs_steps", num(f.n_obs_steps), num(s.n_obs_steps)));
    if (std::abs(s.dt - f.dt) > 1e-6f)
      return InvalidArgument(Mismatch(pname, a, b, "dt", num(f.dt), num(s.dt)));
    std::string what;
    if (!SameSchedule(f.schedule, s.schedule, &what))
      return InvalidArgument(Mismatch(pname, a, b, "schedule " + what,
                                      ScheduleValue(f.schedule, what), ScheduleValue(s.schedule, what)));
    const bool fn = !f.action_min.empty(), sn = !s.action_min.empty();
    bool same_norm = fn == sn;
    for (size_t i = 0; same_norm && fn && i < f.action_min.size(); ++i) {
      same_norm = std::abs(f.action_min[i] - s.action_min[i]) <= 1e-5f &&
                  std::abs(f.action_max[i] - s.action_max[i]) <= 1e-5f;
    }
    if (!same_norm)
      return InvalidArgument(Mismatch(pname, a, b, "action normalization",
                                      fn ? "min-max" : "none", sn ? "min-max (other values)" : "none"));
    p->n_action_steps_ = std::min(p->n_action_steps_, s.n_action_steps);
    for (const InputSpec& in : s.inputs) {
      if (in.kind != OMNID_INPUT_PROPRIO) continue;
      if (p->proprio_dim_ >= 0 && p->proprio_dim_ != in.length)
        return InvalidArgument("policy '" + pname + "': experts disagree on the proprio length (" +
                               num(p->proprio_dim_) + " vs " + num(in.length) + " in '" + b + "')");
      p->proprio_dim_ = in.length;
    }
  }
  if (config.n_action_steps > 0) {
    if (config.n_action_steps > p->horizon_)
      return InvalidArgument(config.file + ": key 'n_action_steps': " +
                             std::to_string(config.n_action_steps) + " exceeds the horizon " +
                             std::to_string(p->horizon_));
    p->n_action_steps_ = config.n_action_steps;
  }

  ParseCompositionMode(config.composition, &p->composition_);
  p->sampler_kind_ = config.sampler.kind == "ddpm" ? SamplerKind::kDdpm : SamplerKind::kDdim;
  std::unique_ptr<Scheduler> probe;
  if (Status s = Scheduler::Create(p->schedule_, p->sampler_kind_, config.sampler.steps,
                                   config.sampler.eta, &probe);
      !s.ok())
    return InvalidArgument(config.file + ": " + s.message());

  if (config.weights.empty()) {
    p->default_weights_.assign(p->experts_.size(), 1.0f / float(p->experts_.size()));
  } else if (Status s = WeightsFromMap(*p, config.weights, p->composition_, config.file + ": weights",
                                       &p->default_weights_);
             !s.ok()) {
    return s;
  }
  for (const auto& [name, w] : config.profiles) {
    std::vector<float> v;
    if (Status s = WeightsFromMap(*p, w, p->composition_, config.file + ": profiles." + name, &v); !s.ok())
      return s;
    p->profiles_[name] = std::move(v);
  }

  if (config.gate) {
    std::string path;
    if (Status s = FindPlugin(config.gate->plugin, plugin_dirs, &path); !s.ok())
      return Internal("policy '" + pname + "', gate: " + s.message());
    std::shared_ptr<PluginLibrary> lib;
    if (Status s = PluginLibrary::Open(path, &lib); !s.ok())
      return Internal("policy '" + pname + "', gate: " + s.message());
    std::vector<const Expert*> experts;
    for (const auto& e : p->experts_) experts.push_back(e.get());
    if (Status s = Gate::Create(config.gate->name, lib, config.gate->config_path, experts,
                                p->n_obs_steps_, &p->gate_);
        !s.ok())
      return Internal("policy '" + pname + "': " + s.message());
  }
  *out = std::move(p);
  return Status::Ok();
}

int Policy::ExpertIndex(const std::string& name) const {
  for (size_t i = 0; i < experts_.size(); ++i) {
    if (experts_[i]->name() == name) return int(i);
  }
  return -1;
}

void Policy::Unnormalize(float* chunk) const {
  if (action_min_.empty()) return;
  for (int h = 0; h < horizon_; ++h) {
    for (int a = 0; a < action_dim_; ++a) {
      float& v = chunk[h * action_dim_ + a];
      const float lo = action_min_[size_t(a)], range = action_max_[size_t(a)] - lo;
      v = range < 1e-4f ? v + lo : (v + 1.0f) * 0.5f * range + lo;  // see omnid_expert_info
    }
  }
}

v1::PolicyDescription Policy::Describe() const {
  v1::PolicyDescription d;
  d.set_name(name());
  std::map<std::string, v1::CameraSpec> cams;
  for (size_t i = 0; i < experts_.size(); ++i) {
    const Expert& e = *experts_[i];
    auto* ed = d.add_experts();
    ed->set_name(e.name());
    ed->set_plugin(e.plugin_name());
    ed->set_modality(e.spec().modality);
    ed->set_condition_dim(uint32_t(e.spec().cond_dim));
    for (const InputSpec& in : e.spec().inputs) {
      if (in.kind == OMNID_INPUT_PROPRIO) ed->set_proprio_dim(uint32_t(in.length));
      if (in.kind == OMNID_INPUT_EXTRA) ed->add_extra_inputs(in.name);
      for (const std::string& cam : in.cameras) {
        v1::CameraSpec c;
        c.set_name(cam);
        c.set_width(uint32_t(in.width));
        c.set_height(uint32_t(in.height));
        c.set_rgb(in.kind == OMNID_INPUT_RGB);
        c.set_depth(in.kind == OMNID_INPUT_DEPTH || in.kind == OMNID_INPUT_POINTCLOUD);
        *ed->add_cameras() = c;
        auto& u = cams[cam];
        u.set_name(cam);
        if (c.width() > u.width()) {
          u.set_width(c.width());
          u.set_height(c.height());
        }
        u.set_rgb(u.rgb() || c.rgb());
        u.set_depth(u.depth() || c.depth());
      }
    }
    (*d.mutable_default_weights())[e.name()] = default_weights_[i];
  }
  for (auto& [name, c] : cams) *d.add_cameras() = c;
  d.set_proprio_dim(uint32_t(std::max(proprio_dim_, 0)));
  d.set_action_dim(uint32_t(action_dim_));
  d.set_horizon(uint32_t(horizon_));
  d.set_n_obs_steps(uint32_t(n_obs_steps_));
  d.set_n_action_steps(uint32_t(n_action_steps_));
  d.set_dt(dt_);
  for (const auto& [pname, w] : profiles_) {
    auto& prof = (*d.mutable_profiles())[pname];
    for (size_t i = 0; i < experts_.size(); ++i) (*prof.mutable_weights())[experts_[i]->name()] = w[i];
  }
  d.mutable_sampler()->set_kind(config_.sampler.kind);
  d.mutable_sampler()->set_steps(uint32_t(config_.sampler.steps));
  d.mutable_sampler()->set_eta(config_.sampler.eta);
  d.set_composition(composition_ == CompositionMode::kLinear ? v1::COMPOSITION_MODE_LINEAR
                    : composition_ == CompositionMode::kL2   ? v1::COMPOSITION_MODE_L2
                                                             : v1::COMPOSITION_MODE_CONVEX);
  d.set_prediction_type(sdk::prediction_type_name(schedule_.prediction_type));
  d.set_num_train_timesteps(uint32_t(schedule_.num_train_timesteps));
  d.set_beta_schedule(sdk::beta_schedule_name(schedule_.beta_schedule));
  if (gate_) d.set_gate(gate_->name());
  d.set_default_experiment(config_.default_experiment);
  return d;
}

Status WeightsFromMap(const Policy& policy, const std::map<std::string, float>& named,
                      CompositionMode mode, const std::string& field, std::vector<float>* out) {
  out->assign(policy.num_experts(), 0.0f);
  for (const auto& [name, w] : named) {
    const int i = policy.ExpertIndex(name);
    const std::string f = field + "[\"" + name + "\"]";
    if (i < 0) {
      std::string list;
      for (size_t k = 0; k < policy.num_experts(); ++k)
        list += (k ? ", " : "") + policy.expert(k).name();
      return InvalidArgument(f + ": policy '" + policy.name() + "' has no expert '" + name +
                             "' (experts: " + list + ")");
    }
    if (!std::isfinite(w)) return InvalidArgument(f + ": weight is not finite");
    if (w < 0 && mode != CompositionMode::kLinear)
      return InvalidArgument(f + ": negative weight " + std::to_string(w) + " not allowed in " +
                             CompositionModeName(mode) + " composition");
    (*out)[size_t(i)] = w;
  }
  bool any = false;
  for (float w : *out) any = any || w != 0.0f;
  if (!any) return InvalidArgument(field + ": all weights are zero");
  return Status::Ok();
}

Status RenormalizeAvailable(CompositionMode mode, const std::vector<bool>& available,
                            std::vector<float>* weights) {
  std::vector<float>& w = *weights;
  double total = 0, kept = 0;
  bool any = false;
  for (size_t i = 0; i < w.size(); ++i) {
    total += w[i];
    if (!available[i]) w[i] = 0.0f;
    kept += w[i];
    any = any || w[i] != 0.0f;
  }
  if (!any) return InvalidArgument("no expert with a non-zero weight has its inputs in the observation");
  double scale = 1.0;
  if (mode == CompositionMode::kLinear) {
    if (kept == total) return Status::Ok();  // nothing dropped: linear weights stay as given
    if (kept == 0.0) return InvalidArgument("the remaining linear weights sum to zero");
    scale = total / kept;
  } else {
    scale = 1.0 / kept;
  }
  for (float& v : w) v = float(v * scale);
  return Status::Ok();
}

}  // namespace omnid
