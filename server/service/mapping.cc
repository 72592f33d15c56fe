#include "service/mapping.h"

#include <filesystem>

#include "omnid_schedule.hpp"

namespace omnid {
namespace {

EncodedImage ImageView(int encoding, uint32_t w, uint32_t h, const std::string& data) {
  return EncodedImage{true, encoding, w, h, std::string_view(data)};
}

CompositionRequest ToComposition(v1::CompositionMode m) {
  switch (m) {
    case v1::COMPOSITION_MODE_UNSPECIFIED: return CompositionRequest::kPolicy;
    case v1::COMPOSITION_MODE_CONVEX: return CompositionRequest::kConvex;
    case v1::COMPOSITION_MODE_LINEAR: return CompositionRequest::kLinear;
    case v1::COMPOSITION_MODE_L2: return CompositionRequest::kL2;
    default: return CompositionRequest::kUnknown;
  }
}

v1::CompositionMode FromComposition(CompositionMode m) {
  switch (m) {
    case CompositionMode::kLinear: return v1::COMPOSITION_MODE_LINEAR;
    case CompositionMode::kL2: return v1::COMPOSITION_MODE_L2;
    case CompositionMode::kConvex: break;
  }
  return v1::COMPOSITION_MODE_CONVEX;
}

// The fields a camera must carry for an input that reads it.
void MarkFields(const InputSpec& in, v1::CameraSpec* c) {
  const bool cloud = in.kind == OMNID_INPUT_POINTCLOUD, camera = in.kind == OMNID_INPUT_CAMERA;
  c->set_rgb(c->rgb() || in.kind == OMNID_INPUT_RGB);
  c->set_depth(c->depth() || in.kind == OMNID_INPUT_DEPTH || cloud);
  c->set_mask(c->mask() || in.kind == OMNID_INPUT_MASK);
  c->set_intrinsics(c->intrinsics() || cloud || camera);
  c->set_extrinsics(c->extrinsics() || cloud || camera);
}

void ListFields(v1::CameraSpec* c) {
  c->clear_fields();
  const std::pair<bool, const char*> fields[] = {{c->rgb(), "rgb"},
                                                 {c->depth(), "depth"},
                                                 {c->mask(), "mask"},
                                                 {c->intrinsics(), "intrinsics"},
                                                 {c->extrinsics(), "extrinsics"}};
  for (const auto& [on, name] : fields)
    if (on) c->add_fields(name);
}

// The camera `cam` as input `in` reads it: its size (0 x 0 with any_size for a point cloud, which
// reads any) and fields.
v1::CameraSpec CameraOf(const InputSpec& in, const std::string& cam) {
  v1::CameraSpec c;
  c.set_name(cam);
  c.set_width(uint32_t(in.width));
  c.set_height(uint32_t(in.height));
  c.set_any_size(in.kind == OMNID_INPUT_POINTCLOUD);
  MarkFields(in, &c);
  ListFields(&c);
  return c;
}

// Merges one input's view of a camera into the union over the policy's experts.
void MergeCamera(const v1::CameraSpec& c, v1::CameraSpec* u) {
  u->set_name(c.name());
  if (c.width() > u->width()) {
    u->set_width(c.width());
    u->set_height(c.height());
  }
  u->set_any_size((u->width() == 0) && (u->any_size() || c.any_size()));
  u->set_rgb(u->rgb() || c.rgb());
  u->set_depth(u->depth() || c.depth());
  u->set_intrinsics(u->intrinsics() || c.intrinsics());
  u->set_extrinsics(u->extrinsics() || c.extrinsics());
  u->set_mask(u->mask() || c.mask());
  ListFields(u);
}

void DescribeExpert(const Expert& e, v1::ExpertDescription* ed,
                    std::map<std::string, v1::CameraSpec>* cams) {
  ed->set_name(e.name());
  ed->set_plugin(e.plugin_name());
  ed->set_modality(e.spec().modality);
  ed->set_condition_dim(uint32_t(e.spec().cond_dim));
  ed->set_family(FamilyName(e.spec().family));
  ed->set_vjp(e.has_vjp());
  for (const InputSpec& in : e.spec().inputs) {
    if (in.kind == OMNID_INPUT_PROPRIO) ed->set_proprio_dim(uint32_t(in.length));
    if (in.kind == OMNID_INPUT_EXTRA) ed->add_extra_inputs(in.name);
    for (const std::string& cam : in.cameras) {
      const v1::CameraSpec c = CameraOf(in, cam);
      *ed->add_cameras() = c;
      MergeCamera(c, &(*cams)[cam]);
    }
  }
}

}  // namespace

void ToObservationInput(const v1::Observation& o, ObservationInput* out) {
  out->views.clear();
  for (const auto& [name, v] : o.views()) {
    ViewInput view;
    view.name = name;
    if (v.has_rgb())
      view.rgb =
          ImageView(int(v.rgb().encoding()), v.rgb().width(), v.rgb().height(), v.rgb().data());
    if (v.has_depth())
      view.depth = ImageView(int(v.depth().encoding()), v.depth().width(), v.depth().height(),
                             v.depth().data());
    if (v.has_mask())
      view.mask =
          ImageView(int(v.mask().encoding()), v.mask().width(), v.mask().height(), v.mask().data());
    if (v.has_intrinsics()) {
      view.has_intrinsics = true;
      const auto& k = v.intrinsics();
      view.intrinsics[0] = k.fx();
      view.intrinsics[1] = k.fy();
      view.intrinsics[2] = k.cx();
      view.intrinsics[3] = k.cy();
    }
    view.extrinsics.assign(v.extrinsics().begin(), v.extrinsics().end());
    out->views.push_back(std::move(view));
  }
  out->proprio = o.proprio().data();
  out->proprio_count = o.proprio_size();
  for (const auto& [name, t] : o.extra()) {
    TensorInput ti;
    ti.name = name;
    ti.shape.assign(t.shape().begin(), t.shape().end());
    ti.values = t.values().data();
    ti.count = t.values_size();
    out->extra.push_back(std::move(ti));
  }
}

void ToPredictInput(const v1::PredictRequest& r, PredictInput* out) {
  out->policy = r.policy();
  out->robot_id = r.robot_id();
  out->episode_id = r.episode_id();
  out->profile = r.profile();
  out->experiment = r.experiment();
  out->observations.resize(size_t(r.observations_size()));
  for (int i = 0; i < r.observations_size(); ++i)
    ToObservationInput(r.observations(i), &out->observations[size_t(i)]);
  out->weights.assign(r.weights().begin(), r.weights().end());
  if (r.has_sampler()) {
    const auto& s = r.sampler();
    out->sampler.present = true;
    out->sampler.kind = s.kind();
    out->sampler.steps = s.steps();
    out->sampler.eta = s.eta();
    out->sampler.sigmas.assign(s.sigmas().begin(), s.sigmas().end());
    out->sampler.method = s.method();
    out->sampler.candidates = s.candidates();
  }
  if (r.has_real_time()) {
    const v1::RealTime& t = r.real_time();
    RealTimeInput& rt = out->real_time;
    rt.present = true;
    rt.prefix.assign(t.prefix().begin(), t.prefix().end());
    rt.delay = t.delay();
    rt.mask_horizon = t.mask_horizon();
    rt.method = t.method();
    rt.schedule = t.schedule();
    rt.beta_max = t.beta_max();
  }
  if (r.has_seed()) out->seed = r.seed();
  out->composition = ToComposition(r.composition());
  out->priority = r.priority();
  out->observe_only = r.observe_only();
  out->size_bytes = int64_t(r.ByteSizeLong());
}

void ToPredictResponse(const PredictResult& r, v1::PredictResponse* out) {
  out->mutable_actions()->Assign(r.actions.begin(), r.actions.end());
  out->set_horizon(uint32_t(r.horizon));
  out->set_action_dim(uint32_t(r.action_dim));
  out->set_n_action_steps(uint32_t(r.n_action_steps));
  out->set_dt(r.dt);
  for (const auto& [name, w] : r.applied_weights) (*out->mutable_applied_weights())[name] = w;
  for (const SkippedExpert& s : r.skipped) {
    out->add_skipped_experts(s.expert);
    v1::SkippedExpert* k = out->add_skipped();
    k->set_name(s.expert);
    k->set_reason(s.reason);
  }
  out->set_real_time_method(r.real_time_method);
  out->set_real_time_prefix_steps(uint32_t(r.real_time_prefix_steps));
  out->set_real_time_prefix_error(r.real_time_prefix_error);
  out->set_experiment(r.experiment);
  out->set_arm(r.arm);
  out->set_seed(r.seed);
  out->set_weight_source(r.weight_source);
  out->set_policy(r.policy);
  out->set_robot_id(r.robot_id);
  out->set_episode_id(r.episode_id);
  auto* tm = out->mutable_timings();
  auto us = [](double s) { return int64_t(s * 1e6); };
  tm->set_queue_us(us(r.timings.queue_s));
  tm->set_preprocess_us(us(r.timings.preprocess_s));
  tm->set_encode_us(us(r.timings.encode_s));
  tm->set_denoise_us(us(r.timings.denoise_s));
  tm->set_total_us(us(r.timings.total_s));
}

v1::PolicyDescription Describe(const Policy& p) {
  v1::PolicyDescription d;
  d.set_name(p.name());
  std::map<std::string, v1::CameraSpec> cams;
  for (size_t i = 0; i < p.num_experts(); ++i) {
    v1::ExpertDescription* ed = d.add_experts();
    DescribeExpert(p.expert(i), ed, &cams);
    if (i < p.config().experts.size())  // the model folder of config/models/<model>/expert.yaml
      ed->set_model(std::filesystem::path(p.config().experts[i].config_path)
                        .parent_path()
                        .filename()
                        .string());
    (*d.mutable_default_weights())[p.expert(i).name()] = p.default_weights()[i];
  }
  for (auto& [name, c] : cams) *d.add_cameras() = c;
  d.set_proprio_dim(uint32_t(std::max(p.proprio_dim(), 0)));
  d.set_action_dim(uint32_t(p.action_dim()));
  d.set_horizon(uint32_t(p.horizon()));
  d.set_n_obs_steps(uint32_t(p.n_obs_steps()));
  d.set_n_action_steps(uint32_t(p.n_action_steps()));
  d.set_dt(p.dt());
  for (const auto& [pname, w] : p.profiles()) {
    auto& prof = (*d.mutable_profiles())[pname];
    for (size_t i = 0; i < p.num_experts(); ++i)
      (*prof.mutable_weights())[p.expert(i).name()] = w[i];
  }
  const SamplerConfig& sc = p.config().sampler;
  d.mutable_sampler()->set_kind(sc.kind);
  d.mutable_sampler()->set_steps(uint32_t(sc.steps));
  d.mutable_sampler()->set_eta(sc.eta);
  for (double s : sc.sigmas) d.mutable_sampler()->add_sigmas(float(s));
  if (sc.kind == "edm" || sc.kind == "flow") d.mutable_sampler()->set_method(sc.method);
  d.set_composition(FromComposition(p.composition()));
  const FamilySchedule& f = p.family();
  d.set_family(FamilyName(f.family));
  if (f.family == OMNID_FAMILY_DDPM) {
    d.set_prediction_type(sdk::prediction_type_name(f.ddpm.prediction_type));
    d.set_num_train_timesteps(uint32_t(f.ddpm.num_train_timesteps));
    d.set_beta_schedule(sdk::beta_schedule_name(f.ddpm.beta_schedule));
  } else if (f.family != OMNID_FAMILY_FLOW) {
    d.set_sigma_min(f.noise.sigma_min);
    d.set_sigma_max(f.noise.sigma_max);
  }
  std::string gates;
  for (const auto& g : p.gates()) gates += (gates.empty() ? "" : ",") + g->name();
  d.set_gate(gates);
  d.set_default_experiment(p.config().default_experiment);
  for (const std::string& m : p.real_time_methods()) d.add_real_time_methods(m);
  d.set_real_time_method(p.real_time_method());
  d.mutable_sampler()->set_candidates(uint32_t(sc.candidates));
  return d;
}

OutcomeReport ToOutcomeReport(const v1::ReportOutcomeRequest& r) {
  OutcomeReport o;
  o.experiment = r.experiment();
  o.robot_id = r.robot_id();
  o.episode_id = r.episode_id();
  o.success = r.success();
  o.reward = r.reward();
  o.metrics.insert(r.metrics().begin(), r.metrics().end());
  return o;
}

void ToReportOutcomeResponse(const OutcomeAck& a, v1::ReportOutcomeResponse* out) {
  out->set_duplicate(a.duplicate);
  out->set_arm(a.arm);
}

void ToExperimentReport(const ExperimentSummary& s, v1::ExperimentReport* out) {
  out->set_name(s.name);
  out->set_policy(s.policy);
  out->set_mode(s.mode);
  out->set_control_arm(s.control_arm);
  for (const ArmSummary& a : s.arms) {
    v1::ArmReport* r = out->add_arms();
    r->set_name(a.name);
    r->set_episodes(a.episodes);
    r->set_successes(a.successes);
    r->set_success_rate(a.success_rate);
    r->set_ci95_low(a.ci95_low);
    r->set_ci95_high(a.ci95_high);
    r->set_mean_reward(a.mean_reward);
    r->set_traffic_share(a.traffic_share);
    r->set_latency_p50_ms(a.latency_p50_ms);
    r->set_latency_p95_ms(a.latency_p95_ms);
    r->set_p_value_vs_control(a.p_value_vs_control);
    r->mutable_weights()->insert(a.weights.begin(), a.weights.end());
  }
}

}  // namespace omnid
