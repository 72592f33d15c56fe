// Noise schedules shared by the server's samplers and by plugins that need the training schedule
// (the Gaussian reference expert). Formulas are those of diffusers' DDPMScheduler, which Diffusion
// Policy and LeRobot train with.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "omnid_plugin.h"

namespace omnid::sdk {

// alphas_cumprod[t] for t in [0, num_train_timesteps).
inline std::vector<double> alphas_cumprod(const omnid_schedule& s) {
  const int n = s.num_train_timesteps;
  if (n <= 0) throw std::invalid_argument("num_train_timesteps must be positive");
  std::vector<double> betas(n);
  switch (s.beta_schedule) {
    case OMNID_BETA_LINEAR:
      for (int i = 0; i < n; ++i) {
        const double f = n == 1 ? 0.0 : double(i) / double(n - 1);
        betas[i] = double(s.beta_start) + f * (double(s.beta_end) - double(s.beta_start));
      }
      break;
    case OMNID_BETA_SCALED_LINEAR: {
      const double a = std::sqrt(double(s.beta_start)), b = std::sqrt(double(s.beta_end));
      for (int i = 0; i < n; ++i) {
        const double f = n == 1 ? 0.0 : double(i) / double(n - 1);
        betas[i] = std::pow(a + f * (b - a), 2.0);
      }
      break;
    }
    case OMNID_BETA_SQUAREDCOS_CAP_V2: {
      auto alpha_bar = [](double t) {
        const double c = std::cos((t + 0.008) / 1.008 * std::numbers::pi / 2.0);
        return c * c;
      };
      for (int i = 0; i < n; ++i) {
        const double t1 = double(i) / n, t2 = double(i + 1) / n;
        betas[i] = std::min(1.0 - alpha_bar(t2) / alpha_bar(t1), 0.999);
      }
      break;
    }
    default:
      throw std::invalid_argument("unknown beta_schedule " + std::to_string(s.beta_schedule));
  }
  std::vector<double> out(n);
  double prod = 1.0;
  for (int i = 0; i < n; ++i) {
    prod *= 1.0 - betas[i];
    out[i] = prod;
  }
  return out;
}

inline const char* beta_schedule_name(int32_t b) {
  switch (b) {
    case OMNID_BETA_LINEAR: return "linear";
    case OMNID_BETA_SCALED_LINEAR: return "scaled_linear";
    case OMNID_BETA_SQUAREDCOS_CAP_V2: return "squaredcos_cap_v2";
    default: return "unknown";
  }
}

inline int32_t parse_beta_schedule(const std::string& s) {
  if (s == "linear") return OMNID_BETA_LINEAR;
  if (s == "scaled_linear") return OMNID_BETA_SCALED_LINEAR;
  if (s == "squaredcos_cap_v2") return OMNID_BETA_SQUAREDCOS_CAP_V2;
  return 0;
}

inline const char* prediction_type_name(int32_t p) {
  switch (p) {
    case OMNID_PREDICT_EPSILON: return "epsilon";
    case OMNID_PREDICT_SAMPLE: return "sample";
    case OMNID_PREDICT_V: return "v_prediction";
    case OMNID_PREDICT_FLOW_VELOCITY: return "flow_velocity";
    case OMNID_PREDICT_CONSISTENCY: return "consistency";
    default: return "unknown";
  }
}

inline int32_t parse_prediction_type(const std::string& s) {
  if (s == "epsilon") return OMNID_PREDICT_EPSILON;
  if (s == "sample") return OMNID_PREDICT_SAMPLE;
  if (s == "v_prediction") return OMNID_PREDICT_V;
  if (s == "flow_velocity") return OMNID_PREDICT_FLOW_VELOCITY;
  if (s == "consistency") return OMNID_PREDICT_CONSISTENCY;
  return 0;
}

}  // namespace omnid::sdk
