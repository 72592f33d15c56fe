// NoiseNet: the noise-prediction network of a dp_native expert, Diffusion Policy's U-Net
// (unet.h) or the adaLN-Zero diffusion transformer (dit.h). Both read the condition vector the
// same way: [obs (obs_dim), pre (pre_dim)], where `pre` is what the network computes once per
// request from the observation features (film_from_obs) so that each denoising step only adds
// the timestep's part.
#pragma once

#include <cstdint>

#include "layers.h"

namespace omnid::dp_native {

class NoiseNet {
 public:
  virtual ~NoiseNet() = default;
  virtual int obs_dim() const = 0;
  virtual int film_dim() const = 0;
  // obs: [obs_dim, n] encoder outputs (one column per row) -> film: [film_dim, n].
  virtual void film_from_obs(const Matrix& obs, Matrix* film) const = 0;
  // n rows: x_t and out [n, horizon, action_dim]; t [n] the (float) timestep the step embedding
  // reads; cond row r at cond + r * cond_stride holds [obs (obs_dim), film (film_dim)].
  virtual void forward(int64_t n, const float* x_t, const float* t, const float* cond,
                       int64_t cond_stride, float* out) const = 0;
  // The vector-Jacobian product of forward's output with respect to x_t, the condition held
  // fixed: grad [n, horizon, action_dim] = cotangent^T d out / d x_t (a forward pass that keeps
  // what the backward pass reads, then the backward pass).
  virtual void vjp(int64_t n, const float* x_t, const float* t, const float* cond,
                   int64_t cond_stride, const float* cotangent, float* grad) const = 0;
};

}  // namespace omnid::dp_native
