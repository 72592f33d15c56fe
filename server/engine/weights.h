// Weights: from names to expert order, renormalization over the experts a request can run, and
// the one resolution chain every request goes through (request, experiment arm, gates, profile,
// default; the gates' fallback is the profile or the default).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/status.h"
#include "engine/composer.h"

namespace omnid {

class Policy;

// Weights in expert order from a name -> weight map; unnamed experts get 0. `field` prefixes
// error messages (e.g. "weights"). Refuses unknown experts, non-finite values, negative weights
// (convex, l2) and all-zero weights.
Status WeightsFromMap(const Policy& policy, const std::map<std::string, float>& named,
                      CompositionMode mode, const std::string& field, std::vector<float>* out);

// Drops experts that are unavailable and renormalizes: convex/l2 to sum 1; linear keeps the
// original sum. Fails if no available expert has a non-zero weight.
Status RenormalizeAvailable(CompositionMode mode, const std::vector<bool>& available,
                            std::vector<float>* weights);

// Where a request's weights come from, resolved once per request by the planner.
struct WeightPlan {
  std::vector<float> weights;  // expert order; with `gated`, the fallback until the gates speak
  std::string source;          // "request" | "experiment" | "gate" | "profile" | "default"
  bool gated = false;          // the policy's gates choose the weights after encoding
  std::string experiment, arm;
  // The weights when the gates cannot decide, and their source ("profile" or "default").
  std::vector<float> fallback;
  std::string fallback_source;
};

// The gates' verdict for a row: the product of every gate's weights that ran (a gate whose inputs
// are missing is skipped), renormalized over the available experts. With no gate run (or nothing
// left), the plan's fallback.
Status ApplyGates(const std::vector<std::vector<float>>& gate_weights,
                  const std::vector<bool>& available, CompositionMode mode, WeightPlan* plan);

}  // namespace omnid
