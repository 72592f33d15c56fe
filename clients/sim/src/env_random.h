// Random draws and colour shifts shared by the environment's reset, variants and randomization
// (env.cc, env_variants.cc). Internal to omnid-sim.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

namespace omnid::sim::detail {

inline double Uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}

inline std::array<double, 4> YawQuat(double yaw) {
  return {std::cos(yaw / 2), 0, 0, std::sin(yaw / 2)};
}

inline std::array<double, 3> RandomUnit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  std::array<double, 3> v{n(rng), n(rng), n(rng)};
  const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 1e-12;
  for (double& c : v) c /= len;
  return v;
}

// Hue rotation and value scale of an RGB colour (HSV round trip).
inline void ShiftColour(float* rgb, double hue_shift_deg, double sat_scale, double val_scale) {
  const double r = rgb[0], g = rgb[1], b = rgb[2];
  const double mx = std::max({r, g, b}), mn = std::min({r, g, b}), c = mx - mn;
  double h = 0;
  if (c > 1e-9) {
    if (mx == r)
      h = std::fmod((g - b) / c + 6.0, 6.0);
    else if (mx == g)
      h = (b - r) / c + 2.0;
    else
      h = (r - g) / c + 4.0;
  }
  h = std::fmod(h * 60.0 + hue_shift_deg + 720.0, 360.0);
  const double s = std::clamp((mx > 0 ? c / mx : 0) * sat_scale, 0.0, 1.0);
  const double v = std::clamp(mx * val_scale, 0.0, 1.0);
  const double cc = v * s, hp = h / 60.0, xx = cc * (1 - std::fabs(std::fmod(hp, 2.0) - 1));
  double rr = 0, gg = 0, bb = 0;
  if (hp < 1) {
    rr = cc;
    gg = xx;
  } else if (hp < 2) {
    rr = xx;
    gg = cc;
  } else if (hp < 3) {
    gg = cc;
    bb = xx;
  } else if (hp < 4) {
    gg = xx;
    bb = cc;
  } else if (hp < 5) {
    rr = xx;
    bb = cc;
  } else {
    rr = cc;
    bb = xx;
  }
  const double m = v - cc;
  rgb[0] = static_cast<float>(rr + m);
  rgb[1] = static_cast<float>(gg + m);
  rgb[2] = static_cast<float>(bb + m);
}

// The dead-sensor variants: a camera whose depth sensor returns no valid pixel, or whose RGB sensor
// returns black (what a disconnected or covered camera sends).

}  // namespace omnid::sim::detail
