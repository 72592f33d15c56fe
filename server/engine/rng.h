// Rng: the per-request random stream. Seeded from the request's seed only, so a request draws the
// same numbers whatever else shares its batch. Normals come from our own Box-Muller so results do
// not depend on the standard library's distribution implementation.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>

namespace omnid {

class Rng {
 public:
  explicit Rng(uint64_t seed) : gen_(seed) {}

  double Uniform() {  // in (0, 1)
    return (double(gen_() >> 11) + 0.5) * (1.0 / 9007199254740992.0);
  }
  float Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = Uniform(), u2 = Uniform();
    const double r = std::sqrt(-2.0 * std::log(u1)), a = 2.0 * std::numbers::pi * u2;
    spare_ = float(r * std::sin(a));
    has_spare_ = true;
    return float(r * std::cos(a));
  }
  void FillNormal(float* out, size_t n) {
    for (size_t i = 0; i < n; ++i) out[i] = Normal();
  }
  uint64_t Next() { return gen_(); }

 private:
  std::mt19937_64 gen_;
  bool has_spare_ = false;
  float spare_ = 0.0f;
};

}  // namespace omnid
