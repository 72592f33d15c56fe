// Independent random streams derived from one episode seed, so that (for example) the object
// layout of a seed is the same in every variant.
#pragma once

#include <cstdint>

namespace omnid::sim {

enum class SeedStream : std::uint64_t {
  kLayout = 1,
  kVariant = 2,
  kSensorNoise = 3,
  kExpert = 4,
  kMaskNoise = 5,
  kAppearance = 6
};

/// splitmix64 of (seed, stream): well-mixed, platform independent.
inline std::uint64_t SeedFor(std::uint64_t seed, SeedStream stream) {
  std::uint64_t z =
      seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(stream) * 0xD1B54A32D192ED03ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

}  // namespace omnid::sim
