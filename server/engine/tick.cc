// The batcher's denoising tick: every expert once over all in-flight rows that use it, then each
// row composes its experts' outputs and advances its sampler.
#include <algorithm>
#include <cmath>
#include <map>

#include "engine/batcher.h"

namespace omnid {
namespace {

double Seconds(Clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

// A DDPM expert's output of another prediction type as epsilon at the same alpha-bar (exact:
// each is linear in the others given x_t).
void ToEpsilon(int32_t type, const float* x, double a, size_t n, float* m) {
  const double sa = std::sqrt(a), s1 = std::sqrt(1.0 - a);
  for (size_t i = 0; i < n; ++i) {
    if (type == OMNID_PREDICT_SAMPLE)
      m[i] = float((x[i] - sa * m[i]) / s1);
    else if (type == OMNID_PREDICT_V)
      m[i] = float(sa * m[i] + s1 * x[i]);
  }
}

// Leaves before any work is spent on it: cancelled by the client or past its deadline.
Status Abandoned(const Job& j, Clock::time_point now) {
  if (j.cancelled && j.cancelled())
    return Status(StatusCode::kCancelled, "cancelled by the client");
  if (now > j.deadline)
    return Status(StatusCode::kDeadlineExceeded,
                  "deadline exceeded after " + std::to_string(j.plan->sampler->evals_done()) +
                      " of " + std::to_string(j.plan->sampler->num_evals()) + " denoising steps");
  return Status::Ok();
}

}  // namespace

void Batcher::PredictGroup(Policy& policy, size_t e, const std::vector<Job*>& rows) {
  Expert& ex = policy.expert(e);
  const size_t n = size_t(policy.horizon()) * size_t(policy.action_dim());
  const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
  const bool ddpm = ex.spec().family == OMNID_FAMILY_DDPM;
  RunIsolated(rows, [&](const std::vector<Job*>& part) {
    const size_t B = part.size();
    std::vector<float> x(B * n), cond(B * cd), out(B * n), level(B);
    std::vector<int64_t> t(B);
    for (size_t k = 0; k < B; ++k) {
      const Sampler& s = *part[k]->plan->sampler;
      std::copy(s.input().begin(), s.input().end(), x.begin() + long(k * n));
      std::copy(part[k]->cond[e].begin(), part[k]->cond[e].end(), cond.begin() + long(k * cd));
      t[k] = s.timestep();
      level[k] = s.level();
    }
    metrics_->ExpertCall(policy.name(), ex.name(), "predict", int(B));
    Status st = ddpm ? ex.Predict(int64_t(B), x.data(), t.data(), cond.data(), out.data())
                     : ex.PredictLevel(int64_t(B), x.data(), level.data(), cond.data(), out.data());
    if (!st.ok()) return st;
    for (size_t i = 0; i < B * n; ++i)
      if (!std::isfinite(out[i]))
        return Internal("expert '" + ex.name() + "' predicted a non-finite value");
    for (size_t k = 0; k < B; ++k) {
      if (policy.converts(e))
        ToEpsilon(ex.spec().schedule.prediction_type, x.data() + k * n,
                  policy.alphas_cumprod()[size_t(t[k])], n, out.data() + k * n);
      part[k]->out[e].assign(out.begin() + long(k * n), out.begin() + long((k + 1) * n));
    }
    return Status::Ok();
  });
}

void Batcher::Tick(std::vector<JobPtr>& active) {
  const auto start = Clock::now();
  for (JobPtr& j : active)
    if (Status s = Abandoned(*j, start); !s.ok()) j->Fail(s);
  FinishFailed(active);
  if (active.empty()) return;
  metrics_->EngineRows(int(active.size()));
  std::map<std::pair<Policy*, size_t>, std::vector<Job*>> groups;
  for (JobPtr& j : active)
    for (size_t e = 0; e < j->plan->policy->num_experts(); ++e)
      if (j->uses(e)) groups[{j->plan->policy.get(), e}].push_back(j.get());
  std::vector<std::function<void()>> tasks;
  for (auto& [key, rows] : groups) {
    for (auto& chunk : Chunks(rows, size_t(batching_.max_batch))) {
      tasks.emplace_back([this, policy = key.first, e = key.second, chunk = std::move(chunk)] {
        PredictGroup(*policy, e, chunk);
      });
    }
  }
  RunTickTasks(tasks);
  FinishFailed(active);
  const double tick_s = Seconds(Clock::now() - start);
  metrics_->EngineStage("denoise", tick_s);
  for (JobPtr& j : active) {
    const Plan& plan = *j->plan;
    const size_t n = plan.chunk_size();
    std::vector<const float*> outs(plan.policy->num_experts(), nullptr);
    for (size_t e = 0; e < outs.size(); ++e)
      if (j->uses(e)) outs[e] = j->out[e].data();
    std::vector<float> composed(n);
    Compose(plan.mode, outs, plan.weights.weights, n, composed.data());
    plan.sampler->Advance(composed.data(), j->rng);
    j->denoise_s += tick_s;
    if (plan.sampler->done()) Finish(std::move(j), Status::Ok());
  }
  active.erase(std::remove(active.begin(), active.end(), nullptr), active.end());
}

}  // namespace omnid
