// The engine's view of one Predict request and its answer, with no gRPC or proto types:
// server/service fills a PredictInput from a PredictRequest and a PredictResponse from a
// PredictResult (service/mapping.h). Byte payloads are views into the caller's message, which
// outlives the request.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "metrics/metrics.h"  // RequestTimings

namespace omnid {

class Policy;

enum class RgbEncoding { kUnspecified = 0, kRgb8 = 1, kPng = 2, kJpeg = 3 };
enum class DepthEncoding { kUnspecified = 0, kUint16Mm = 1, kFloat32M = 2, kPng16Mm = 3 };
enum class MaskEncoding { kUnspecified = 0, kLabel8 = 1, kPng = 2 };

struct EncodedImage {
  bool present = false;
  int encoding = 0;  // RgbEncoding, DepthEncoding or MaskEncoding
  uint32_t width = 0, height = 0;
  std::string_view data;
};

struct ViewInput {
  std::string name;
  EncodedImage rgb, depth, mask;
  bool has_intrinsics = false;
  float intrinsics[4] = {0, 0, 0, 0};  // fx, fy, cx, cy
  std::vector<float> extrinsics;       // 16 row-major values, or empty (identity)
};

struct TensorInput {
  std::string name;
  std::vector<int64_t> shape;
  const float* values = nullptr;
  int64_t count = 0;
};

struct ObservationInput {
  std::vector<ViewInput> views;
  const float* proprio = nullptr;
  int64_t proprio_count = 0;
  std::vector<TensorInput> extra;
  // Set by a StreamPredict session: the frame's id within the session (frames repeat across its
  // requests), so the engine reuses the frame as prepared and its features (0 = none).
  uint64_t frame_id = 0;
};

enum class CompositionRequest { kPolicy = 0, kConvex = 1, kLinear = 2, kL2 = 3, kUnknown = 99 };

struct SamplerRequest {
  bool present = false;
  std::string kind;    // "" = the policy's
  uint32_t steps = 0;  // 0 = the policy's
  float eta = 0.0f;
  std::vector<float> sigmas;  // consistency: the chain of noise levels
  std::string method;         // edm, flow: "euler" | "heun"
  uint32_t candidates = 0;    // bid: candidate chunks (0 = the policy's)
};

// Real-time chunking (engine/real_time.h): the actions that will run before the chunk takes over.
struct RealTimeInput {
  bool present = false;
  std::vector<float> prefix;  // K x action_dim, robot units (the session may have formed it)
  uint32_t delay = 0;         // D: prefix steps that surely run
  uint32_t mask_horizon = 0;  // the soft mask ends here (0 = K)
  std::string method;         // "rtc" | "inpaint" | "bid" | "" (the policy's)
  std::string schedule;       // "exp" | "linear" | "hard" | "" (the policy's)
  float beta_max = 0;         // 0 = the policy's
};

class SessionFrames;  // engine/session_frames.h

struct PredictInput {
  std::string policy, robot_id, episode_id, profile, experiment;
  std::vector<ObservationInput> observations;  // oldest first
  std::vector<std::pair<std::string, float>> weights;
  SamplerRequest sampler;
  std::optional<uint64_t> seed;
  CompositionRequest composition = CompositionRequest::kPolicy;
  int32_t priority = 0;
  RealTimeInput real_time;
  bool warmup = false;  // a warm-up request (service/warmup.h): joins no experiment
  // A session's frames ahead of its next request (PredictRequest.observe_only): prepared, and
  // encoded by the experts that encode per frame, then answered with no chunk.
  bool observe_only = false;
  int64_t size_bytes = 0;  // the wire size of the request
  // A StreamPredict session's prepared frames and frame features (observations carry frame ids),
  // or null.
  std::shared_ptr<SessionFrames> session;
  // The policy, once looked up in the generation the request is submitted on: whoever looks it
  // up first sets it, and the batcher and the planner use it rather than looking again.
  std::shared_ptr<Policy> resolved;
};

// An expert left out of a request because its inputs were missing, and why.
struct SkippedExpert {
  std::string expert, reason;  // e.g. "lift_pc", "camera 'front' depth missing"
};

struct PredictResult {
  std::string policy, robot_id, episode_id;
  std::vector<float> actions;  // horizon x action_dim, robot units
  int horizon = 0, action_dim = 0, n_action_steps = 0;
  float dt = 0;
  std::vector<std::pair<std::string, float>> applied_weights;
  std::vector<SkippedExpert> skipped;
  std::string experiment, arm, weight_source;
  uint64_t seed = 0;
  RequestTimings timings;
  // Real-time chunking: the method applied ("" none), the prefix steps conditioned on, and the
  // returned chunk's weighted RMS distance to the prefix (normalized units).
  std::string real_time_method;
  int real_time_prefix_steps = 0;
  float real_time_prefix_error = 0;
};

}  // namespace omnid
