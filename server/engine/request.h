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
  int64_t size_bytes = 0;  // the wire size of the request
  // A StreamPredict session's prepared frames and frame features (observations carry frame ids),
  // or null.
  std::shared_ptr<SessionFrames> session;
};

struct PredictResult {
  std::string policy, robot_id, episode_id;
  std::vector<float> actions;  // horizon x action_dim, robot units
  int horizon = 0, action_dim = 0, n_action_steps = 0;
  float dt = 0;
  std::vector<std::pair<std::string, float>> applied_weights;
  std::vector<std::string> skipped_experts;
  std::string experiment, arm, weight_source;
  uint64_t seed = 0;
  RequestTimings timings;
};

}  // namespace omnid
