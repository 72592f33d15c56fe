// BF16 weights for dp_native's matrix products (expert.yaml `precision: bf16`): a layer's weight
// matrix is rounded to bfloat16 once at load and each product rounds its input to bfloat16 too;
// products are summed in float32. On a CPU with AVX512_BF16 the product is one VDPBF16PS kernel
// (two bf16 products per float32 lane and instruction, twice an FMA's); elsewhere the same
// rounded operands are multiplied in float32 by Eigen, which gives the same numbers up to the
// order of the sums.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace omnid::dp_native {

// x rounded to the nearest bfloat16 (ties to even), as a float; NaN stays NaN.
float round_bf16(float x);
// The bfloat16 bits of round_bf16(x).
uint16_t bf16_bits(float x);
// Whether this CPU runs the AVX512_BF16 kernel.
bool cpu_has_bf16();

class Bf16Weights {
 public:
  // Packs w [out, in] (the layer's float32 weights) for the kernel, or keeps it rounded for the
  // fallback where the CPU lacks AVX512_BF16.
  void pack(const Eigen::MatrixXf& w);
  bool empty() const { return out_ == 0; }
  // y [out, cols] = bf16(w) bf16(x), summed in float32. `emulated` takes the fallback on any CPU
  // (the tests' reference for the kernel).
  void multiply(const Eigen::MatrixXf& x, Eigen::MatrixXf* y, bool emulated = false) const;

 private:
  size_t index(int64_t o, int64_t k) const;  // w(o, k)'s place in packed_
  int64_t out_ = 0, in_ = 0, pairs_ = 0, blocks_ = 0;
  // [blocks_ of 32 output rows][pairs_ of inputs][32 rows][2]: the operand VDPBF16PS reads, a
  // 16-row half of a block per register.
  std::vector<uint16_t> packed_;
  Eigen::MatrixXf rounded_;  // w rounded to bf16, for the fallback (empty where the kernel runs)
};

}  // namespace omnid::dp_native
