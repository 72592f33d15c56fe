// The network's building blocks as Eigen matrix products. Activations are column-major
// [channels, positions] matrices: a column is one position (a time step of one batch row, or one
// pixel) and holds its channels contiguously, so a convolution is im2col + one GEMM.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "bf16_gemm.h"
#include "weight_loader.h"

namespace omnid::dp_native {

using Matrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic>;  // column-major
using Vector = Eigen::VectorXf;

// y = w x. Few columns (a batch of one at the U-Net's deepest level) go column by column as
// matrix-vector products, which skip the GEMM's packing of w.
void matmul(const Matrix& w, const Matrix& x, Matrix* y);
// y = w^T x, the same way (the backward passes' products).
void matmul_t(const Matrix& w, const Matrix& x, Matrix* y);
// y = w x, through wb's bf16 product where the layer packed one (precision: bf16), else matmul.
// Backward passes keep the float32 w.
void matmul(const Matrix& w, const Bf16Weights& wb, const Matrix& x, Matrix* y);

// y = x W^T + b on columns: Y = W X + b.
struct Linear {
  Matrix w;        // [out, in]
  Vector b;        // [out]; empty: no bias
  Bf16Weights wb;  // w packed for bf16 products (precision: bf16), else empty
  void load(const WeightLoader& wl, const std::string& name, int in, int out, bool bias = true);
  void apply(const Matrix& x, Matrix* y) const;
  // The input gradient for the output gradient gy (the backward pass of vjp): W^T gy.
  void backward(const Matrix& gy, Matrix* gx) const;
};

// GroupNorm (eps 1e-5, affine) over the channels of a group and `len` consecutive columns, for
// each of the x.cols() / len segments (batch rows or images) independently.
struct GroupNorm {
  Vector gamma, beta;
  int groups = 1;
  void load(const WeightLoader& wl, const std::string& name, int channels, int n_groups);
  void apply(Matrix* x, int len) const;
  // The input gradient, given the input x the forward normalized and the output gradient g
  // (in place: g becomes the input gradient).
  void backward(const Matrix& x, int len, Matrix* g) const;
};

// LayerNorm over the channels of each column (eps 1e-5, affine).
struct LayerNorm {
  Vector gamma, beta;
  void load(const WeightLoader& wl, const std::string& name, int channels);
  void apply(Matrix* x) const;
};

// Conv1d on segments of `len` columns (one per batch row), zero padding.
struct Conv1d {
  Matrix w;  // [out, k * in], column j * in + c holds weight[:, c, j]
  Vector b;
  Bf16Weights wb;
  int in = 0, out = 0, k = 1, stride = 1, pad = 0;
  void load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch, int kernel,
            int stride_, int padding);
  int out_len(int len) const { return (len + 2 * pad - k) / stride + 1; }
  void apply(const Matrix& x, int len, Matrix* y, Matrix* cols) const;
  double flops(int len) const { return 2.0 * out * in * k * out_len(len); }
  // The input gradient [in, nb * len] from the output gradient [out, nb * out_len(len)].
  void backward(const Matrix& gy, int len, Matrix* gx, Matrix* cols) const;
};

// ConvTranspose1d (weight [in, out, k]) as one GEMM to k partial outputs and a scatter-add.
struct ConvTranspose1d {
  Matrix w;  // [k * out, in], row j * out + o holds weight[:, o, j]
  Vector b;
  Bf16Weights wb;
  int in = 0, out = 0, k = 1, stride = 1, pad = 0;
  void load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch, int kernel,
            int stride_, int padding);
  int out_len(int len) const { return (len - 1) * stride - 2 * pad + k; }
  void apply(const Matrix& x, int len, Matrix* y, Matrix* z) const;
  // The input gradient [in, nb * len] from the output gradient [out, nb * out_len(len)].
  void backward(const Matrix& gy, int len, Matrix* gx, Matrix* z) const;
};

// Conv2d without bias on one image [in, height * width] (pixels row-major), zero padding.
struct Conv2d {
  Matrix w;  // [out, k * k * in], column (kh * k + kw) * in + c holds weight[:, c, kh, kw]
  Bf16Weights wb;
  int in = 0, out = 0, k = 1, stride = 1, pad = 0;
  void load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch, int kernel,
            int stride_, int padding);
  int out_size(int n) const { return (n + 2 * pad - k) / stride + 1; }
  void apply(const Matrix& x, int h, int w_, Matrix* y, Matrix* cols) const;
};

// Mish(x) = x tanh(softplus(x)), with PyTorch's softplus threshold (x > 20: softplus = x).
// SinusoidalPosEmb of t in float32 as PyTorch computes it: a [dim, 1] column of
// [sin(t f_k), cos(t f_k)], f_k = exp(-k ln(10000) / (dim/2 - 1)).
Matrix SinusoidalEmbedding(float t, int dim);

void mish_inplace(float* x, Eigen::Index n);
inline void mish_inplace(Matrix* x) {
  mish_inplace(x->data(), x->size());
}
void relu_inplace(Matrix* x);
// g *= Mish'(x) elementwise: tanh(sp) + x sigmoid(x) (1 - tanh(sp)^2), sp = softplus(x), as
// PyTorch's mish backward.
void mish_backward(const Matrix& x, Matrix* g);

}  // namespace omnid::dp_native
