#include "engine/scheduler.h"

#include <algorithm>
#include <cmath>

#include "engine/prediction_type.h"
#include "omnid_schedule.hpp"

namespace omnid {

Status Scheduler::Create(const omnid_schedule& schedule, SamplerKind kind, int steps, float eta,
                         std::unique_ptr<Scheduler>* out) {
  const int T = schedule.num_train_timesteps;
  if (kind != SamplerKind::kDdpm && kind != SamplerKind::kDdim)
    return InvalidArgument("sampler.kind: the DDPM scheduler runs ddpm and ddim only");
  if (T <= 0) return InvalidArgument("schedule.num_train_timesteps must be positive");
  if (schedule.prediction_type < OMNID_PREDICT_EPSILON ||
      schedule.prediction_type > OMNID_PREDICT_V)
    return InvalidArgument(std::string("prediction type ") +
                           sdk::prediction_type_name(schedule.prediction_type) +
                           " is not supported by the DDPM/DDIM samplers");
  if (steps < 1 || steps > T)
    return InvalidArgument("sampler.steps: expected 1.." + std::to_string(T) +
                           " (num_train_timesteps), got " + std::to_string(steps));
  if (!(eta >= 0.0f && eta <= 1.0f))
    return InvalidArgument("sampler.eta: expected a value in [0, 1], got " + std::to_string(eta));
  auto s = std::unique_ptr<Scheduler>(new Scheduler());
  s->kind_ = kind;
  s->schedule_ = schedule;
  s->eta_ = eta;
  try {
    s->alphas_cumprod_ = sdk::alphas_cumprod(schedule);
  } catch (const std::exception& e) {
    return InvalidArgument(e.what());
  }
  // diffusers 'leading' spacing with steps_offset 0: (arange(steps) * (T // steps))[::-1].
  s->step_ratio_ = T / steps;
  for (int k = steps - 1; k >= 0; --k) s->timesteps_.push_back(int64_t(k) * s->step_ratio_);
  *out = std::move(s);
  return Status::Ok();
}

double Scheduler::PredictX0(double x, double m, double a) const {
  double x0 = prediction::Sample(schedule_.prediction_type, x, m, a);
  if (schedule_.clip_sample) {
    const double r = schedule_.clip_sample_range;
    x0 = std::clamp(x0, -r, r);
  }
  return x0;
}

void Scheduler::Step(int step_index, const float* model_output, float* x, size_t n,
                     Rng& rng) const {
  const int64_t t = timesteps_[size_t(step_index)];
  const int64_t prev_t = t - step_ratio_;
  const double a_t = alphas_cumprod_[size_t(t)];
  // DDIM's set_alpha_to_one and DDPM's `one` both make the final step land on alpha = 1.
  const double a_prev = prev_t >= 0 ? alphas_cumprod_[size_t(prev_t)] : 1.0;
  const double b_t = 1.0 - a_t, b_prev = 1.0 - a_prev;

  if (kind_ == SamplerKind::kDdpm) {
    const double cur_alpha = a_t / a_prev, cur_beta = 1.0 - cur_alpha;
    const double c0 = std::sqrt(a_prev) * cur_beta / b_t;
    const double ct = std::sqrt(cur_alpha) * b_prev / b_t;
    // fixed_small variance, clamped as diffusers does; no noise at t == 0.
    const double sigma = t > 0 ? std::sqrt(std::max(b_prev / b_t * cur_beta, 1e-20)) : 0.0;
    for (size_t i = 0; i < n; ++i) {
      const double x0 = PredictX0(x[i], model_output[i], a_t);
      double v = c0 * x0 + ct * x[i];
      if (t > 0) v += sigma * rng.Normal();
      x[i] = float(v);
    }
    return;
  }

  // DDIM (use_clipped_model_output false: epsilon is the model's, x0 is clipped).
  const double variance = (b_prev / b_t) * (1.0 - a_t / a_prev);
  const double std_dev = double(eta_) * std::sqrt(std::max(variance, 0.0));
  const double dir = std::sqrt(std::max(1.0 - a_prev - std_dev * std_dev, 0.0));
  for (size_t i = 0; i < n; ++i) {
    const double m = model_output[i];
    const double eps = prediction::Epsilon(schedule_.prediction_type, x[i], m, a_t);
    const double x0 = PredictX0(x[i], m, a_t);
    double v = std::sqrt(a_prev) * x0 + dir * eps;
    if (eta_ > 0.0f) v += std_dev * rng.Normal();
    x[i] = float(v);
  }
}

}  // namespace omnid
