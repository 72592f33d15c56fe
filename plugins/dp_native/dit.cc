#include "dit.h"

#include <cmath>
#include <stdexcept>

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

void gelu_inplace(Matrix* x) {  // exact (erf) GELU, torch's default
  const float inv_sqrt2 = float(1.0 / std::sqrt(2.0));
  float* v = x->data();
  for (Eigen::Index i = 0; i < x->size(); ++i)
    v[i] = 0.5f * v[i] * (1.0f + std::erf(v[i] * inv_sqrt2));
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

void DiT1D::attention(const Block& b, const Matrix& h, int64_t n, Matrix* y) const {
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
    }
  b.proj.apply(att, y);
}

void DiT1D::forward(int64_t n, const float* x_t, const float* t, const float* cond,
                    int64_t cond_stride, float* out) const {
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
  // [n, horizon, action_dim] row-major is [action_dim, n * horizon] column-major.
  const Matrix xin = Eigen::Map<const Matrix>(x_t, action_dim_, n * horizon_);
  Matrix x, h, a, m, mod;
  input_emb_.apply(xin, &x);
  for (int64_t r = 0; r < n; ++r) x.middleCols(r * horizon_, horizon_) += pos_emb_;
  const Eigen::Index e = emb_;
  for (const Block& b : blocks_) {
    b.ada.apply(c, &mod);  // shift1, scale1, gate1, shift2, scale2, gate2
    layer_norm(x, &h);
    modulate(&h, mod, 0, e, e, horizon_);
    attention(b, h, n, &a);
    add_gated(&x, a, mod, 2 * e, e, horizon_);
    layer_norm(x, &h);
    modulate(&h, mod, 3 * e, 4 * e, e, horizon_);
    b.fc1.apply(h, &m);
    gelu_inplace(&m);
    b.fc2.apply(m, &a);
    add_gated(&x, a, mod, 5 * e, e, horizon_);
  }
  final_ada_.apply(c, &mod);  // shift, scale
  layer_norm(x, &h);
  modulate(&h, mod, 0, e, e, horizon_);
  Matrix y;
  head_.apply(h, &y);
  Eigen::Map<Matrix>(out, action_dim_, n * horizon_) = y;
}

}  // namespace omnid::dp_native
