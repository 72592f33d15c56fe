#include "layers.h"

#include <cmath>
#include <cstring>
#include <stdexcept>

namespace omnid::dp_native {
namespace {

constexpr float kNormEps = 1e-5f;

// Up to this many columns, matrix-vector products per column beat Eigen's GEMM, whose packing of
// the weights dominates at a batch of one or two (measured: 0.42 -> 0.30 ms per step at batch 1).
constexpr Eigen::Index kGemvCols = 32;

Vector to_vector(const std::vector<float>& v) {
  return Eigen::Map<const Vector>(v.data(), Eigen::Index(v.size()));
}

}  // namespace

void matmul(const Matrix& w, const Matrix& x, Matrix* y) {
  if (x.cols() > kGemvCols) {
    y->noalias() = w * x;
    return;
  }
  y->resize(w.rows(), x.cols());
  for (Eigen::Index j = 0; j < x.cols(); ++j) y->col(j).noalias() = w * x.col(j);
}

void matmul_t(const Matrix& w, const Matrix& x, Matrix* y) {
  if (x.cols() > kGemvCols) {
    y->noalias() = w.transpose() * x;
    return;
  }
  y->resize(w.cols(), x.cols());
  for (Eigen::Index j = 0; j < x.cols(); ++j) y->col(j).noalias() = w.transpose() * x.col(j);
}

void matmul(const Matrix& w, const Bf16Weights& wb, const Matrix& x, Matrix* y) {
  if (wb.empty())
    matmul(w, x, y);
  else
    wb.multiply(x, y);
}

void Linear::load(const WeightLoader& wl, const std::string& name, int in, int out, bool bias) {
  const auto w_ = wl.get(name + ".weight", {out, in});
  // Row-major [out, in] is column-major [in, out]; transpose once at load.
  w = Eigen::Map<const Matrix>(w_.data(), in, out).transpose();
  if (bias) b = to_vector(wl.get(name + ".bias", {out}));
  if (wl.bf16()) wb.pack(w);
}

void Linear::apply(const Matrix& x, Matrix* y) const {
  matmul(w, wb, x, y);
  if (b.size()) y->colwise() += b;
}

void Linear::backward(const Matrix& gy, Matrix* gx) const {
  matmul_t(w, gy, gx);
}

void GroupNorm::load(const WeightLoader& wl, const std::string& name, int channels, int n_groups) {
  if (n_groups <= 0 || channels % n_groups != 0)
    throw std::runtime_error(name + ": " + std::to_string(channels) +
                             " channels do not split into " + std::to_string(n_groups) + " groups");
  gamma = to_vector(wl.get(name + ".weight", {channels}));
  beta = to_vector(wl.get(name + ".bias", {channels}));
  groups = n_groups;
}

void GroupNorm::apply(Matrix* x, int len) const {
  const Eigen::Index c = x->rows(), cs = c / groups, segments = x->cols() / len;
  Eigen::ArrayXf scale(c), shift(c);
  for (Eigen::Index s = 0; s < segments; ++s) {
    auto seg = x->middleCols(s * len, len);
    for (int g = 0; g < groups; ++g) {
      const auto sub = seg.middleRows(g * cs, cs).array();
      const float n = float(cs * len);
      const float mean = sub.sum() / n;
      const float var = (sub - mean).square().sum() / n;
      const float inv = 1.0f / std::sqrt(var + kNormEps);
      scale.segment(g * cs, cs) = gamma.segment(g * cs, cs).array() * inv;
      shift.segment(g * cs, cs) =
          beta.segment(g * cs, cs).array() - mean * scale.segment(g * cs, cs);
    }
    seg.array() = (seg.array().colwise() * scale).colwise() + shift;
  }
}

void GroupNorm::backward(const Matrix& x, int len, Matrix* g) const {
  const Eigen::Index c = x.rows(), cs = c / groups, segments = x.cols() / len;
  for (Eigen::Index s = 0; s < segments; ++s) {
    for (int gi = 0; gi < groups; ++gi) {
      const auto sub = x.block(gi * cs, s * len, cs, len).array();
      auto gs = g->block(gi * cs, s * len, cs, len).array();
      const float n = float(cs * len);
      const float mean = sub.sum() / n;
      const float inv = 1.0f / std::sqrt((sub - mean).square().sum() / n + kNormEps);
      const Eigen::ArrayXXf xhat = (sub - mean) * inv;
      const Eigen::ArrayXXf dxhat = gs.colwise() * gamma.segment(gi * cs, cs).array();
      const float m1 = dxhat.sum() / n, m2 = (dxhat * xhat).sum() / n;
      gs = inv * (dxhat - m1 - xhat * m2);
    }
  }
}

void LayerNorm::load(const WeightLoader& wl, const std::string& name, int channels) {
  gamma = to_vector(wl.get(name + ".weight", {channels}));
  beta = to_vector(wl.get(name + ".bias", {channels}));
}

void LayerNorm::apply(Matrix* x) const {
  const float n = float(x->rows());
  for (Eigen::Index j = 0; j < x->cols(); ++j) {
    auto col = x->col(j).array();
    const float mean = col.sum() / n;
    col -= mean;
    const float inv = 1.0f / std::sqrt(col.square().sum() / n + kNormEps);
    col = col * (gamma.array() * inv) + beta.array();
  }
}

void Conv1d::load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch,
                  int kernel, int stride_, int padding) {
  in = in_ch, out = out_ch, k = kernel, stride = stride_, pad = padding;
  const auto w_ = wl.get(name + ".weight", {out, in, k});
  w.resize(out, k * in);
  for (int o = 0; o < out; ++o)
    for (int c = 0; c < in; ++c)
      for (int j = 0; j < k; ++j) w(o, j * in + c) = w_[size_t((o * in + c) * k + j)];
  b = to_vector(wl.get(name + ".bias", {out}));
  if (wl.bf16()) wb.pack(w);
}

void Conv1d::apply(const Matrix& x, int len, Matrix* y, Matrix* cols) const {
  const Eigen::Index nb = x.cols() / len;
  const int lo = out_len(len);
  if (k == 1 && stride == 1 && pad == 0) {
    matmul(w, wb, x, y);
  } else {
    cols->resize(Eigen::Index(k) * in, nb * lo);
    for (Eigen::Index r = 0; r < nb; ++r) {
      for (int o = 0; o < lo; ++o) {
        float* dst = cols->data() + (r * lo + o) * k * in;
        for (int j = 0; j < k; ++j, dst += in) {
          const int li = o * stride + j - pad;
          if (li < 0 || li >= len)
            std::memset(dst, 0, sizeof(float) * size_t(in));
          else
            std::memcpy(dst, x.data() + (r * len + li) * in, sizeof(float) * size_t(in));
        }
      }
    }
    matmul(w, wb, *cols, y);
  }
  y->colwise() += b;
}

void Conv1d::backward(const Matrix& gy, int len, Matrix* gx, Matrix* cols) const {
  const int lo = out_len(len);
  const Eigen::Index nb = gy.cols() / lo;
  if (k == 1 && stride == 1 && pad == 0) {
    matmul_t(w, gy, gx);
    return;
  }
  matmul_t(w, gy, cols);  // [k * in, nb * lo]
  gx->setZero(in, nb * len);
  for (Eigen::Index r = 0; r < nb; ++r)
    for (int o = 0; o < lo; ++o)
      for (int j = 0; j < k; ++j) {
        const int li = o * stride + j - pad;
        if (li < 0 || li >= len) continue;
        gx->col(r * len + li) += cols->col(r * lo + o).segment(Eigen::Index(j) * in, in);
      }
}

void ConvTranspose1d::load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch,
                           int kernel, int stride_, int padding) {
  in = in_ch, out = out_ch, k = kernel, stride = stride_, pad = padding;
  const auto w_ = wl.get(name + ".weight", {in, out, k});
  w.resize(Eigen::Index(k) * out, in);
  for (int c = 0; c < in; ++c)
    for (int o = 0; o < out; ++o)
      for (int j = 0; j < k; ++j) w(j * out + o, c) = w_[size_t((c * out + o) * k + j)];
  b = to_vector(wl.get(name + ".bias", {out}));
  if (wl.bf16()) wb.pack(w);
}

void ConvTranspose1d::apply(const Matrix& x, int len, Matrix* y, Matrix* z) const {
  const Eigen::Index nb = x.cols() / len;
  const int lo = out_len(len);
  matmul(w, wb, x, z);
  y->resize(out, nb * lo);
  y->colwise() = b;
  for (Eigen::Index r = 0; r < nb; ++r)
    for (int i = 0; i < len; ++i)
      for (int j = 0; j < k; ++j) {
        const int o = i * stride + j - pad;
        if (o < 0 || o >= lo) continue;
        y->col(r * lo + o) += z->col(r * len + i).segment(Eigen::Index(j) * out, out);
      }
}

void ConvTranspose1d::backward(const Matrix& gy, int len, Matrix* gx, Matrix* z) const {
  const int lo = out_len(len);
  const Eigen::Index nb = gy.cols() / lo;
  z->setZero(Eigen::Index(k) * out, nb * len);
  for (Eigen::Index r = 0; r < nb; ++r)
    for (int i = 0; i < len; ++i)
      for (int j = 0; j < k; ++j) {
        const int o = i * stride + j - pad;
        if (o < 0 || o >= lo) continue;
        z->col(r * len + i).segment(Eigen::Index(j) * out, out) = gy.col(r * lo + o);
      }
  matmul_t(w, *z, gx);
}

void Conv2d::load(const WeightLoader& wl, const std::string& name, int in_ch, int out_ch,
                  int kernel, int stride_, int padding) {
  in = in_ch, out = out_ch, k = kernel, stride = stride_, pad = padding;
  const auto w_ = wl.get(name + ".weight", {out, in, k, k});
  w.resize(out, Eigen::Index(k) * k * in);
  for (int o = 0; o < out; ++o)
    for (int c = 0; c < in; ++c)
      for (int kh = 0; kh < k; ++kh)
        for (int kw = 0; kw < k; ++kw)
          w(o, (kh * k + kw) * in + c) = w_[size_t(((o * in + c) * k + kh) * k + kw)];
  if (wl.bf16()) wb.pack(w);
}

void Conv2d::apply(const Matrix& x, int h, int w_, Matrix* y, Matrix* cols) const {
  const int ho = out_size(h), wo = out_size(w_);
  if (k == 1 && pad == 0) {
    if (stride == 1) {
      matmul(w, wb, x, y);
      return;
    }
    cols->resize(in, Eigen::Index(ho) * wo);
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox)
        cols->col(oy * wo + ox) = x.col((oy * stride) * w_ + ox * stride);
    matmul(w, wb, *cols, y);
    return;
  }
  cols->resize(Eigen::Index(k) * k * in, Eigen::Index(ho) * wo);
  const size_t run = sizeof(float) * size_t(k) * size_t(in);
  for (int oy = 0; oy < ho; ++oy)
    for (int ox = 0; ox < wo; ++ox) {
      float* dst = cols->data() + Eigen::Index(oy * wo + ox) * k * k * in;
      const int ix0 = ox * stride - pad;
      for (int kh = 0; kh < k; ++kh) {
        const int iy = oy * stride + kh - pad;
        if (iy >= 0 && iy < h && ix0 >= 0 && ix0 + k <= w_) {  // the k taps of this row, at once
          std::memcpy(dst, x.data() + Eigen::Index(iy * w_ + ix0) * in, run);
          dst += k * in;
          continue;
        }
        for (int kw = 0; kw < k; ++kw, dst += in) {
          const int ix = ox * stride + kw - pad;
          if (iy < 0 || iy >= h || ix < 0 || ix >= w_)
            std::memset(dst, 0, sizeof(float) * size_t(in));
          else
            std::memcpy(dst, x.data() + Eigen::Index(iy * w_ + ix) * in,
                        sizeof(float) * size_t(in));
        }
      }
    }
  matmul(w, wb, *cols, y);
}

void mish_inplace(float* x, Eigen::Index n) {
  Eigen::Map<Eigen::ArrayXf> a(x, n);
  const Eigen::ArrayXf e = a.min(20.0f).exp();
  const Eigen::ArrayXf m = e * (e + 2.0f);  // tanh(log1p(e)) = m / (m + 2)
  a = (a > 20.0f).select(a, a * m / (m + 2.0f));
}

void mish_backward(const Matrix& x, Matrix* g) {
  const auto a = x.array();
  const Eigen::ArrayXXf sp = (a > 20.0f).select(a, a.min(20.0f).exp().log1p());
  const Eigen::ArrayXXf tsp = sp.tanh();
  const Eigen::ArrayXXf sig = 1.0f / (1.0f + (-a).exp());
  g->array() *= tsp + a * sig * (1.0f - tsp * tsp);
}

void relu_inplace(Matrix* x) {
  *x = x->cwiseMax(0.0f);
}

Matrix SinusoidalEmbedding(float t, int dim) {
  const int half = dim / 2;
  const float c = float(-(std::log(10000.0) / double(half - 1)));
  Matrix e(dim, 1);
  for (int k = 0; k < half; ++k) {
    const float arg = t * std::exp(float(k) * c);
    e(k, 0) = std::sin(arg);
    e(half + k, 0) = std::cos(arg);
  }
  return e;
}

}  // namespace omnid::dp_native
