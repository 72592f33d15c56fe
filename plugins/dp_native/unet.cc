#include "unet.h"

#include <cmath>
#include <stdexcept>

namespace omnid::dp_native {

void ConditionalUnet1D::load_block(const WeightLoader& wl, const std::string& name, int in, int out,
                                   std::vector<Matrix>* wt, std::vector<Matrix>* wo,
                                   std::vector<Vector>* b, ResBlock* blk) {
  const int k = kernel_;
  blk->out = out;
  blk->conv0.load(wl, name + ".blocks.0.block.0", in, out, k, 1, k / 2);
  blk->norm0.load(wl, name + ".blocks.0.block.1", out, groups_);
  blk->conv1.load(wl, name + ".blocks.1.block.0", out, out, k, 1, k / 2);
  blk->norm1.load(wl, name + ".blocks.1.block.1", out, groups_);
  blk->has_residual = in != out;
  if (blk->has_residual) blk->residual.load(wl, name + ".residual_conv", in, out, 1, 1, 0);
  const int rows = predict_scale_ ? 2 * out : out;
  Linear enc;
  enc.load(wl, name + ".cond_encoder.1", step_dim_ + obs_dim_, rows);
  wt->push_back(enc.w.leftCols(step_dim_));
  wo->push_back(enc.w.rightCols(obs_dim_));
  b->push_back(enc.b);
  blk->film_offset = film_dim_;
  film_dim_ += rows;
}

ConditionalUnet1D::ConditionalUnet1D(const ExpertConfig& cfg, const WeightLoader& wl, int obs_dim)
    : action_dim_(cfg.action_dim),
      horizon_(cfg.horizon),
      obs_dim_(obs_dim),
      step_dim_(cfg.unet.step_embed_dim),
      levels_(int(cfg.unet.down_dims.size())),
      predict_scale_(cfg.unet.cond_predict_scale),
      kernel_(cfg.unet.kernel_size),
      groups_(cfg.unet.n_groups) {
  const auto& d = cfg.unet.down_dims;
  step1_.load(wl, "diffusion_step_encoder.1", step_dim_, 4 * step_dim_);
  step3_.load(wl, "diffusion_step_encoder.3", 4 * step_dim_, step_dim_);
  std::vector<Matrix> wt, wo;
  std::vector<Vector> bs;
  auto block = [&](const std::string& name, int in, int out) {
    ResBlock blk;
    load_block(wl, name, in, out, &wt, &wo, &bs, &blk);
    return blk;
  };
  // The reference registers mid_modules first; the FiLM rows follow the forward order instead.
  for (int i = 0; i < levels_; ++i) {
    const std::string p = "down_modules." + std::to_string(i);
    down0_.push_back(block(p + ".0", i == 0 ? action_dim_ : d[size_t(i - 1)], d[size_t(i)]));
    down1_.push_back(block(p + ".1", d[size_t(i)], d[size_t(i)]));
    if (i < levels_ - 1) {
      downsample_.emplace_back();
      downsample_.back().load(wl, p + ".2.conv", d[size_t(i)], d[size_t(i)], 3, 2, 1);
    }
  }
  const int mid = d.back();
  mid_.push_back(block("mid_modules.0", mid, mid));
  mid_.push_back(block("mid_modules.1", mid, mid));
  for (int j = 0; j < levels_ - 1; ++j) {
    const std::string p = "up_modules." + std::to_string(j);
    const int out = d[size_t(levels_ - 2 - j)], in = 2 * d[size_t(levels_ - 1 - j)];
    up0_.push_back(block(p + ".0", in, out));
    up1_.push_back(block(p + ".1", out, out));
    upsample_.emplace_back();
    upsample_.back().load(wl, p + ".2.conv", out, out, 4, 2, 1);
  }
  final0_.load(wl, "final_conv.0.block.0", d[0], d[0], kernel_, 1, kernel_ / 2);
  final_norm_.load(wl, "final_conv.0.block.1", d[0], 8);  // 8 groups whatever n_groups is
  final1_.load(wl, "final_conv.1", d[0], action_dim_, 1, 1, 0);

  film_wt_.resize(film_dim_, step_dim_);
  film_wo_.resize(film_dim_, obs_dim_);
  film_b_.resize(film_dim_);
  for (size_t i = 0, row = 0; i < wt.size(); row += size_t(wt[i].rows()), ++i) {
    film_wt_.middleRows(Eigen::Index(row), wt[i].rows()) = wt[i];
    film_wo_.middleRows(Eigen::Index(row), wo[i].rows()) = wo[i];
    film_b_.segment(Eigen::Index(row), bs[i].size()) = bs[i];
  }
  time_table_.resize(film_dim_, cfg.schedule.num_train_timesteps);
  for (int t = 0; t < cfg.schedule.num_train_timesteps; ++t)
    time_table_.col(t) = time_film(float(t));
}

Vector ConditionalUnet1D::time_film(float t) const {
  // SinusoidalPosEmb in float32 as PyTorch computes it.
  Matrix h, temb;
  step1_.apply(SinusoidalEmbedding(t, step_dim_), &h);
  mish_inplace(&h);
  step3_.apply(h, &temb);
  mish_inplace(&temb);
  return film_wt_ * temb;
}

void ConditionalUnet1D::film_from_obs(const Matrix& obs, Matrix* film) const {
  Matrix m = obs;
  mish_inplace(&m);
  matmul(film_wo_, m, film);  // per column up to 32 rows: a row's FiLM does not depend on its batch
  film->colwise() += film_b_;
}

void ConditionalUnet1D::block_forward(const ResBlock& blk, const Matrix& x, int len,
                                      const Matrix& film, Matrix* y, Scratch* s,
                                      BlockTape* tape) const {
  blk.conv0.apply(x, len, &s->h, &s->cols);
  if (tape) tape->c0 = s->h;
  blk.norm0.apply(&s->h, len);
  if (tape) tape->n0 = s->h;
  mish_inplace(&s->h);
  for (Eigen::Index r = 0; r < film.cols(); ++r) {
    auto seg = s->h.middleCols(r * len, len).array();
    if (predict_scale_) {
      const auto scale = film.col(r).segment(blk.film_offset, blk.out).array();
      const auto bias = film.col(r).segment(blk.film_offset + blk.out, blk.out).array();
      seg = (seg.colwise() * scale).colwise() + bias;
    } else {
      seg.colwise() += film.col(r).segment(blk.film_offset, blk.out).array();
    }
  }
  blk.conv1.apply(s->h, len, &s->h2, &s->cols);
  if (tape) tape->c1 = s->h2;
  blk.norm1.apply(&s->h2, len);
  if (tape) tape->n1 = s->h2;
  mish_inplace(&s->h2);
  if (blk.has_residual) {
    blk.residual.apply(x, len, &s->r, &s->cols);
    y->noalias() = s->h2 + s->r;
  } else {
    y->noalias() = s->h2 + x;
  }
}

Matrix ConditionalUnet1D::film_of(int64_t n, const float* t, const float* cond,
                                  int64_t cond_stride) const {
  Matrix film(film_dim_, n);
  const Eigen::Index steps = time_table_.cols();
  for (int64_t r = 0; r < n; ++r) {
    const Eigen::Map<const Vector> obs_film(cond + r * cond_stride + obs_dim_, film_dim_);
    // Integer train timesteps come from the table; other noise inputs are embedded now.
    const bool tabulated = t[r] >= 0 && t[r] < float(steps) && t[r] == std::floor(t[r]);
    if (tabulated)
      film.col(r) = obs_film + time_table_.col(Eigen::Index(t[r]));
    else
      film.col(r) = obs_film + time_film(t[r]);
  }
  return film;
}

void ConditionalUnet1D::run(const Matrix& film, Matrix x, Matrix* out, Tape* tape) const {
  Matrix y;
  Scratch s;
  std::vector<Matrix> skips;
  int len = horizon_;
  auto block = [&](const ResBlock& blk, const Matrix& in, Matrix* o) {
    if (!tape) return block_forward(blk, in, len, film, o, &s, nullptr);
    BlockTape& bt = tape->blocks.emplace_back();
    bt.x = in;
    tape->lens.push_back(len);
    block_forward(blk, in, len, film, o, &s, &bt);
  };
  for (int i = 0; i < levels_; ++i) {
    block(down0_[size_t(i)], x, &y);
    block(down1_[size_t(i)], y, &x);
    skips.push_back(x);
    if (i < levels_ - 1) {
      downsample_[size_t(i)].apply(x, len, &y, &s.cols);
      len = downsample_[size_t(i)].out_len(len);
      std::swap(x, y);
    }
  }
  block(mid_[0], x, &y);
  block(mid_[1], y, &x);
  Matrix cat;
  for (int j = 0; j < levels_ - 1; ++j) {
    const Matrix& skip = skips[size_t(levels_ - 1 - j)];
    cat.resize(x.rows() + skip.rows(), x.cols());
    cat.topRows(x.rows()) = x;
    cat.bottomRows(skip.rows()) = skip;
    block(up0_[size_t(j)], cat, &y);
    block(up1_[size_t(j)], y, &x);
    upsample_[size_t(j)].apply(x, len, &y, &s.cols);
    len = upsample_[size_t(j)].out_len(len);
    std::swap(x, y);
  }
  if (tape) {
    tape->final_in = x;
    tape->final_len = len;
  }
  final0_.apply(x, len, &y, &s.cols);
  if (tape) tape->final_c = y;
  final_norm_.apply(&y, len);
  if (tape) tape->final_n = y;
  mish_inplace(&y);
  out->noalias() = final1_.w * y;
  out->colwise() += final1_.b;
}

void ConditionalUnet1D::forward(int64_t n, const float* x_t, const float* t, const float* cond,
                                int64_t cond_stride, float* out) const {
  // [n, horizon, action_dim] row-major is [action_dim, n * horizon] column-major.
  Matrix y;
  run(film_of(n, t, cond, cond_stride), Eigen::Map<const Matrix>(x_t, action_dim_, n * horizon_),
      &y, nullptr);
  Eigen::Map<Matrix>(out, action_dim_, n * horizon_) = y;
}

void ConditionalUnet1D::block_backward(const ResBlock& blk, const BlockTape& tape, int len,
                                       const Matrix& film, const Matrix& gy, Matrix* gx,
                                       Scratch* s) const {
  Matrix g = gy;  // y = Mish(GN1(conv1(h))) + residual(x)
  mish_backward(tape.n1, &g);
  blk.norm1.backward(tape.c1, len, &g);
  Matrix gh;
  blk.conv1.backward(g, len, &gh, &s->cols);
  if (predict_scale_)  // h = scale * Mish(GN0(conv0(x))) + bias: the scale carries the gradient
    for (Eigen::Index r = 0; r < film.cols(); ++r)
      gh.middleCols(r * len, len).array().colwise() *=
          film.col(r).segment(blk.film_offset, blk.out).array();
  mish_backward(tape.n0, &gh);
  blk.norm0.backward(tape.c0, len, &gh);
  blk.conv0.backward(gh, len, gx, &s->cols);
  if (blk.has_residual) {
    Matrix gr;
    blk.residual.backward(gy, len, &gr, &s->cols);
    *gx += gr;
  } else {
    *gx += gy;
  }
}

void ConditionalUnet1D::vjp(int64_t n, const float* x_t, const float* t, const float* cond,
                            int64_t cond_stride, const float* cotangent, float* grad) const {
  const Matrix film = film_of(n, t, cond, cond_stride);
  Tape tape;
  Matrix y;
  run(film, Eigen::Map<const Matrix>(x_t, action_dim_, n * horizon_), &y, &tape);
  Scratch s;
  // Backward through the final block: out = W1 Mish(GN(conv0(x))) + b.
  Matrix g, gx;
  matmul_t(final1_.w, Eigen::Map<const Matrix>(cotangent, action_dim_, n * horizon_), &g);
  mish_backward(tape.final_n, &g);
  final_norm_.backward(tape.final_c, tape.final_len, &g);
  final0_.backward(g, tape.final_len, &gx, &s.cols);
  size_t b = tape.blocks.size();
  auto back = [&](const ResBlock& blk) {
    --b;
    block_backward(blk, tape.blocks[b], tape.lens[b], film, gx, &g, &s);
    std::swap(gx, g);
  };
  std::vector<Matrix> skip_grads(static_cast<size_t>(levels_));
  for (int j = levels_ - 2; j >= 0; --j) {
    const int len = tape.lens[b - 1];  // the up block's length, before the upsampling
    upsample_[size_t(j)].backward(gx, len, &g, &s.cols);
    std::swap(gx, g);
    back(up1_[size_t(j)]);
    back(up0_[size_t(j)]);
    const Eigen::Index x_rows = gx.rows() / 2;  // cat = [x; skip], equal widths
    skip_grads[size_t(levels_ - 1 - j)] = gx.bottomRows(gx.rows() - x_rows);
    Matrix top_part = gx.topRows(x_rows);
    gx = std::move(top_part);
  }
  back(mid_[1]);
  back(mid_[0]);
  for (int i = levels_ - 1; i >= 0; --i) {
    if (i < levels_ - 1) {
      const int len = tape.lens[b - 1];  // the down block's length, before the downsampling
      downsample_[size_t(i)].backward(gx, len, &g, &s.cols);
      std::swap(gx, g);
    }
    if (skip_grads[size_t(i)].size()) gx += skip_grads[size_t(i)];
    back(down1_[size_t(i)]);
    back(down0_[size_t(i)]);
  }
  Eigen::Map<Matrix>(grad, action_dim_, n * horizon_) = gx;
}

}  // namespace omnid::dp_native
