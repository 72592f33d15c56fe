// The plugin is built twice: for the compiler's baseline ISA (libomnid_dp_native.so, which
// the server loads) and for x86-64-v3 (AVX2 + FMA, dp_native/libomnid_dp_native_x86_64_v3.so
// beside it). The baseline library's entry hands out the v3 library's table when the CPU has
// x86-64-v3 and that library loads; otherwise its own. OMNID_DP_NATIVE_ISA=baseline forces its own.
#pragma once

#include "omnid_plugin.h"

namespace omnid::dp_native {

// Whether this CPU runs x86-64-v3 code (always false off x86-64). The parity tests ask it too.
inline bool cpu_has_v3() {
#if defined(__x86_64__) && defined(__clang__)
  // clang 14 knows no "x86-64-v3" string: the features that level adds over v2 that matter here.
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("avx");
#elif defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("x86-64-v3");
#else
  return false;
#endif
}

// Returns the table to expose: the v3 library's or `baseline`. Decided once per load.
const omnid_plugin* choose_isa(const omnid_plugin* baseline);

}  // namespace omnid::dp_native
