// Composer: mixes the experts' model outputs for one row, in the normalized action space.
//   convex: sum_i w_i y_i with w >= 0 summing to 1 (the caller renormalizes);
//   linear: sum_i w_i y_i with any real weights (GPC-style extrapolation);
//   l2:     (sum_i w_i y_i/|y_i|) * (sum_i w_i |y_i|), |.| the L2 norm over the whole chunk, so
//           the composed output keeps the experts' scale.
#pragma once

#include <string>
#include <vector>

namespace omnid {

enum class CompositionMode { kConvex, kLinear, kL2 };

bool ParseCompositionMode(const std::string& s, CompositionMode* out);
const char* CompositionModeName(CompositionMode m);

// outputs[i] points at expert i's n values (nullptr for an expert with weight 0, skipped).
void Compose(CompositionMode mode, const std::vector<const float*>& outputs,
             const std::vector<float>& weights, size_t n, float* out);

}  // namespace omnid
