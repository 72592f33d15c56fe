#include "engine/planner.h"

#include <climits>
#include <random>

#include "engine/session_frames.h"

namespace omnid {
namespace {

Status CheckString(const std::string& field, const std::string& value, const LimitsConfig& limits) {
  if (int64_t(value.size()) > limits.max_string_bytes)
    return InvalidArgument(field + ": " + std::to_string(value.size()) +
                           " bytes exceed limits.max_string_bytes (" +
                           std::to_string(limits.max_string_bytes) + ")");
  return Status::Ok();
}

// Every client-supplied string and map key has a length limit.
Status CheckStrings(const PredictInput& in, const LimitsConfig& limits) {
  const std::pair<const char*, const std::string*> fields[] = {
      {"policy", &in.policy},
      {"robot_id", &in.robot_id},
      {"episode_id", &in.episode_id},
      {"profile", &in.profile},
      {"experiment", &in.experiment},
      {"sampler.kind", &in.sampler.kind},
      {"sampler.method", &in.sampler.method}};
  for (const auto& [name, value] : fields)
    if (Status s = CheckString(name, *value, limits); !s.ok()) return s;
  for (const auto& [name, w] : in.weights)
    if (Status s = CheckString("weights (a key)", name, limits); !s.ok()) return s;
  for (size_t i = 0; i < in.observations.size(); ++i) {
    const std::string f = "observations[" + std::to_string(i) + "]";
    for (const ViewInput& v : in.observations[i].views)
      if (Status s = CheckString(f + ".views (a key)", v.name, limits); !s.ok()) return s;
    for (const TensorInput& t : in.observations[i].extra)
      if (Status s = CheckString(f + ".extra (a key)", t.name, limits); !s.ok()) return s;
  }
  return Status::Ok();
}

Status ResolveMode(CompositionRequest c, const Policy& p, CompositionMode* mode) {
  switch (c) {
    case CompositionRequest::kPolicy: *mode = p.composition(); return Status::Ok();
    case CompositionRequest::kConvex: *mode = CompositionMode::kConvex; return Status::Ok();
    case CompositionRequest::kLinear: *mode = CompositionMode::kLinear; return Status::Ok();
    case CompositionRequest::kL2: *mode = CompositionMode::kL2; return Status::Ok();
    case CompositionRequest::kUnknown: break;
  }
  return InvalidArgument("composition: unknown mode");
}

// The policy's sampler with the request's overrides.
Status MakeSampler(const SamplerRequest& r, const Policy& p, const LimitsConfig& limits,
                   std::unique_ptr<Sampler>* out, SamplerSpec* spec_out) {
  SamplerSpec spec = p.sampler();
  if (r.present) {
    const SamplerKind policy_kind = spec.kind;
    if (!r.kind.empty() && !ParseSamplerKind(r.kind, &spec.kind))
      return InvalidArgument("sampler.kind: expected " + SupportedKinds(p.family().family) +
                             ", got \"" + r.kind + "\"");
    if (r.steps != 0) {
      spec.steps = int(std::min<uint32_t>(r.steps, uint32_t(INT32_MAX)));
    } else if (spec.kind != policy_kind) {
      // Switching kind without steps: DDPM defaults to every train timestep.
      spec.steps =
          spec.kind == SamplerKind::kDdpm ? p.family().ddpm.num_train_timesteps : p.sampler().steps;
    }
    if (spec.kind != policy_kind) spec.sigmas.clear();
    if (r.eta != 0.0f) {
      if (spec.kind != SamplerKind::kDdim)
        return InvalidArgument("sampler.eta: only the ddim sampler takes eta");
      spec.eta = r.eta;
    }
    if (!r.sigmas.empty()) {
      if (spec.kind != SamplerKind::kConsistency)
        return InvalidArgument(
            "sampler.sigmas: only the consistency sampler takes a chain of noise levels");
      spec.sigmas.assign(r.sigmas.begin(), r.sigmas.end());
      if (r.steps == 0) spec.steps = int(r.sigmas.size());
    }
    if (!r.method.empty()) {
      if (r.method != "euler" && r.method != "heun")
        return InvalidArgument("sampler.method: expected \"euler\" or \"heun\", got \"" + r.method +
                               "\"");
      if (spec.kind != SamplerKind::kEdm && spec.kind != SamplerKind::kFlow)
        return InvalidArgument("sampler.method: only the edm and flow samplers take a method");
      spec.heun = r.method == "heun";
    }
  }
  *spec_out = spec;
  return Sampler::Create(p.family(), spec, limits.max_sampler_steps, "sampler", out);
}

// Decodes the observations and prepares each expert's and gate's inputs; the decoded images are
// released when this returns.
Status PrepareAll(const PredictInput& in, const Policy& p, const LimitsConfig& limits, Plan* plan) {
  ObservationExpectations expect;
  expect.n_steps = p.n_obs_steps();
  expect.proprio_dim = p.proprio_dim();
  ObservationBundle bundle;
  if (Status s = DecodeObservations(in.observations, expect, limits, &bundle, in.session.get());
      !s.ok())
    return s;
  bundle.seed = plan->seed;
  const size_t E = p.num_experts();
  plan->inputs.resize(E);
  plan->available.assign(E, false);
  for (size_t e = 0; e < E; ++e) {
    std::string missing;
    const Expert& ex = p.expert(e);
    if (Status s = PrepareInputs(ex.spec().inputs, bundle, ex.name(), &plan->inputs[e], &missing);
        !s.ok())
      return s;
    plan->available[e] = missing.empty();
    if (!missing.empty()) plan->skipped.push_back({ex.name(), missing});
  }
  plan->gate_inputs.resize(p.gates().size());
  plan->gate_ready.assign(p.gates().size(), false);
  for (size_t g = 0; g < p.gates().size(); ++g) {
    std::string missing;
    const Gate& gate = *p.gates()[g];
    if (Status s =
            PrepareInputs(gate.inputs(), bundle, gate.name(), &plan->gate_inputs[g], &missing);
        !s.ok())
      return s;
    plan->gate_ready[g] = missing.empty();
  }
  for (const auto& f : bundle.steps) {
    plan->frame_ids.push_back(f->obs.frame_id);
    f->ReleasePixels();  // what every consumer read is prepared; a session keeps only that
  }
  if (in.session) in.session->Retain(plan->frame_ids);
  plan->preparation = bundle.counts;
  return Status::Ok();
}

// Per-frame encoding needs a session cache and frames with ids; every input of a session frame
// depends on the frame alone (a session frame's point cloud is subsampled once, with the seed of
// the request that first prepared it).
void ChooseFrameMode(const PredictInput& in, const Policy& p, Plan* plan) {
  plan->frames = in.session;
  plan->frame_mode.assign(p.num_experts(), false);
  bool ids = plan->frames != nullptr;
  for (uint64_t id : plan->frame_ids) ids = ids && id != 0;
  if (!ids) return;
  for (size_t e = 0; e < p.num_experts(); ++e) plan->frame_mode[e] = p.expert(e).encodes_frames();
}

// request weights > experiment arm > gates > profile > default; the gates fall back to the
// profile or the default.
Status ResolveWeights(const PredictInput& in, const Policy& p, const Generation& gen,
                      std::vector<float> request, Plan* plan) {
  WeightPlan& w = plan->weights;
  const std::vector<float>* profile = nullptr;
  if (!in.profile.empty()) profile = &p.profiles().at(in.profile);
  w.fallback = profile ? *profile : p.default_weights();
  w.fallback_source = profile ? "profile" : "default";
  if (!request.empty()) {
    w.weights = std::move(request);
    w.source = "request";
  } else if (!in.warmup && !in.observe_only &&
             (!in.experiment.empty() || !p.config().default_experiment.empty())) {
    if (!gen.arms) {
      if (!in.experiment.empty())
        return NotFound("experiment: no experiment named '" + in.experiment + "'");
    } else {
      ArmChoice arm;
      if (Status s = gen.arms(p, in.experiment, in.robot_id, in.episode_id, &arm); !s.ok())
        return s;
      w.experiment = arm.experiment;
      w.arm = arm.arm;
      if (arm.in_arm && !arm.gate && !arm.weights.empty()) {
        w.weights = std::move(arm.weights);
        w.source = "experiment";
      }
    }
  }
  bool gates_ready = false;
  for (bool r : plan->gate_ready) gates_ready = gates_ready || r;
  if (w.source.empty() && !p.gates().empty() && gates_ready) {
    w.gated = true;
    w.source = "gate";
    w.weights.assign(p.num_experts(), 1.0f);  // until the gates speak, every available expert runs
    return Status::Ok();
  }
  if (w.source.empty()) {
    w.weights = w.fallback;
    w.source = w.fallback_source;
  }
  if (Status s = RenormalizeAvailable(plan->mode, plan->available, &w.weights); !s.ok())
    return InvalidArgument("observations: " + s.message() +
                           " (skipped: " + std::to_string(plan->skipped.size()) + " experts)");
  return Status::Ok();
}

Status CheckNegative(const std::vector<float>& w, const Policy& p, CompositionMode mode,
                     const std::string& source) {
  if (mode == CompositionMode::kLinear) return Status::Ok();
  for (size_t e = 0; e < w.size(); ++e)
    if (w[e] < 0)
      return InvalidArgument("composition: " + std::string(CompositionModeName(mode)) +
                             " needs non-negative weights, but the " + source + " weight of '" +
                             p.expert(e).name() + "' is " + std::to_string(w[e]));
  return Status::Ok();
}

}  // namespace

Status MakePlan(const PredictInput& in, std::shared_ptr<const Generation> generation,
                const LimitsConfig& limits, Plan* out) {
  if (Status s = CheckStrings(in, limits); !s.ok()) return s;
  std::shared_ptr<Policy> policy =
      in.resolved != nullptr ? in.resolved : generation->Find(in.policy);
  if (policy == nullptr) return NoSuchPolicy(in.policy);
  const Policy& p = *policy;
  if (in.size_bytes > limits.max_request_bytes)
    return InvalidArgument("request: " + std::to_string(in.size_bytes) +
                           " bytes exceed limits.max_request_bytes (" +
                           std::to_string(limits.max_request_bytes) + ")");
  out->generation = generation;
  out->policy = policy;
  out->robot_id = in.robot_id;
  out->episode_id = in.episode_id;
  out->priority = in.priority;
  out->observe_only = in.observe_only;
  // Cheap checks first: composition, sampler, weights, profile.
  if (Status s = ResolveMode(in.composition, p, &out->mode); !s.ok()) return s;
  if (Status s = MakeSampler(in.sampler, p, limits, &out->sampler, &out->sampler_spec); !s.ok())
    return s;
  out->seed = in.seed ? *in.seed
                      : uint64_t(std::random_device{}()) * 0x100000001ull + std::random_device{}();
  std::vector<float> request;
  if (!in.weights.empty()) {
    std::map<std::string, float> named(in.weights.begin(), in.weights.end());
    if (Status s = WeightsFromMap(p, named, out->mode, "weights", &request); !s.ok()) return s;
  }
  if (!in.profile.empty() && !p.profiles().count(in.profile)) {
    std::string list;
    for (const auto& kv : p.profiles()) list += (list.empty() ? "" : ", ") + kv.first;
    return InvalidArgument("profile: policy '" + p.name() + "' has no profile '" + in.profile +
                           "' (profiles: " + (list.empty() ? "none" : list) + ")");
  }
  if (Status s = CheckRealTimeInput(in.real_time, in.sampler, p); !s.ok()) return s;
  // The observations, then (only for a valid request) the arm and the weights.
  if (Status s = PrepareAll(in, p, limits, out); !s.ok()) return s;
  ChooseFrameMode(in, p, out);
  if (Status s = ResolveWeights(in, p, *generation, std::move(request), out); !s.ok()) return s;
  const WeightPlan& w = out->weights;
  if (Status s = w.gated ? CheckNegative(w.fallback, p, out->mode, w.fallback_source)
                         : CheckNegative(w.weights, p, out->mode, w.source);
      !s.ok())
    return s;
  std::vector<bool> runs(p.num_experts());
  for (size_t e = 0; e < runs.size(); ++e) runs[e] = out->needs(e);
  return MakeRealTimePlan(in.real_time, in.sampler, p, runs, &out->real_time);
}

}  // namespace omnid
