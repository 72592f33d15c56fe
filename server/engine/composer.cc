#include "engine/composer.h"

#include <cmath>

namespace omnid {

bool ParseCompositionMode(const std::string& s, CompositionMode* out) {
  if (s == "convex")
    *out = CompositionMode::kConvex;
  else if (s == "linear")
    *out = CompositionMode::kLinear;
  else if (s == "l2")
    *out = CompositionMode::kL2;
  else
    return false;
  return true;
}

const char* CompositionModeName(CompositionMode m) {
  switch (m) {
    case CompositionMode::kConvex: return "convex";
    case CompositionMode::kLinear: return "linear";
    case CompositionMode::kL2: return "l2";
  }
  return "convex";
}

void Compose(CompositionMode mode, const std::vector<const float*>& outputs,
             const std::vector<float>& weights, size_t n, float* out) {
  std::vector<double> acc(n, 0.0);
  if (mode == CompositionMode::kL2) {
    double scale = 0.0;
    for (size_t e = 0; e < outputs.size(); ++e) {
      if (outputs[e] == nullptr || weights[e] == 0.0f) continue;
      double sq = 0.0;
      for (size_t i = 0; i < n; ++i) sq += double(outputs[e][i]) * outputs[e][i];
      const double norm = std::sqrt(sq);
      scale += weights[e] * norm;
      if (norm == 0.0) continue;  // a zero prediction has no direction to contribute
      for (size_t i = 0; i < n; ++i) acc[i] += weights[e] * outputs[e][i] / norm;
    }
    for (size_t i = 0; i < n; ++i) out[i] = float(acc[i] * scale);
    return;
  }
  for (size_t e = 0; e < outputs.size(); ++e) {
    if (outputs[e] == nullptr || weights[e] == 0.0f) continue;
    for (size_t i = 0; i < n; ++i) acc[i] += double(weights[e]) * outputs[e][i];
  }
  for (size_t i = 0; i < n; ++i) out[i] = float(acc[i]);
}

}  // namespace omnid
