// ObservationBundle: one request's validated and decoded observation history, and the
// preparation of each expert's (or gate's) declared inputs from it. Validation errors name the
// field path, e.g. observations[1].views["front"].depth: expected 84x84, got 64x64.
//
// Compressed images are measured from their headers before anything is decoded: a PNG or JPEG
// whose declared size exceeds limits.max_image_side, or whose pixels would take the request past
// limits.max_request_pixels, is refused without allocating it.
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>
#include <array>
#include <functional>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <tuple>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/image_decode.h"
#include "engine/request.h"
#include "plugin/expert.h"

namespace omnid {

struct DecodedView {
  cv::Mat rgb;    // CV_8UC3 in RGB order, or empty (also once the pixels are released)
  cv::Mat depth;  // CV_32FC1 metres (0 = no return), or empty
  cv::Mat mask;   // CV_8UC1 semantic labels (0 = background), or empty
  // The decoded sizes (empty: not sent); kept when the full-size pixels are released.
  cv::Size rgb_size, depth_size, mask_size;
  bool has_intrinsics = false, has_extrinsics = false;
  float fx = 0, fy = 0, cx = 0, cy = 0;
  Eigen::Matrix4f world_from_camera = Eigen::Matrix4f::Identity();
};

struct DecodedObservation {
  std::map<std::string, DecodedView> views;
  std::vector<float> proprio;
  std::map<std::string, std::vector<float>> extra;
  uint64_t frame_id = 0;
};

// One observation as the preparation reads it: the decoded frame (its views' sizes and cameras,
// proprio, extras; full-size pixels only while `pixels`), and what was made from it once for every
// consumer: each image resized to each size asked for, each camera's world-frame points in each
// workspace. A StreamPredict session keeps these across its calls (engine/session_frames.h), so
// a frame is decoded, resized and unprojected once however many calls and experts read it.
struct PreparedFrame {
  DecodedObservation obs;
  bool pixels = false;     // obs holds the full-size pixels
  bool validated = false;  // decoded and validated once (a session's frame is not checked again)
  using ImageKey = std::tuple<std::string, int, int, int>;  // camera, input kind, width, height
  using CloudKey = std::tuple<std::string, std::array<float, 6>>;  // camera, workspace lo / hi
  std::map<ImageKey, cv::Mat> images;
  std::map<CloudKey, std::vector<Eigen::Vector3f>> clouds;
  // A StreamPredict session's frame: its point clouds are subsampled once, with the seed of the
  // request that first prepared it (cloud_seed), as step 0, and kept by (cameras, workspace, N),
  // so the frame's cloud (and its encoding) is the same whichever call reads it. A unary
  // request's frames are subsampled with its own seed at their step.
  bool session_frame = false;
  bool has_cloud_seed = false;
  uint64_t cloud_seed = 0;
  using SampleKey = std::tuple<std::string, std::array<float, 6>, int>;
  std::map<SampleKey, std::vector<float>> samples;
  // Drops the full-size pixels (the sizes, cameras and everything prepared stay).
  void ReleasePixels();
};

// What preparing one request cost, for metrics and the profile: images decoded, resized and
// depth images unprojected (each at most once per frame, view and target).
struct PreparationCounts {
  int decoded = 0, resized = 0, unprojected = 0, reused_frames = 0;
  double decode_s = 0, prepare_s = 0;  // wall time decoding, and preparing every consumer's inputs
};

struct ObservationBundle {
  std::vector<std::shared_ptr<PreparedFrame>> steps;  // oldest first, exactly n_steps
  uint64_t seed = 0;                                  // for the point-cloud subsampling
  int first_index = 0;  // index of steps[0] in the request's observations
  // Decodes step s's full-size pixels again (a session's frame whose pixels were released, when
  // a consumer asks for a size not prepared before: after a reload, say).
  std::function<Status(size_t s)> redecode;
  PreparationCounts counts;
};

class SessionFrames;  // engine/session_frames.h

// What the policy expects, for validation.
struct ObservationExpectations {
  int n_steps = 1;       // the last n_steps observations are used
  int proprio_dim = -1;  // -1: no expert reads proprio
};

// Validates and decodes the last n_steps observations of `obs`. With a session, a frame it
// already holds (by frame_id) is taken from it undecoded, and a new one is added to it.
// `obs` and `limits` must outlive the bundle (it may decode again from them).
Status DecodeObservations(const std::vector<ObservationInput>& obs,
                          const ObservationExpectations& expect, const LimitsConfig& limits,
                          ObservationBundle* out, SessionFrames* session = nullptr);

// One prepared input of one request: [T, ...] values in the spec's layout.
struct PreparedInput {
  omnid_dtype dtype = OMNID_DTYPE_F32;
  std::vector<int64_t> shape;  // without the batch dimension
  std::vector<float> f32;
  std::vector<uint8_t> u8;
};

// Builds `consumer`'s inputs from the bundle. If an input's modality is absent from the
// observation, returns Ok with *missing set to the reason (the caller drops the consumer);
// returns an error when the data is present but unusable (wrong aspect ratio, no intrinsics,
// extrinsics that are not a rigid transform where a CAMERA input reads them).
Status PrepareInputs(const std::vector<InputSpec>& specs, ObservationBundle& bundle,
                     const std::string& consumer, std::vector<PreparedInput>* out,
                     std::string* missing);

// World-frame points from one depth image (OpenCV pinhole: pixel (u, v) at column u, row v;
// x = (u - cx) z / fx, y = (v - cy) z / fy), cropped to [lo, hi]. Exposed for tests.
void UnprojectDepth(const DecodedView& view, const std::array<float, 3>& lo,
                    const std::array<float, 3>& hi, std::vector<Eigen::Vector3f>* points);

}  // namespace omnid
