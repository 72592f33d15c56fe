#include "dit.h"

#include <cmath>
#include <stdexcept>
#include <unsupported/Eigen/SpecialFunctions>

namespace omnid::dp_native {
namespace {

constexpr float kLnEps = 1e-6f;

// LayerNorm without affine terms over the channels of each column.
void layer_norm(const Matrix& x, Matrix* y) {
  *y = x;
  const float n = float(x.rows());
  for (Eigen::Index j = 0; j < y->cols(); ++j) {
    auto col = y->col(j).array();
    col -= col.sum() / n;
    col *= 1.0f / std::sqrt(col.square().sum() / n + kLnEps);
  }
}

// Column r * len + i of x gets x (1 + scale_r) + shift_r, scale and shift rows of `mod`.
void modulate(Matrix* x, const Matrix& mod, Eigen::Index shift_row, Eigen::Index scale_row,
              Eigen::Index emb, int64_t len) {
  for (Eigen::Index r = 0; r < mod.cols(); ++r) {
    const auto scale = (1.0f + mod.col(r).segment(scale_row, emb).array()).eval();
    const auto shift = mod.col(r).segment(shift_row, emb).array();
    auto seg = x->middleCols(r * len, len).array();
    seg = (seg.colwise() * scale).colwise() + shift;
  }
}

// x += gate_r * y on row r's columns.
void add_gated(Matrix* x, const Matrix& y, const Matrix& mod, Eigen::Index gate_row,
               Eigen::Index emb, int64_t len) {
  for (Eigen::Index r = 0; r < mod.cols(); ++r) {
    const auto gate = mod.col(r).segment(gate_row, emb).array();
    x->middleCols(r * len, len).array() += y.middleCols(r * len, len).array().colwise() * gate;
  }
}

void silu_inplace(Matrix* x) {
  x->array() = x->array() / (1.0f + (-x->array()).exp());
}

// The input gradient of layer_norm: g = inv (g - mean(g) - y mean(g y)) per column, y the
// normalized x.
void layer_norm_backward(const Matrix& x, Matrix* g) {
  Matrix y;
  layer_norm(x, &y);
  const float n = float(x.rows());
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    auto col = x.col(j).array();
    const float mean = col.sum() / n;
    const float inv = 1.0f / std::sqrt((col - mean).square().sum() / n + kLnEps);
    auto gj = g->col(j).array();
    const float m1 = gj.sum() / n, m2 = (gj * y.col(j).array()).sum() / n;
    gj = inv * (gj - m1 - y.col(j).array() * m2);
  }
}

// g *= (1 + scale_r) on row r's columns: modulate's gradient (the shift carries none).
void modulate_backward(Matrix* g, const Matrix& mod, Eigen::Index scale_row, Eigen::Index emb,
                       int64_t len) {
  for (Eigen::Index r = 0; r < mod.cols(); ++r)
    g->middleCols(r * len, len).array().colwise() *=
        (1.0f + mod.col(r).segment(scale_row, emb).array()).eval();
}

// gate_r * g on row r's columns: add_gated's gradient for the added branch.
Matrix gated(const Matrix& g, const Matrix& mod, Eigen::Index gate_row, Eigen::Index emb,
             int64_t len) {
  Matrix out = g;
  for (Eigen::Index r = 0; r < mod.cols(); ++r)
    out.middleCols(r * len, len).array().colwise() *= mod.col(r).segment(gate_row, emb).array();
  return out;
}

// The erf GELU (torch's default) through Eigen's vectorized erf, a rational approximation within
// a few ulp of std::erf in float. The scalar std::erf was a tenth of a transformer expert's step
// (perf, lift_rgb_dit_cm at batch 16): one call per hidden unit of every token and layer.
constexpr float kInvSqrt2 = float(0.70710678118654752440);

// g *= GELU'(x) = Phi(x) + x phi(x).
void gelu_backward(const Matrix& x, Matrix* g) {
  const float inv_sqrt2pi = float(1.0 / std::sqrt(2 * M_PI));
  const auto v = x.array();
  g->array() *=
      0.5f * (1.0f + (v * kInvSqrt2).erf()) + v * inv_sqrt2pi * (-0.5f * v.square()).exp();
}

void gelu_inplace(Matrix* x) {
  auto v = x->array();
  v = 0.5f * v * (1.0f + (v * kInvSqrt2).erf());
}

}  // namespace

DiT1D::DiT1D(const ExpertConfig& cfg, const WeightLoader& wl, int obs_dim)
    : action_dim_(cfg.action_dim),
      horizon_(cfg.horizon),
      obs_dim_(obs_dim),
      emb_(cfg.transformer.n_emb),
      heads_(cfg.transformer.n_head) {
  const int e = emb_, hidden = cfg.transformer.mlp_ratio * emb_;
  input_emb_.load(wl, "input_emb", action_dim_, e);
  const auto pos = wl.get("pos_emb", {1, horizon_, e});
  pos_emb_ = Eigen::Map<const Matrix>(pos.data(), e, horizon_);
  time1_.load(wl, "time_mlp.0", e, e);
  time2_.load(wl, "time_mlp.2", e, e);
  cond_emb_.load(wl, "cond_emb", obs_dim_, e);
  for (int i = 0; i < cfg.transformer.n_layer; ++i) {
    const std::string p = "blocks." + std::to_string(i);
    Block b;
    b.qkv.load(wl, p + ".qkv", e, 3 * e);
    b.proj.load(wl, p + ".proj", e, e);
    b.fc1.load(wl, p + ".fc1", e, hidden);
    b.fc2.load(wl, p + ".fc2", hidden, e);
    b.ada.load(wl, p + ".ada", e, 6 * e);
    blocks_.push_back(std::move(b));
  }
  final_ada_.load(wl, "final_ada", e, 2 * e);
  head_.load(wl, "head", e, action_dim_);
  time_table_.resize(e, cfg.schedule.num_train_timesteps);
  for (int t = 0; t < cfg.schedule.num_train_timesteps; ++t)
    time_table_.col(t) = time_embedding(float(t));
}

Vector DiT1D::time_embedding(float t) const {
  Matrix h, out;
  time1_.apply(SinusoidalEmbedding(t, emb_), &h);
  silu_inplace(&h);
  time2_.apply(h, &out);
  return out.col(0);
}

void DiT1D::film_from_obs(const Matrix& obs, Matrix* film) const {
  cond_emb_.apply(obs, film);
}

void DiT1D::attention(const Block& b, const Matrix& h, int64_t n, Matrix* y,
                      BlockTape* tape) const {
  Matrix qkv;
  b.qkv.apply(h, &qkv);
  const int d = emb_ / heads_;
  const float inv = 1.0f / std::sqrt(float(d));
  Matrix att(emb_, h.cols()), s;
  for (int64_t r = 0; r < n; ++r)
    for (int k = 0; k < heads_; ++k) {
      const auto q = qkv.block(k * d, r * horizon_, d, horizon_);
      const auto key = qkv.block(emb_ + k * d, r * horizon_, d, horizon_);
      const auto v = qkv.block(2 * emb_ + k * d, r * horizon_, d, horizon_);
      s.noalias() = (key.transpose() * q) * inv;  // [keys, queries]
      for (Eigen::Index j = 0; j < s.cols(); ++j) {
        auto col = s.col(j).array();
        col = (col - col.maxCoeff()).exp();
        col /= col.sum();
      }
      att.block(k * d, r * horizon_, d, horizon_).noalias() = v * s;
      if (tape) tape->probs.push_back(s);
    }
  b.proj.apply(att, y);
  if (tape) {
    tape->qkv = std::move(qkv);
    tape->att = std::move(att);
  }
}

void DiT1D::attention_backward(const Block& b, const BlockTape& tape, int64_t n, const Matrix& gy,
                               Matrix* gh) const {
  Matrix gatt;
  b.proj.backward(gy, &gatt);
  const int d = emb_ / heads_;
  const float inv = 1.0f / std::sqrt(float(d));
  Matrix gqkv(3 * emb_, gy.cols());
  for (int64_t r = 0; r < n; ++r)
    for (int k = 0; k < heads_; ++k) {
      const Matrix& p = tape.probs[size_t(r * heads_ + k)];  // [keys, queries]
      const auto q = tape.qkv.block(k * d, r * horizon_, d, horizon_);
      const auto key = tape.qkv.block(emb_ + k * d, r * horizon_, d, horizon_);
      const auto v = tape.qkv.block(2 * emb_ + k * d, r * horizon_, d, horizon_);
      const auto go = gatt.block(k * d, r * horizon_, d, horizon_);
      gqkv.block(2 * emb_ + k * d, r * horizon_, d, horizon_).noalias() = go * p.transpose();
      Matrix gp = v.transpose() * go;                 // [keys, queries]
      for (Eigen::Index j = 0; j < gp.cols(); ++j) {  // softmax over each query's keys
        const float dot = p.col(j).dot(gp.col(j));
        gp.col(j) = (p.col(j).array() * (gp.col(j).array() - dot)).matrix();
      }
      gqkv.block(k * d, r * horizon_, d, horizon_).noalias() = (key * gp) * inv;
      gqkv.block(emb_ + k * d, r * horizon_, d, horizon_).noalias() = (q * gp.transpose()) * inv;
    }
  b.qkv.backward(gqkv, gh);
}

Matrix DiT1D::silu_condition(int64_t n, const float* t, const float* cond,
                             int64_t cond_stride) const {
  Matrix c(emb_, n);
  const Eigen::Index steps = time_table_.cols();
  for (int64_t r = 0; r < n; ++r) {
    const Eigen::Map<const Vector> obs(cond + r * cond_stride + obs_dim_, emb_);
    // Integer train timesteps come from the table; other noise inputs are embedded now.
    const bool tabulated = t[r] >= 0 && t[r] < float(steps) && t[r] == std::floor(t[r]);
    c.col(r) =
        obs + (tabulated ? Vector(time_table_.col(Eigen::Index(t[r]))) : time_embedding(t[r]));
  }
  silu_inplace(&c);  // every modulation reads SiLU(c)
  return c;
}

void DiT1D::run(int64_t n, const Matrix& c, const Matrix& xin, Matrix* y,
                std::vector<BlockTape>* tapes, Matrix* x_final) const {
  Matrix x, h, a, m, mod;
  input_emb_.apply(xin, &x);
  for (int64_t r = 0; r < n; ++r) x.middleCols(r * horizon_, horizon_) += pos_emb_;
  const Eigen::Index e = emb_;
  for (const Block& b : blocks_) {
    BlockTape* tape = tapes ? &tapes->emplace_back() : nullptr;
    b.ada.apply(c, &mod);  // shift1, scale1, gate1, shift2, scale2, gate2
    if (tape) tape->x = x;
    layer_norm(x, &h);
    modulate(&h, mod, 0, e, e, horizon_);
    attention(b, h, n, &a, tape);
    add_gated(&x, a, mod, 2 * e, e, horizon_);
    if (tape) tape->x_mid = x;
    layer_norm(x, &h);
    modulate(&h, mod, 3 * e, 4 * e, e, horizon_);
    b.fc1.apply(h, &m);
    if (tape) tape->m_pre = m;
    gelu_inplace(&m);
    b.fc2.apply(m, &a);
    add_gated(&x, a, mod, 5 * e, e, horizon_);
    if (tape) tape->mod = mod;
  }
  final_ada_.apply(c, &mod);  // shift, scale
  if (x_final) *x_final = x;
  layer_norm(x, &h);
  modulate(&h, mod, 0, e, e, horizon_);
  head_.apply(h, y);
}

void DiT1D::forward(int64_t n, const float* x_t, const float* t, const float* cond,
                    int64_t cond_stride, float* out) const {
  // [n, horizon, action_dim] row-major is [action_dim, n * horizon] column-major.
  Matrix y;
  run(n, silu_condition(n, t, cond, cond_stride),
      Eigen::Map<const Matrix>(x_t, action_dim_, n * horizon_), &y, nullptr, nullptr);
  Eigen::Map<Matrix>(out, action_dim_, n * horizon_) = y;
}

void DiT1D::vjp(int64_t n, const float* x_t, const float* t, const float* cond, int64_t cond_stride,
                const float* cotangent, float* grad) const {
  const Matrix c = silu_condition(n, t, cond, cond_stride);
  std::vector<BlockTape> tapes;
  Matrix y, x_final, mod, g, gh, gm;
  run(n, c, Eigen::Map<const Matrix>(x_t, action_dim_, n * horizon_), &y, &tapes, &x_final);
  const Eigen::Index e = emb_;
  final_ada_.apply(c, &mod);
  head_.backward(Eigen::Map<const Matrix>(cotangent, action_dim_, n * horizon_), &gh);
  modulate_backward(&gh, mod, e, e, horizon_);
  layer_norm_backward(x_final, &gh);
  g = gh;  // the residual stream's gradient
  for (size_t i = blocks_.size(); i-- > 0;) {
    const Block& b = blocks_[i];
    const BlockTape& tp = tapes[i];
    // x_out = x_mid + gate2 fc2(GELU(fc1(mod2(LN(x_mid))))).
    b.fc2.backward(gated(g, tp.mod, 5 * e, e, horizon_), &gm);
    gelu_backward(tp.m_pre, &gm);
    b.fc1.backward(gm, &gh);
    modulate_backward(&gh, tp.mod, 4 * e, e, horizon_);
    layer_norm_backward(tp.x_mid, &gh);
    g += gh;
    // x_mid = x + gate1 attention(mod1(LN(x))).
    attention_backward(b, tp, n, gated(g, tp.mod, 2 * e, e, horizon_), &gh);
    modulate_backward(&gh, tp.mod, e, e, horizon_);
    layer_norm_backward(tp.x, &gh);
    g += gh;
  }
  Matrix gx;
  input_emb_.backward(g, &gx);
  Eigen::Map<Matrix>(grad, action_dim_, n * horizon_) = gx;
}

}  // namespace omnid::dp_native
