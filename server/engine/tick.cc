// The batcher's denoising tick: every expert once over all in-flight rows that use it, then each
// row composes its experts' outputs (guided towards its prefix with rtc) and advances its
// sampler. A request has one row, a bid request one per candidate (engine/job.h).
#include <algorithm>
#include <cmath>
#include <map>

#include "engine/batcher.h"
#include "engine/composer.h"
#include "engine/prediction_type.h"

namespace omnid {
namespace {

// Leaves before any work is spent on it: cancelled by the client or past its deadline.
Status Abandoned(const Job& j, Clock::time_point now) {
  if (j.cancelled && j.cancelled())
    return Status(StatusCode::kCancelled, "cancelled by the client");
  const Sampler& s = *j.rows[0].sampler;
  if (now > j.deadline)
    return Status(StatusCode::kDeadlineExceeded,
                  "deadline exceeded after " + std::to_string(s.evals_done()) + " of " +
                      std::to_string(s.num_evals()) + " denoising steps");
  return Status::Ok();
}

// The rows of `jobs` still sampling (those that `want` selects).
std::vector<SampleRow*> LiveRows(const std::vector<Job*>& jobs,
                                 bool (*want)(const Job&, const SampleRow&)) {
  std::vector<SampleRow*> rows;
  for (Job* j : jobs)
    for (SampleRow& r : j->rows)
      if (!r.sampler->done() && want(*j, r)) rows.push_back(&r);
  return rows;
}

bool AnyRow(const Job&, const SampleRow&) {
  return true;
}
bool GuidedRow(const Job& j, const SampleRow&) {
  return j.plan->real_time.method == RealTimeMethod::kRtc;
}

float LevelOf(const Sampler& s) {
  return s.integer_timesteps() ? float(s.timestep()) : s.level();
}

}  // namespace

void Batcher::PredictGroup(Policy& policy, size_t e, const std::vector<Job*>& jobs) {
  Expert& ex = policy.expert(e);
  const size_t n = size_t(policy.horizon()) * size_t(policy.action_dim());
  const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
  const bool ddpm = ex.spec().family == OMNID_FAMILY_DDPM;
  RunIsolated(jobs, [&](const std::vector<Job*>& part) {
    std::vector<SampleRow*> rows = LiveRows(part, AnyRow);
    std::vector<const Job*> owner;
    for (Job* j : part)
      for (SampleRow& r : j->rows)
        if (!r.sampler->done()) owner.push_back(j);
    const size_t B = rows.size();
    if (B == 0) return Status::Ok();
    std::vector<float> x(B * n), cond(B * cd), out(B * n), level(B);
    std::vector<int64_t> t(B);
    for (size_t k = 0; k < B; ++k) {
      const Sampler& s = *rows[k]->sampler;
      std::copy(s.input().begin(), s.input().end(), x.begin() + long(k * n));
      const std::vector<float>& c = owner[k]->cond[e];
      std::copy(c.begin(), c.end(), cond.begin() + long(k * cd));
      t[k] = s.timestep();
      level[k] = s.level();
    }
    metrics_->ExpertCall(policy.name(), ex.name(), "predict", int(B));
    StageTimer timer(metrics_, policy.name(), "denoise/" + ex.name());
    Status st = ddpm ? ex.Predict(int64_t(B), x.data(), t.data(), cond.data(), out.data())
                     : ex.PredictLevel(int64_t(B), x.data(), level.data(), cond.data(), out.data());
    if (!st.ok()) return st;
    for (size_t i = 0; i < B * n; ++i)
      if (!std::isfinite(out[i]))
        return Internal("expert '" + ex.name() + "' predicted a non-finite value");
    for (size_t k = 0; k < B; ++k) {
      if (policy.converts(e))
        prediction::ToEpsilon(ex.spec().schedule.prediction_type, x.data() + k * n,
                              policy.alphas_cumprod()[size_t(t[k])], n, out.data() + k * n);
      rows[k]->out[e].assign(out.begin() + long(k * n), out.begin() + long((k + 1) * n));
    }
    return Status::Ok();
  });
}

void Batcher::VjpGroup(Policy& policy, size_t e, const std::vector<Job*>& jobs) {
  Expert& ex = policy.expert(e);
  const size_t n = size_t(policy.horizon()) * size_t(policy.action_dim());
  const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
  RunIsolated(jobs, [&](const std::vector<Job*>& part) {
    std::vector<SampleRow*> rows = LiveRows(part, GuidedRow);
    std::vector<const Job*> owner;
    for (Job* j : part)
      for (SampleRow& r : j->rows)
        if (!r.sampler->done() && GuidedRow(*j, r)) owner.push_back(j);
    const size_t B = rows.size();
    if (B == 0) return Status::Ok();
    std::vector<float> x(B * n), cond(B * cd), cot(B * n), out(B * n), level(B);
    for (size_t k = 0; k < B; ++k) {
      const Sampler& s = *rows[k]->sampler;
      std::copy(s.input().begin(), s.input().end(), x.begin() + long(k * n));
      const std::vector<float>& c = owner[k]->cond[e];
      std::copy(c.begin(), c.end(), cond.begin() + long(k * cd));
      std::copy(rows[k]->cotangent.begin(), rows[k]->cotangent.end(), cot.begin() + long(k * n));
      level[k] = LevelOf(s);
    }
    metrics_->ExpertCall(policy.name(), ex.name(), "vjp", int(B));
    StageTimer timer(metrics_, policy.name(), "vjp/" + ex.name());
    if (Status st = ex.Vjp(int64_t(B), x.data(), level.data(), cond.data(), cot.data(), out.data());
        !st.ok())
      return st;
    for (size_t k = 0; k < B; ++k) {
      if (policy.converts(e))
        prediction::ToEpsilon(ex.spec().schedule.prediction_type, cot.data() + k * n,
                              policy.alphas_cumprod()[size_t(rows[k]->sampler->timestep())], n,
                              out.data() + k * n);
      rows[k]->grad[e].assign(out.begin() + long(k * n), out.begin() + long((k + 1) * n));
    }
    return Status::Ok();
  });
}

void Batcher::RunExpertGroups(std::vector<JobPtr>& active,
                              const std::function<bool(const Job&, size_t)>& want,
                              void (Batcher::*fn)(Policy&, size_t, const std::vector<Job*>&)) {
  std::map<std::pair<Policy*, size_t>, std::vector<Job*>> groups;
  for (JobPtr& j : active)
    for (size_t e = 0; e < j->plan->policy->num_experts(); ++e)
      if (j->uses(e) && want(*j, e)) groups[{j->plan->policy.get(), e}].push_back(j.get());
  std::vector<std::function<void()>> tasks;
  for (auto& [key, rows] : groups)
    for (auto& chunk : Chunks(rows, size_t(batching_.max_batch)))
      tasks.emplace_back([this, fn, policy = key.first, e = key.second, chunk = std::move(chunk)] {
        (this->*fn)(*policy, e, chunk);
      });
  RunTickTasks(tasks);
}

// rtc: pulls each guided row's composed output towards its prefix (engine/real_time.h).
static void GuideRow(const Job& j, SampleRow& row, std::vector<float>* composed) {
  const Plan& plan = *j.plan;
  const size_t n = composed->size();
  std::vector<float> g(n, 0.0f);
  for (size_t e = 0; e < plan.policy->num_experts(); ++e) {
    if (!j.uses(e) || row.grad[e].empty()) continue;
    const float w = plan.weights.weights[e];
    for (size_t k = 0; k < n; ++k) g[k] += w * row.grad[e][k];
  }
  const Sampler& s = *row.sampler;
  s.DenoisedVjp(row.cotangent.data(), g.data());
  const Sampler::Scale sc = s.scale();
  const double t = sc.b / (sc.a + sc.b);  // flow time of the evaluation (1 = noise)
  if (t < 1e-4) return;
  double step = t * GuidanceWeight(t, plan.real_time.beta_max) * (sc.a + sc.b);
  // Never past the prefix: RTC's step, capped where the weighted distance to the prefix along g
  // is least (with few denoising steps the full step can overshoot it).
  double num = 0, den = 0;
  for (size_t k = 0; k < n; ++k) {
    num += row.cotangent[k] * g[k];  // W (Y - x0) . g
    den += plan.real_time.weight[k] * g[k] * g[k];
  }
  if (den > 0) step = std::min(step, std::max(0.0, num / den));
  for (size_t k = 0; k < n; ++k) row.x0[k] = float(row.x0[k] + step * g[k]);
  s.FromDenoised(row.x0.data(), composed->data());
}

// Composes every live row's expert outputs into (*composed)[job][row]; for rtc rows also the
// denoised estimate and its cotangent W (Y - x0). Returns whether any row needs the vjp pass.
bool Batcher::ComposeRows(std::vector<JobPtr>& active,
                          std::vector<std::vector<std::vector<float>>>* composed) {
  bool guided = false;
  for (size_t i = 0; i < active.size(); ++i) {
    const Job& j = *active[i];
    const Plan& plan = *j.plan;
    const size_t n = plan.chunk_size();
    StageTimer timer(metrics_, plan.policy->name(), "sampler");
    (*composed)[i].resize(j.rows.size());
    for (size_t r = 0; r < j.rows.size(); ++r) {
      SampleRow& row = active[i]->rows[r];
      if (row.sampler->done()) continue;
      std::vector<const float*> outs(plan.policy->num_experts(), nullptr);
      for (size_t e = 0; e < outs.size(); ++e)
        if (j.uses(e)) outs[e] = row.out[e].data();
      std::vector<float>& c = (*composed)[i][r];
      c.resize(n);
      Compose(plan.mode, outs, plan.weights.weights, n, c.data());
      if (plan.real_time.method != RealTimeMethod::kRtc) continue;
      row.x0.resize(n);
      row.cotangent.resize(n);
      row.sampler->ToDenoised(c.data(), row.x0.data());
      for (size_t k = 0; k < n; ++k)
        row.cotangent[k] = plan.real_time.weight[k] * (plan.real_time.target[k] - row.x0[k]);
      guided = true;
    }
  }
  return guided;
}

void Batcher::Tick(std::vector<JobPtr>& active) {
  const auto start = Clock::now();
  for (JobPtr& j : active)
    if (Status s = Abandoned(*j, start); !s.ok()) j->Fail(s);
  FinishFailed(active);
  if (active.empty()) return;
  metrics_->EngineRows(int(active.size()));
  for (JobPtr& j : active)  // gradient-free inpainting: the prefix into every evaluation
    if (j->plan->real_time.method == RealTimeMethod::kInpaint)
      for (SampleRow& r : j->rows)
        if (!r.sampler->done())
          r.sampler->Inpaint(j->plan->real_time.target.data(), j->plan->real_time.weight.data(),
                             r.rng);
  RunExpertGroups(
      active, [](const Job&, size_t) { return true; }, &Batcher::PredictGroup);
  FinishFailed(active);
  std::vector<std::vector<std::vector<float>>> composed(active.size());
  const bool guided = ComposeRows(active, &composed);
  if (guided) {
    RunExpertGroups(
        active,
        [](const Job& j, size_t) { return j.plan->real_time.method == RealTimeMethod::kRtc; },
        &Batcher::VjpGroup);
  }
  std::vector<size_t> live;  // jobs that did not fail, in `active` and `composed` order
  for (size_t i = 0; i < active.size(); ++i)
    if (!active[i]->failed()) live.push_back(i);
  const double tick_s = Seconds(Clock::now() - start);
  metrics_->EngineStage("denoise", tick_s);
  for (size_t i : live) {
    Job& j = *active[i];
    StageTimer timer(metrics_, j.plan->policy->name(), "sampler");
    bool done = true;
    for (size_t r = 0; r < j.rows.size(); ++r) {
      SampleRow& row = j.rows[r];
      if (row.sampler->done()) continue;
      if (j.plan->real_time.method == RealTimeMethod::kRtc) GuideRow(j, row, &composed[i][r]);
      row.sampler->Advance(composed[i][r].data(), row.rng);
      done = done && row.sampler->done();
    }
    j.denoise_s += tick_s;
    if (done) Finish(std::move(active[i]), Status::Ok());
  }
  active.erase(std::remove(active.begin(), active.end(), nullptr), active.end());
  FinishFailed(active);
}

}  // namespace omnid
