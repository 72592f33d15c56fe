// ConditionalUnet1D: Diffusion Policy's noise-prediction U-Net (docs/training.md, "U-Net"),
// batch-first, as Eigen GEMMs. Loaded from the `noise_pred_net.` tensors of weights.safetensors.
//
// FiLM split: every residual block's cond_encoder is Linear(Mish(concat(temb, obs))), so its output
// is W_t Mish(temb(t)) + W_o Mish(obs) + b. The observation half (W_o Mish(obs) + b, `film_dim`
// values over all blocks) is computed once per request by film_from_obs and carried in the
// condition vector; the timestep half is tabulated at load for every train timestep.
#pragma once

#include <cstdint>
#include <vector>

#include "expert_config.h"
#include "layers.h"
#include "noise_net.h"
#include "weight_loader.h"

namespace omnid::dp_native {

class ConditionalUnet1D final : public NoiseNet {
 public:
  ConditionalUnet1D(const ExpertConfig& cfg, const WeightLoader& wl, int obs_dim);

  int obs_dim() const override { return obs_dim_; }
  int film_dim() const override { return film_dim_; }
  void film_from_obs(const Matrix& obs, Matrix* film) const override;
  void forward(int64_t n, const float* x_t, const float* t, const float* cond, int64_t cond_stride,
               float* out) const override;
  void vjp(int64_t n, const float* x_t, const float* t, const float* cond, int64_t cond_stride,
           const float* cotangent, float* grad) const override;

 private:
  struct ResBlock {
    Conv1d conv0, conv1;
    GroupNorm norm0, norm1;
    bool has_residual = false;
    Conv1d residual;
    int out = 0, film_offset = 0;
  };
  struct Scratch {
    Matrix cols, h, h2, r;
  };
  // What a residual block's backward pass reads: its input, both convolutions' outputs (the
  // norms' inputs) and both norms' outputs (the Mish inputs).
  struct BlockTape {
    Matrix x, c0, n0, c1, n1;
  };
  // The forward pass of vjp, keeping every block's tape, the down/up convolutions' inputs and
  // the final block's.
  struct Tape {
    Matrix film;
    std::vector<BlockTape> blocks;  // in forward order
    std::vector<int> lens;          // each block's length
    Matrix final_in, final_c, final_n;
    int final_len = 0;
  };

  void load_block(const WeightLoader& wl, const std::string& name, int in, int out,
                  std::vector<Matrix>* wt, std::vector<Matrix>* wo, std::vector<Vector>* b,
                  ResBlock* blk);
  // One residual block; with `tape`, what its backward pass reads is kept there.
  void block_forward(const ResBlock& blk, const Matrix& x, int len, const Matrix& film, Matrix* y,
                     Scratch* s, BlockTape* tape) const;
  void block_backward(const ResBlock& blk, const BlockTape& tape, int len, const Matrix& film,
                      const Matrix& gy, Matrix* gx, Scratch* s) const;
  Matrix film_of(int64_t n, const float* t, const float* cond, int64_t cond_stride) const;
  // The forward pass over [action_dim, n * horizon] x, with `tape` (null: none kept).
  void run(const Matrix& film, Matrix x, Matrix* y, Tape* tape) const;
  // The timestep half of every block's FiLM projection, W_t Mish(temb(t)).
  Vector time_film(float t) const;

  int action_dim_, horizon_, obs_dim_, step_dim_, levels_;
  bool predict_scale_;
  int kernel_, groups_;
  int film_dim_ = 0;
  Linear step1_, step3_;
  Matrix film_wt_, film_wo_;  // [film_dim, step_dim], [film_dim, obs_dim]
  Vector film_b_;
  Matrix time_table_;  // [film_dim, num_train_timesteps]
  std::vector<ResBlock> down0_, down1_, mid_, up0_, up1_;
  std::vector<Conv1d> downsample_;
  std::vector<ConvTranspose1d> upsample_;
  Conv1d final0_, final1_;
  GroupNorm final_norm_;
};

}  // namespace omnid::dp_native
