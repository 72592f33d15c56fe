// The policy-server action source (`rollout --server`): each rollout worker is one robot with its
// own StreamPredict session to omnid-server; the server keeps the observation history, so each
// call sends only the frames the server has not seen yet.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "omnid/sim/action_source.h"
#include "omnid/sim/env.h"
#include "omnid/v1/policy.pb.h"
#include "policy_client.h"

namespace omnid::sim {

/// Which robot and arm ran each episode, filled by the server sources (for `ab`). Thread-safe.
struct EpisodeArmLog {
  struct Entry {
    std::string robot_id, episode_id, experiment, arm;
  };
  void Record(std::uint64_t seed, Entry e) {
    std::lock_guard<std::mutex> lock(mu);
    entries[seed] = std::move(e);
  }
  bool Find(std::uint64_t seed, Entry* e) {
    std::lock_guard<std::mutex> lock(mu);
    auto it = entries.find(seed);
    if (it == entries.end()) return false;
    *e = it->second;
    return true;
  }
  std::mutex mu;
  std::map<std::uint64_t, Entry> entries;  // by episode seed
};

struct ServerSourceOptions {
  std::string target;  ///< HOST:PORT of omnid-server
  std::string policy;  ///< policy name
  std::map<std::string, double>
      weights;                         ///< expert weights for every request (empty: server decides)
  std::string profile;                 ///< named weight profile (empty: none)
  std::string robot_id = "omnid-sim";  ///< per worker: robot_id + "-" + worker index
  std::string experiment;              ///< join this A/B experiment (empty: none)
  std::string
      sampler;  ///< "ddim:10", "ddpm", "consistency:80,2,0.5", "flow:3:heun" (empty: the policy's)
  std::string image_encoding = "raw";    ///< "raw" or "png" for RGB and depth
  double timeout_s = 30;                 ///< per-request deadline
  client::ConnectionOptions connection;  ///< TLS / mTLS files and a bearer token
  /// A failed session (a replica gone) is reopened and the history re-sent, for this long.
  double reconnect_s = 5;
  std::shared_ptr<EpisodeArmLog> arm_log;  ///< when set, each episode's robot and arm go here
  /// Send each frame a request will read as it is rendered (observe-only, not waited for), so
  /// the request carries only its newest frame (stop-the-world rollouts; docs/sim.md).
  bool observe_ahead = false;
};

/// What the server says about the policy, for the rollout loop.
struct ServerPolicyFacts {
  int n_obs_steps = 1;
  int n_action_steps = 0;
  double dt = 0;
  bool needs_images = false;
  std::vector<std::string> cameras;  ///< the views the policy reads ...
  std::vector<bool> camera_rgb;      ///< ... with their RGB
  std::vector<bool> camera_depth;    ///< ... and their depth
  std::vector<bool> camera_mask;     ///< ... and their semantic mask
  std::vector<int> camera_width;     ///< ... the largest size an expert asks for (0: any)
  bool needs_masks = false;          ///< some camera's mask is read: render masks
};

/// What the policy asks of the simulator: masks when an expert reads them, and each camera at
/// least the largest size an expert asks for (a dual-resolution expert's high resolution).
void AskedFor(const ServerPolicyFacts& facts, EnvConfig* env);

/// One simulator view as a request's CameraView: RGB and/or depth (raw, or PNG and 16-bit PNG
/// millimetres when `png`), intrinsics and world-from-camera extrinsics.
void FillObservationView(const CameraView& v, bool png, bool rgb, bool depth, bool mask,
                         v1::CameraView* out);

/// Parses a --sampler value "KIND[:STEPS][:METHOD][:SIGMAS]" into a request's Sampler: KIND as
/// the server names it, STEPS an integer, METHOD euler or heun, SIGMAS comma-separated noise levels
/// (consistency), in any order after the kind. Empty text leaves the policy's sampler.
bool ParseSampler(const std::string& text, v1::Sampler* out, std::string* error);

/// Parses "name=w,name=w" (weights must be finite numbers, names unique). Empty text gives {}.
bool ParseWeights(const std::string& text, std::map<std::string, double>* weights,
                  std::string* error);

/// A factory of gRPC-backed sources after describing the policy (facts), or an empty function and
/// *error when the server cannot be reached, the policy is unknown or its actions are not 4-D.
ActionSourceFactory MakeServerSourceFactory(const ServerSourceOptions& options, std::string* error,
                                            ServerPolicyFacts* facts = nullptr);

/// The episode id the server source uses for an episode (also what `ab` reports outcomes under).
std::string ServerEpisodeId(const EpisodeInfo& episode);

}  // namespace omnid::sim
