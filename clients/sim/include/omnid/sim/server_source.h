// The policy-server action source (`rollout --server`): options parsed here; the gRPC client
// itself is later work and plugs in by implementing MakeServerSourceFactory.
#pragma once

#include <map>
#include <string>

#include "omnid/sim/action_source.h"

namespace omnid::sim {

struct ServerSourceOptions {
  std::string target;  ///< HOST:PORT of omnid-server
  std::string policy;  ///< policy name
  std::map<std::string, double>
      weights;                         ///< expert weights for every request (empty: server decides)
  std::string profile;                 ///< named weight profile (empty: none)
  std::string robot_id = "omnid-sim";  ///< per worker: robot_id + "-" + worker index
};

/// Parses "name=w,name=w" (weights must be finite numbers, names unique). Empty text gives {}.
bool ParseWeights(const std::string& text, std::map<std::string, double>* weights,
                  std::string* error);

/// A factory of gRPC-backed sources, or an empty function and *error when it cannot be made
/// (today: always, "not built yet").
ActionSourceFactory MakeServerSourceFactory(const ServerSourceOptions& options, std::string* error);

}  // namespace omnid::sim
