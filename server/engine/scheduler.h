// Scheduler: the server's samplers (DDPM and DDIM), with the semantics of diffusers'
// DDPMScheduler / DDIMScheduler that Diffusion Policy and LeRobot train with: 'leading' timestep
// spacing (k * T/steps, k = steps-1 .. 0), steps_offset 0, set_alpha_to_one, variance_type
// fixed_small, clip_sample, and epsilon / sample / v_prediction outputs.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "engine/rng.h"
#include "omnid_plugin.h"

namespace omnid {

// The server's sampler kinds; Scheduler implements the DDPM family's two (sampler.h the rest).
enum class SamplerKind { kDdpm, kDdim, kEdm, kConsistency, kFlow };

class Scheduler {
 public:
  // Validates steps against the schedule: 1 <= steps <= num_train_timesteps.
  static Status Create(const omnid_schedule& schedule, SamplerKind kind, int steps, float eta,
                       std::unique_ptr<Scheduler>* out);

  SamplerKind kind() const { return kind_; }
  // The train timesteps visited, first (noisiest) to last.
  const std::vector<int64_t>& timesteps() const { return timesteps_; }
  int num_steps() const { return int(timesteps_.size()); }

  // One reverse step at timesteps()[step_index]: x (n values) becomes x_{t-1} in place, given
  // the (composed) model output. Draws noise from rng where the sampler is stochastic.
  void Step(int step_index, const float* model_output, float* x, size_t n, Rng& rng) const;

  // The x_0 estimate at a step (epsilon / sample / v conversions), clipped if configured.
  double PredictX0(double x, double model_output, double alpha_prod) const;

  const std::vector<double>& alphas_cumprod() const { return alphas_cumprod_; }

 private:
  Scheduler() = default;
  SamplerKind kind_ = SamplerKind::kDdim;
  omnid_schedule schedule_{};
  float eta_ = 0.0f;
  int step_ratio_ = 1;
  std::vector<double> alphas_cumprod_;
  std::vector<int64_t> timesteps_;
};

}  // namespace omnid
