// The plugin is built for the compiler's baseline ISA (libomnid_dp_native.so, which the server
// loads) and, on x86-64, again for x86-64-v3 (AVX2 + FMA) and x86-64-v4 (AVX-512 F/BW/CD/DQ/VL)
// into dp_native/ beside it. The baseline library's entry hands out the table of the highest
// level the CPU runs and whose library loads; otherwise its own. OMNID_DP_NATIVE_ISA caps the
// level: baseline, x86-64-v3 or x86-64-v4.
#pragma once

#include "omnid_plugin.h"

namespace omnid::dp_native {

// Whether this CPU runs x86-64-v3 code (always false off x86-64). The parity tests ask it too.
inline bool cpu_has_v3() {
#if defined(__x86_64__) && (defined(__clang__) || defined(__GNUC__))
  // clang 14 knows no "x86-64-v3" string: the features that level adds over v2 that matter here.
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("avx");
#else
  return false;
#endif
}

// Whether this CPU runs x86-64-v4 code: v3 and the AVX-512 subsets that level requires.
inline bool cpu_has_v4() {
#if defined(__x86_64__) && (defined(__clang__) || defined(__GNUC__))
  __builtin_cpu_init();
  return cpu_has_v3() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512vl");
#else
  return false;
#endif
}

// Returns the table to expose: the best ISA library's or `baseline`. Decided once per load.
const omnid_plugin* choose_isa(const omnid_plugin* baseline);

}  // namespace omnid::dp_native
