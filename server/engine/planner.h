// Planner: turns one request into a Plan, single-threaded and without gRPC. Everything that can
// be refused is refused here, before anything queues: string lengths, the request size, the
// composition mode, the sampler, the weights and profile, and every observation. Then each
// expert's (and gate's) inputs are prepared once, the decoded full-size images are released, and
// only then, for a valid request, is an experiment arm assigned. The weight plan holds the whole
// resolution chain (request, arm, gates, profile, default).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/generation.h"
#include "engine/observation.h"
#include "engine/real_time.h"
#include "engine/request.h"
#include "engine/sampler.h"
#include "engine/weights.h"

namespace omnid {

class SessionFrames;

struct Plan {
  std::shared_ptr<const Generation> generation;  // keeps the policy's experts loaded
  std::shared_ptr<Policy> policy;
  std::string robot_id, episode_id;
  int32_t priority = 0;
  bool observe_only = false;  // frames ahead of a session's request: prepared and encoded, no chunk
  CompositionMode mode = CompositionMode::kConvex;
  std::unique_ptr<Sampler> sampler;  // row 0's; bid candidates get their own from sampler_spec
  SamplerSpec sampler_spec;
  uint64_t seed = 0;
  RealTimePlan real_time;
  std::vector<bool> available;                     // per expert: its inputs are in the observation
  std::vector<std::vector<PreparedInput>> inputs;  // per expert
  std::vector<bool> gate_ready;                    // per gate: its inputs are in the observation
  std::vector<std::vector<PreparedInput>> gate_inputs;
  std::vector<SkippedExpert> skipped;
  WeightPlan weights;
  // Per-frame encoding for a session: the frame ids of the history and the session's cache;
  // frame_mode[e] when expert e encodes per frame from deterministic inputs.
  std::vector<uint64_t> frame_ids;
  std::shared_ptr<SessionFrames> frames;
  std::vector<bool> frame_mode;
  PreparationCounts preparation;  // images decoded / resized, depth unprojected for this request

  size_t chunk_size() const { return size_t(policy->horizon()) * size_t(policy->action_dim()); }
  // Expert e is computed: its inputs are here and it has weight (or the gates may give it some).
  bool needs(size_t e) const {
    return available[e] && (weights.gated || weights.weights[e] != 0.0f);
  }
};

// Plans `in` against `generation`. NOT_FOUND for an unknown policy or experiment, INVALID_ARGUMENT
// naming the field for anything malformed.
Status MakePlan(const PredictInput& in, std::shared_ptr<const Generation> generation,
                const LimitsConfig& limits, Plan* out);

}  // namespace omnid
