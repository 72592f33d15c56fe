// The policy-server action source (`rollout --server`): each rollout worker is one robot with its
// own StreamPredict session to omnid-server; the server keeps the observation history, so each
// call sends only the frames the server has not seen yet.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "omnid/sim/action_source.h"

namespace omnid::sim {

struct ServerSourceOptions {
  std::string target;  ///< HOST:PORT of omnid-server
  std::string policy;  ///< policy name
  std::map<std::string, double>
      weights;                         ///< expert weights for every request (empty: server decides)
  std::string profile;                 ///< named weight profile (empty: none)
  std::string robot_id = "omnid-sim";  ///< per worker: robot_id + "-" + worker index
  std::string experiment;              ///< join this A/B experiment (empty: none)
  std::string sampler;                 ///< "ddim:10", "ddpm" (empty: the policy's)
  std::string image_encoding = "raw";  ///< "raw" or "png" for RGB and depth
  double timeout_s = 30;               ///< per-request deadline
};

/// What the server says about the policy, for the rollout loop.
struct ServerPolicyFacts {
  int n_obs_steps = 1;
  int n_action_steps = 0;
  double dt = 0;
  bool needs_images = false;
  std::vector<std::string> cameras;
};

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
