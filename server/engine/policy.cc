#include "engine/policy.h"

#include <cmath>

#include "engine/weights.h"
#include "omnid_schedule.hpp"
#include "plugin/plugin_object.h"

namespace omnid {
namespace {

std::string Mismatch(const std::string& policy, const std::string& a, const std::string& b,
                     const std::string& what, const std::string& va, const std::string& vb) {
  return "policy '" + policy + "': experts '" + a + "' and '" + b + "' disagree on " + what + " (" +
         va + " vs " + vb + ")";
}

// The DDPM schedule's fields that must agree (the prediction type may differ: it is converted).
bool SameSchedule(const omnid_schedule& a, const omnid_schedule& b, std::string* what) {
  if (a.num_train_timesteps != b.num_train_timesteps) return *what = "num_train_timesteps", false;
  if (a.beta_schedule != b.beta_schedule) return *what = "beta_schedule", false;
  if (a.beta_schedule != OMNID_BETA_SQUAREDCOS_CAP_V2 &&
      (a.beta_start != b.beta_start || a.beta_end != b.beta_end))
    return *what = "beta_start/beta_end", false;
  if (a.clip_sample != b.clip_sample) return *what = "clip_sample", false;
  if (a.clip_sample && a.clip_sample_range != b.clip_sample_range)
    return *what = "clip_sample_range", false;
  return true;
}

std::string ScheduleValue(const omnid_schedule& s, const std::string& what) {
  if (what == "num_train_timesteps") return std::to_string(s.num_train_timesteps);
  if (what == "beta_schedule") return sdk::beta_schedule_name(s.beta_schedule);
  if (what == "clip_sample") return s.clip_sample ? "true" : "false";
  if (what == "clip_sample_range") return std::to_string(s.clip_sample_range);
  return std::to_string(s.beta_start) + "/" + std::to_string(s.beta_end);
}

bool NearlyEqual(float a, float b) {
  return std::abs(a - b) <= 1e-6f * std::max(std::abs(a), std::abs(b));
}

// The composable groups: ddpm alone; edm with consistency (both give D(x, sigma)); flow alone.
int FamilyGroup(omnid_family f) {
  return f == OMNID_FAMILY_CONSISTENCY ? int(OMNID_FAMILY_EDM) : int(f);
}

}  // namespace

Status SamplerSpecFrom(const SamplerConfig& c, SamplerSpec* out) {
  if (!ParseSamplerKind(c.kind, &out->kind))
    return InvalidArgument("sampler.kind: unknown kind '" + c.kind + "'");
  out->steps = c.steps;
  out->eta = c.eta;
  out->sigmas = c.sigmas;
  out->heun = c.method != "euler";
  return Status::Ok();
}

Status Policy::Load(const PolicyConfig& config, const std::vector<std::string>& plugin_dirs,
                    std::shared_ptr<Policy>* out, const RobotStateLimits& state_limits) {
  auto p = std::shared_ptr<Policy>(new Policy());
  p->config_ = config;
  if (Status s = p->LoadExperts(plugin_dirs); !s.ok()) return s;
  if (Status s = p->CheckExperts(); !s.ok()) return s;
  if (Status s = p->CheckFamilies(); !s.ok()) return s;
  if (Status s = p->LoadDefaults(); !s.ok()) return s;
  if (Status s = p->LoadGates(plugin_dirs, state_limits); !s.ok()) return s;
  if (Status s = p->CheckRealTime(); !s.ok()) return s;
  *out = std::move(p);
  return Status::Ok();
}

Status Policy::LoadExperts(const std::vector<std::string>& plugin_dirs) {
  const std::string& pname = config_.name;
  for (const ExpertRef& ref : config_.experts) {
    std::shared_ptr<PluginLibrary> lib;
    if (Status s = OpenPlugin(ref.plugin, plugin_dirs, OMNID_PLUGIN_EXPERT,
                              "policy '" + pname + "', expert '" + ref.name + "'", &lib);
        !s.ok())
      return s;
    std::unique_ptr<Expert> e;
    if (Status s = Expert::Create(ref.name, lib, ref.config_path, &e); !s.ok())
      return Internal("policy '" + pname + "': " + s.message());
    experts_.push_back(std::move(e));
  }
  return Status::Ok();
}

Status Policy::CheckExperts() {
  const std::string& pname = config_.name;
  const Expert& first = *experts_[0];
  const ExpertSpec& f = first.spec();
  action_dim_ = f.action_dim;
  horizon_ = f.horizon;
  n_obs_steps_ = f.n_obs_steps;
  n_action_steps_ = f.n_action_steps;
  dt_ = f.dt;
  action_min_ = f.action_min;
  action_max_ = f.action_max;
  auto num = [](auto v) { return std::to_string(v); };
  for (const auto& ep : experts_) {
    const ExpertSpec& s = ep->spec();
    const std::string &a = first.name(), &b = ep->name();
    if (s.action_dim != f.action_dim)
      return InvalidArgument(
          Mismatch(pname, a, b, "action_dim", num(f.action_dim), num(s.action_dim)));
    if (s.horizon != f.horizon)
      return InvalidArgument(Mismatch(pname, a, b, "horizon", num(f.horizon), num(s.horizon)));
    if (s.n_obs_steps != f.n_obs_steps)
      return InvalidArgument(
          Mismatch(pname, a, b, "n_obs_steps", num(f.n_obs_steps), num(s.n_obs_steps)));
    if (std::abs(s.dt - f.dt) > 1e-6f)
      return InvalidArgument(Mismatch(pname, a, b, "dt", num(f.dt), num(s.dt)));
    const bool fn = !f.action_min.empty(), sn = !s.action_min.empty();
    bool same_norm = fn == sn;
    for (size_t i = 0; same_norm && fn && i < f.action_min.size(); ++i)
      same_norm = std::abs(f.action_min[i] - s.action_min[i]) <= 1e-5f &&
                  std::abs(f.action_max[i] - s.action_max[i]) <= 1e-5f;
    if (!same_norm)
      return InvalidArgument(Mismatch(pname, a, b, "action normalization", fn ? "min-max" : "none",
                                      sn ? "min-max (other values)" : "none"));
    n_action_steps_ = std::min(n_action_steps_, s.n_action_steps);
    for (const InputSpec& in : s.inputs) {
      if (in.kind != OMNID_INPUT_PROPRIO) continue;
      if (proprio_dim_ >= 0 && proprio_dim_ != in.length)
        return InvalidArgument("policy '" + pname + "': experts disagree on the proprio length (" +
                               num(proprio_dim_) + " vs " + num(in.length) + " in '" + b + "')");
      proprio_dim_ = in.length;
    }
  }
  if (config_.n_action_steps > 0) {
    if (config_.n_action_steps > horizon_)
      return InvalidArgument(config_.file + ": key 'n_action_steps': " +
                             num(config_.n_action_steps) + " exceeds the horizon " + num(horizon_));
    n_action_steps_ = config_.n_action_steps;
  }
  return Status::Ok();
}

Status Policy::CheckFamilies() {
  const std::string& pname = config_.name;
  const Expert& first = *experts_[0];
  const ExpertSpec& f = first.spec();
  family_.family = f.family;
  family_.ddpm = f.schedule;
  family_.noise = f.noise;
  family_.clip = f.schedule.clip_sample != 0;
  family_.clip_range = f.schedule.clip_sample_range;
  converts_.assign(experts_.size(), false);
  for (size_t i = 0; i < experts_.size(); ++i) {
    const ExpertSpec& s = experts_[i]->spec();
    const std::string &a = first.name(), &b = experts_[i]->name();
    if (FamilyGroup(s.family) != FamilyGroup(f.family))
      return InvalidArgument(
          "policy '" + pname + "': experts '" + a + "' (" + FamilyName(f.family) + ") and '" + b +
          "' (" + FamilyName(s.family) + ") cannot be composed exactly: " +
          "ddpm experts compose in epsilon, edm and consistency experts in the denoised "
          "estimate, flow experts in the velocity (docs/design.md, \"Families\")");
    std::string what;
    if (s.family == OMNID_FAMILY_DDPM) {
      if (!SameSchedule(f.schedule, s.schedule, &what))
        return InvalidArgument(Mismatch(pname, a, b, "schedule " + what,
                                        ScheduleValue(f.schedule, what),
                                        ScheduleValue(s.schedule, what)));
      if (s.schedule.prediction_type != f.schedule.prediction_type) {
        family_.ddpm.prediction_type = OMNID_PREDICT_EPSILON;  // compose in epsilon, converted
      }
    } else if (s.family != OMNID_FAMILY_FLOW) {
      if (!NearlyEqual(s.noise.sigma_min, f.noise.sigma_min) ||
          !NearlyEqual(s.noise.sigma_max, f.noise.sigma_max))
        return InvalidArgument(
            Mismatch(pname, a, b, "noise levels",
                     std::to_string(f.noise.sigma_min) + ".." + std::to_string(f.noise.sigma_max),
                     std::to_string(s.noise.sigma_min) + ".." + std::to_string(s.noise.sigma_max)));
      if (s.family == OMNID_FAMILY_CONSISTENCY) family_.family = OMNID_FAMILY_CONSISTENCY;
    }
    if ((s.schedule.clip_sample != 0) != family_.clip)
      return InvalidArgument(Mismatch(pname, a, b, "schedule clip_sample",
                                      family_.clip ? "true" : "false",
                                      s.schedule.clip_sample ? "true" : "false"));
  }
  for (size_t i = 0; i < experts_.size(); ++i)
    converts_[i] = experts_[i]->spec().family == OMNID_FAMILY_DDPM &&
                   experts_[i]->spec().schedule.prediction_type != family_.ddpm.prediction_type;
  if (family_.family == OMNID_FAMILY_DDPM) {
    try {
      alphas_cumprod_ = sdk::alphas_cumprod(family_.ddpm);
    } catch (const std::exception& e) {
      return InvalidArgument("policy '" + pname + "': " + e.what());
    }
  }
  return Status::Ok();
}

Status Policy::LoadDefaults() {
  ParseCompositionMode(config_.composition, &composition_);
  if (Status s = SamplerSpecFrom(config_.sampler, &sampler_); !s.ok())
    return InvalidArgument(config_.file + ": " + s.message());
  std::unique_ptr<Sampler> probe;
  if (Status s = Sampler::Create(family_, sampler_, 1 << 20, "sampler", &probe); !s.ok())
    return InvalidArgument(config_.file + ": " + s.message());
  if (config_.weights.empty()) {
    default_weights_.assign(experts_.size(), 1.0f / float(experts_.size()));
  } else if (Status s = WeightsFromMap(*this, config_.weights, composition_,
                                       config_.file + ": weights", &default_weights_);
             !s.ok()) {
    return s;
  }
  for (const auto& [name, w] : config_.profiles) {
    std::vector<float> v;
    if (Status s = WeightsFromMap(*this, w, composition_, config_.file + ": profiles." + name, &v);
        !s.ok())
      return s;
    profiles_[name] = std::move(v);
  }
  return Status::Ok();
}

Status Policy::LoadGates(const std::vector<std::string>& plugin_dirs,
                         const RobotStateLimits& limits) {
  const std::string& pname = config_.name;
  std::vector<const Expert*> experts;
  for (const auto& e : experts_) experts.push_back(e.get());
  for (const GateRef& ref : config_.gates) {
    std::shared_ptr<PluginLibrary> lib;
    if (Status s = OpenPlugin(ref.plugin, plugin_dirs, OMNID_PLUGIN_GATE,
                              "policy '" + pname + "', gate", &lib);
        !s.ok())
      return s;
    std::unique_ptr<Gate> g;
    if (Status s = Gate::Create(ref.name, lib, ref.config_path, experts, n_obs_steps_, limits, &g);
        !s.ok())
      return Internal("policy '" + pname + "': " + s.message());
    gates_.push_back(std::move(g));
  }
  return Status::Ok();
}

int Policy::ExpertIndex(const std::string& name) const {
  for (size_t i = 0; i < experts_.size(); ++i) {
    if (experts_[i]->name() == name) return int(i);
  }
  return -1;
}

bool Policy::all_vjp() const {
  for (const auto& e : experts_)
    if (!e->has_vjp()) return false;
  return true;
}

Status Policy::CheckRealTime() {
  const RealTimeConfig& c = config_.real_time;
  real_time_method_ = !c.method.empty() ? c.method : all_vjp() ? "rtc" : "inpaint";
  if (real_time_method_ == "rtc" && !all_vjp() && c.fallback != "inpaint") {
    for (const auto& e : experts_)
      if (!e->has_vjp())
        return InvalidArgument(
            config_.file + ": key 'real_time.method': rtc needs the vjp of " +
            "every expert, and expert '" + e->name() + "' (plugin " + e->plugin_name() +
            ") offers none (set real_time.fallback: " + "inpaint, or method: inpaint)");
  }
  return Status::Ok();
}

std::vector<std::string> Policy::real_time_methods() const {
  std::vector<std::string> m;
  if (all_vjp()) m.push_back("rtc");
  m.push_back("inpaint");
  m.push_back("bid");
  return m;
}

void Policy::Normalize(float* actions, int steps) const {
  if (action_min_.empty()) return;
  for (int h = 0; h < steps; ++h) {
    for (int a = 0; a < action_dim_; ++a) {
      float& v = actions[h * action_dim_ + a];
      const float lo = action_min_[size_t(a)], range = action_max_[size_t(a)] - lo;
      v = range < 1e-4f ? v - lo : 2.0f * (v - lo) / range - 1.0f;  // see omnid_expert_info
    }
  }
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

}  // namespace omnid
