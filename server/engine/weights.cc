#include "engine/weights.h"

#include <cmath>

#include "engine/policy.h"

namespace omnid {

Status WeightsFromMap(const Policy& policy, const std::map<std::string, float>& named,
                      CompositionMode mode, const std::string& field, std::vector<float>* out) {
  out->assign(policy.num_experts(), 0.0f);
  for (const auto& [name, w] : named) {
    const int i = policy.ExpertIndex(name);
    const std::string f = field + "[\"" + name + "\"]";
    if (i < 0) {
      std::string list;
      for (size_t k = 0; k < policy.num_experts(); ++k)
        list += (k ? ", " : "") + policy.expert(k).name();
      return InvalidArgument(f + ": policy '" + policy.name() + "' has no expert '" + name +
                             "' (experts: " + list + ")");
    }
    if (!std::isfinite(w)) return InvalidArgument(f + ": weight is not finite");
    if (w < 0 && mode != CompositionMode::kLinear)
      return InvalidArgument(f + ": negative weight " + std::to_string(w) + " not allowed in " +
                             CompositionModeName(mode) + " composition");
    (*out)[size_t(i)] = w;
  }
  bool any = false;
  for (float w : *out) any = any || w != 0.0f;
  if (!any) return InvalidArgument(field + ": all weights are zero");
  return Status::Ok();
}

Status RenormalizeAvailable(CompositionMode mode, const std::vector<bool>& available,
                            std::vector<float>* weights) {
  std::vector<float>& w = *weights;
  double total = 0, kept = 0;
  bool any = false;
  for (size_t i = 0; i < w.size(); ++i) {
    total += w[i];
    if (!available[i]) w[i] = 0.0f;
    kept += w[i];
    any = any || w[i] != 0.0f;
  }
  if (!any)
    return InvalidArgument("no expert with a non-zero weight has its inputs in the observation");
  double scale = 1.0;
  if (mode == CompositionMode::kLinear) {
    if (kept == total) return Status::Ok();  // nothing dropped: linear weights stay as given
    if (kept == 0.0) return InvalidArgument("the remaining linear weights sum to zero");
    scale = total / kept;
  } else {
    scale = 1.0 / kept;
  }
  for (float& v : w) v = float(v * scale);
  return Status::Ok();
}

Status ApplyGates(const std::vector<std::vector<float>>& gate_weights,
                  const std::vector<bool>& available, CompositionMode mode, WeightPlan* plan) {
  plan->gated = false;
  if (!gate_weights.empty()) {
    std::vector<float> w(available.size(), 1.0f);
    for (const auto& g : gate_weights)
      for (size_t e = 0; e < w.size(); ++e) w[e] *= g[e];
    if (RenormalizeAvailable(CompositionMode::kConvex, available, &w).ok()) {
      plan->weights = std::move(w);
      plan->source = "gate";
      return Status::Ok();
    }
  }
  // No gate could run, or together they left no available expert: the fallback.
  plan->weights = plan->fallback;
  plan->source = plan->fallback_source;
  if (Status s = RenormalizeAvailable(mode, available, &plan->weights); !s.ok())
    return InvalidArgument("observations: " + s.message());
  return Status::Ok();
}

}  // namespace omnid
