// DDPM prediction types in terms of each other at one alpha-bar a (diffusers' conventions):
//   epsilon:           x_t = sqrt(a) x0 + sqrt(1 - a) eps
//   sample (x0):       m = x0
//   v_prediction:      m = sqrt(a) eps - sqrt(1 - a) x0
// Each is linear in the others given x_t, so one map serves the values and their vector-Jacobian
// products (with the cotangent in x_t's place and the expert's VJP in the output's). The
// scheduler's step and the tick's conversion of an expert's output to the policy's composed
// epsilon both use these.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "omnid_plugin.h"

namespace omnid::prediction {

// epsilon from the model output m of `type` at x_t = x.
inline double Epsilon(int32_t type, double x, double m, double a) {
  switch (type) {
    case OMNID_PREDICT_SAMPLE: return (x - std::sqrt(a) * m) / std::sqrt(1.0 - a);
    case OMNID_PREDICT_V: return std::sqrt(a) * m + std::sqrt(1.0 - a) * x;
    default: return m;
  }
}

// x0 from the model output m of `type` at x_t = x.
inline double Sample(int32_t type, double x, double m, double a) {
  switch (type) {
    case OMNID_PREDICT_SAMPLE: return m;
    case OMNID_PREDICT_V: return std::sqrt(a) * x - std::sqrt(1.0 - a) * m;
    default: return (x - std::sqrt(1.0 - a) * m) / std::sqrt(a);
  }
}

// In place over n values: m (the output of `type`) becomes epsilon. For a VJP, x is the cotangent
// and m the expert's vector-Jacobian product.
inline void ToEpsilon(int32_t type, const float* x, double a, size_t n, float* m) {
  if (type != OMNID_PREDICT_SAMPLE && type != OMNID_PREDICT_V) return;
  for (size_t i = 0; i < n; ++i) m[i] = float(Epsilon(type, x[i], m[i], a));
}

}  // namespace omnid::prediction
