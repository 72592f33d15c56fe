#include "bf16_gemm.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define OMNID_BF16_KERNEL 1
#endif

namespace omnid::dp_native {
namespace {

constexpr int kRows = 32;  // output rows of a block: two AVX-512 registers of float32 lanes
constexpr int kCols = 8;   // columns a block's pass accumulates at once (16 accumulators)

uint32_t float_bits(float x) {
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  return u;
}

#ifdef OMNID_BF16_KERNEL
// The input columns as bf16 pairs: column j's pair p is (x[2p, j], x[2p + 1, j]), low half first,
// the last pair's high half zero when the input count is odd; columns padded with zeros to a
// multiple of kCols. AVX512_BF16 converts 32 at a time (nearest even, as bf16_bits); an even
// input count makes all the columns one run.
__attribute__((target("avx512f,avx512bw,avx512bf16"))) std::vector<uint16_t> pack_columns_avx512(
    const Eigen::MatrixXf& x, int64_t pairs, int64_t cols_padded) {
  std::vector<uint16_t> out(size_t(cols_padded * pairs * 2), 0u);
  const int64_t in = x.rows();
  const bool flat = in % 2 == 0;
  const int64_t runs = flat ? 1 : x.cols(), len = flat ? in * x.cols() : in;
  for (int64_t j = 0; j < runs; ++j) {
    const float* c = x.data() + j * in;
    uint16_t* d = out.data() + j * pairs * 2;
    int64_t i = 0;
    for (; i + 32 <= len; i += 32)
      _mm512_storeu_si512(
          d + i, (__m512i)_mm512_cvtne2ps_pbh(_mm512_loadu_ps(c + i + 16), _mm512_loadu_ps(c + i)));
    for (; i < len; ++i) d[i] = bf16_bits(c[i]);
  }
  return out;
}

// y[:, j0 + c] for c < kCols and the 32 rows of each block: VDPBF16PS accumulates, in each float32
// lane (an output row), the two products of a pair of inputs.
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void kernel(const uint16_t* packed,
                                                                   int64_t blocks, int64_t pairs,
                                                                   const uint16_t* xb,
                                                                   int64_t cols_padded, int64_t out,
                                                                   int64_t cols, float* y) {
  for (int64_t j0 = 0; j0 < cols_padded; j0 += kCols) {
    const uint16_t* xc = xb + j0 * pairs * 2;
    const int nc = int(std::min<int64_t>(kCols, cols - j0));
    for (int64_t b = 0; b < blocks; ++b) {
      __m512 acc0[kCols], acc1[kCols];
      for (int c = 0; c < kCols; ++c) acc0[c] = acc1[c] = _mm512_setzero_ps();
      const uint16_t* w = packed + b * pairs * 2 * kRows;
      for (int64_t p = 0; p < pairs; ++p, w += 2 * kRows) {
        const __m512bh w0 = (__m512bh)_mm512_loadu_si512(w);
        const __m512bh w1 = (__m512bh)_mm512_loadu_si512(w + kRows);
        for (int c = 0; c < kCols; ++c) {
          int32_t pair;  // the two bf16 of column j0 + c's pair p, low half first
          std::memcpy(&pair, xc + (c * pairs + p) * 2, sizeof pair);
          const __m512bh v = (__m512bh)_mm512_set1_epi32(pair);
          acc0[c] = _mm512_dpbf16_ps(acc0[c], w0, v);
          acc1[c] = _mm512_dpbf16_ps(acc1[c], w1, v);
        }
      }
      const int64_t r0 = b * kRows;
      const int64_t left = std::min<int64_t>(kRows, out - r0);
      const __mmask16 m0 = left >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << left) - 1u);
      const __mmask16 m1 = left <= 16   ? __mmask16(0)
                           : left >= 32 ? __mmask16(0xFFFF)
                                        : __mmask16((1u << (left - 16)) - 1u);
      for (int c = 0; c < nc; ++c) {
        float* dst = y + (j0 + c) * out + r0;
        _mm512_mask_storeu_ps(dst, m0, acc0[c]);
        if (m1) _mm512_mask_storeu_ps(dst + 16, m1, acc1[c]);
      }
    }
  }
}
#endif

}  // namespace

uint16_t bf16_bits(float x) {
  const uint32_t u = float_bits(x);
  if ((u & 0x7F800000u) == 0x7F800000u && (u & 0x007FFFFFu))
    return uint16_t((u >> 16) | 0x0040u);  // a quiet NaN
  return uint16_t((u + 0x7FFFu + ((u >> 16) & 1u)) >> 16);
}

float round_bf16(float x) {
  const uint32_t u = uint32_t(bf16_bits(x)) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

bool cpu_has_bf16() {
#ifdef OMNID_BF16_KERNEL
  static const bool has = __builtin_cpu_supports("avx512bf16");
  return has;
#else
  return false;
#endif
}

void Bf16Weights::pack(const Eigen::MatrixXf& w) {
  out_ = w.rows(), in_ = w.cols();
  pairs_ = (in_ + 1) / 2, blocks_ = (out_ + kRows - 1) / kRows;
  // The fallback's operand; a CPU that runs the kernel never reads it (the tests' emulated
  // product unpacks packed_ instead), so it is not kept there.
  rounded_ =
      cpu_has_bf16() ? Eigen::MatrixXf() : w.unaryExpr([](float v) { return round_bf16(v); });
  packed_.assign(size_t(blocks_ * pairs_ * 2 * kRows), 0u);
  for (int64_t o = 0; o < out_; ++o)
    for (int64_t k = 0; k < in_; ++k) packed_[index(o, k)] = bf16_bits(w(o, k));
}

size_t Bf16Weights::index(int64_t o, int64_t k) const {
  return size_t((((o / kRows) * pairs_ + k / 2) * kRows + o % kRows) * 2 + k % 2);
}

void Bf16Weights::multiply(const Eigen::MatrixXf& x, Eigen::MatrixXf* y, bool emulated) const {
  if (x.rows() != in_)
    throw std::invalid_argument("bf16 product: " + std::to_string(x.rows()) + " input rows for " +
                                std::to_string(in_) + " weight columns");
  y->resize(out_, x.cols());
#ifdef OMNID_BF16_KERNEL
  if (!emulated && cpu_has_bf16()) {
    const int64_t cols_padded = (x.cols() + kCols - 1) / kCols * kCols;
    const std::vector<uint16_t> xb = pack_columns_avx512(x, pairs_, cols_padded);
    kernel(packed_.data(), blocks_, pairs_, xb.data(), cols_padded, out_, x.cols(), y->data());
    return;
  }
#endif
  const auto xr = x.unaryExpr([](float v) { return round_bf16(v); });
  if (rounded_.size()) {
    y->noalias() = rounded_ * xr;
    return;
  }
  Eigen::MatrixXf w(out_, in_);  // packed_ back to float32: the same rounded values
  for (int64_t o = 0; o < out_; ++o)
    for (int64_t k = 0; k < in_; ++k) {
      const uint32_t u = uint32_t(packed_[index(o, k)]) << 16;
      std::memcpy(&w(o, k), &u, sizeof u);
    }
  y->noalias() = w * xr;
}

}  // namespace omnid::dp_native
