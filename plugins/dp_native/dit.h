// DiT1D: the adaLN-Zero diffusion transformer of omnid_train/dit.py (docs/training.md,
// "Transformer backbone"), batch-first, as Eigen GEMMs over token columns. Loaded from the
// `noise_pred_net.` tensors of weights.safetensors.
//
// The condition split: c = time_mlp(sinusoid(t)) + cond_emb(obs). cond_emb(obs) (n_emb values)
// is computed once per request by film_from_obs and carried in the condition vector; the time
// half is tabulated at load for every train timestep. The modulations Linear(SiLU(c)) are not
// linear in c, so they are computed at each step (one [6 n_emb, n_emb] GEMM per block over rows).
#pragma once

#include <cstdint>
#include <vector>

#include "expert_config.h"
#include "layers.h"
#include "noise_net.h"
#include "weight_loader.h"

namespace omnid::dp_native {

class DiT1D final : public NoiseNet {
 public:
  DiT1D(const ExpertConfig& cfg, const WeightLoader& wl, int obs_dim);

  int obs_dim() const override { return obs_dim_; }
  int film_dim() const override { return emb_; }
  void film_from_obs(const Matrix& obs, Matrix* film) const override;
  void forward(int64_t n, const float* x_t, const float* t, const float* cond, int64_t cond_stride,
               float* out) const override;
  void vjp(int64_t n, const float* x_t, const float* t, const float* cond, int64_t cond_stride,
           const float* cotangent, float* grad) const override;

 private:
  struct Block {
    Linear qkv, proj, fc1, fc2, ada;
  };
  // What one block's backward pass reads: its input, the attention's qkv and probabilities (per
  // row and head), its output before the projection, the MLP's input stream and GELU input.
  struct BlockTape {
    Matrix x, qkv, att, x_mid, m_pre, mod;
    std::vector<Matrix> probs;  // [keys, queries], row-major over (row, head)
  };
  Vector time_embedding(float t) const;  // time_mlp(sinusoid(t))
  Matrix silu_condition(int64_t n, const float* t, const float* cond, int64_t cond_stride) const;
  // The forward pass from xin [action_dim, n * horizon]; with `tapes`, one per block, and the
  // final layer's input in *x_final.
  void run(int64_t n, const Matrix& c, const Matrix& xin, Matrix* y, std::vector<BlockTape>* tapes,
           Matrix* x_final) const;
  // Multi-head self-attention of each row's `horizon` token columns of h, into y.
  void attention(const Block& b, const Matrix& h, int64_t n, Matrix* y,
                 BlockTape* tape = nullptr) const;
  // The attention's input gradient from its output gradient gy.
  void attention_backward(const Block& b, const BlockTape& tape, int64_t n, const Matrix& gy,
                          Matrix* gh) const;

  int action_dim_, horizon_, obs_dim_, emb_, heads_;
  Linear input_emb_, time1_, time2_, cond_emb_, final_ada_, head_;
  Matrix pos_emb_;     // [emb, horizon]
  Matrix time_table_;  // [emb, num_train_timesteps]
  std::vector<Block> blocks_;
};

}  // namespace omnid::dp_native
