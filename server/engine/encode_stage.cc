// The batcher's encode stage: each expert's encode over every joined row that uses it (or, for a
// session's per-frame experts, encode_frame of the frames not seen before and combine_frames),
// then the policy's gates, then each row's x_T. A session's observe-only request stops after
// encode_frame: its frames wait in the session for the request that reads them.
#include <algorithm>
#include <cmath>
#include <map>
#include <tuple>

#include "engine/batcher.h"
#include "engine/input_batch.h"
#include "engine/session_frames.h"

namespace omnid {
namespace {

BatchRow Row(const Job* j, const std::vector<PreparedInput>& inputs, int step = -1) {
  return BatchRow{&inputs, &j->plan->robot_id, &j->plan->episode_id, step};
}

// Copies [B, dim] conditions into each row's cond[e].
void Scatter(const std::vector<Job*>& rows, const std::vector<float>& values, size_t dim,
             size_t e) {
  for (size_t k = 0; k < rows.size(); ++k)
    rows[k]->cond[e].assign(values.begin() + long(k * dim), values.begin() + long((k + 1) * dim));
}

}  // namespace

void Batcher::EncodeExpert(Policy& policy, size_t e, const std::vector<Job*>& rows) {
  Expert& ex = policy.expert(e);
  const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
  for (const auto& chunk : Chunks(rows, size_t(batching_.max_batch))) {
    RunIsolated(chunk, [&](const std::vector<Job*>& part) {
      std::vector<BatchRow> in;
      for (Job* j : part) in.push_back(Row(j, j->plan->inputs[e]));
      InputBatch batch(ex.spec().inputs, in, policy.n_obs_steps());
      std::vector<float> cond(part.size() * cd);
      metrics_->ExpertCall(policy.name(), ex.name(), "encode", int(part.size()));
      StageTimer timer(metrics_, policy.name(), "encode/" + ex.name());
      if (Status s = ex.Encode(batch.get(), cond.data()); !s.ok()) return s;
      Scatter(part, cond, cd, e);
      return Status::Ok();
    });
  }
}

// The frames of each row: from the session's cache, repeated within the row (a padded history),
// or missing (to encode).
struct FramePlan {
  std::map<Job*, std::vector<float>> frames;  // [T * frame_dim] per row
  std::vector<std::pair<Job*, int>> missing;
  std::vector<std::tuple<Job*, size_t, size_t>> repeats;  // (job, step, the same frame's step)
};

namespace {

FramePlan GatherFrames(const std::vector<Job*>& rows, const Expert& ex, size_t T,
                       Metrics* metrics) {
  FramePlan fp;
  const size_t fd = size_t(ex.spec().frame_dim);
  const uint64_t gen = rows.empty() ? 0 : rows[0]->generation->id;
  for (Job* j : rows) {
    std::vector<float>& f = fp.frames[j];
    f.resize(T * fd);
    for (size_t s = 0; s < T; ++s) {
      const uint64_t id = j->plan->frame_ids[s];
      size_t first = s;
      for (size_t k = 0; k < s; ++k)
        if (j->plan->frame_ids[k] == id) first = std::min(first, k);
      if (first != s) {
        fp.repeats.emplace_back(j, s, first);
        continue;
      }
      std::vector<float> cached;
      const bool hit = j->plan->frames->GetFeatures(gen, &ex, id, &cached) && cached.size() == fd;
      if (hit)
        std::copy(cached.begin(), cached.end(), f.begin() + long(s * fd));
      else
        fp.missing.emplace_back(j, int(s));
      metrics->FrameCache(hit);
    }
  }
  return fp;
}

}  // namespace

void Batcher::EncodeMissingFrames(Policy& policy, size_t e, FramePlan& fp) {
  Expert& ex = policy.expert(e);
  const size_t fd = size_t(ex.spec().frame_dim);
  auto& missing = fp.missing;
  // Encodes missing[b, end) in one call; on failure each frame alone, failing only its job.
  auto encode = [&](size_t b, size_t end) -> Status {
    std::vector<BatchRow> in;
    for (size_t k = b; k < end; ++k)
      in.push_back(Row(missing[k].first, missing[k].first->plan->inputs[e], missing[k].second));
    InputBatch batch(ex.spec().inputs, in, 1);
    std::vector<float> out(in.size() * fd);
    metrics_->ExpertCall(policy.name(), ex.name(), "encode_frame", int(in.size()));
    StageTimer timer(metrics_, policy.name(), "encode/" + ex.name());
    if (Status s = ex.EncodeFrame(batch.get(), out.data()); !s.ok()) return s;
    for (size_t k = b; k < end; ++k) {
      auto [j, step] = missing[k];
      std::vector<float> f(out.begin() + long((k - b) * fd), out.begin() + long((k - b + 1) * fd));
      std::copy(f.begin(), f.end(), fp.frames[j].begin() + long(size_t(step) * fd));
      j->plan->frames->PutFeatures(j->generation->id, &ex, j->plan->frame_ids[size_t(step)],
                                   std::move(f));
    }
    return Status::Ok();
  };
  for (size_t b = 0; b < missing.size(); b += size_t(batching_.max_batch)) {
    const size_t end = std::min(missing.size(), b + size_t(batching_.max_batch));
    if (encode(b, end).ok()) continue;
    for (size_t k = b; k < end; ++k)
      if (Status s = encode(k, k + 1); !s.ok()) missing[k].first->Fail(s);
  }
  for (auto& [j, s, first] : fp.repeats)
    std::copy(fp.frames[j].begin() + long(first * fd),
              fp.frames[j].begin() + long((first + 1) * fd), fp.frames[j].begin() + long(s * fd));
}

void Batcher::EncodeFrames(Policy& policy, size_t e, const std::vector<Job*>& rows) {
  Expert& ex = policy.expert(e);
  const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
  FramePlan fp = GatherFrames(rows, ex, size_t(policy.n_obs_steps()), metrics_);
  EncodeMissingFrames(policy, e, fp);
  std::vector<Job*> ok;  // combined into a condition: the requests for a chunk
  for (Job* j : rows)
    if (!j->failed() && !j->plan->observe_only) ok.push_back(j);
  for (const auto& chunk : Chunks(ok, size_t(batching_.max_batch))) {
    RunIsolated(chunk, [&](const std::vector<Job*>& part) {
      std::vector<float> in, cond(part.size() * cd);
      for (Job* j : part) in.insert(in.end(), fp.frames[j].begin(), fp.frames[j].end());
      metrics_->ExpertCall(policy.name(), ex.name(), "combine_frames", int(part.size()));
      StageTimer timer(metrics_, policy.name(), "encode/" + ex.name());
      if (Status s = ex.CombineFrames(int64_t(part.size()), in.data(), cond.data()); !s.ok())
        return s;
      Scatter(part, cond, cd, e);
      return Status::Ok();
    });
  }
}

void Batcher::RunGates(Policy& policy, const std::vector<Job*>& rows) {
  const size_t E = policy.num_experts();
  std::map<Job*, std::vector<std::vector<float>>> verdicts;
  for (size_t g = 0; g < policy.gates().size(); ++g) {
    Gate& gate = *policy.gates()[g];
    // Rows grouped by which experts have a condition, so a row missing an expert does not hide
    // that expert's condition from the other rows.
    std::map<std::vector<bool>, std::vector<Job*>> by_pattern;
    for (Job* j : rows) {
      if (j->failed() || !j->plan->gate_ready[g]) continue;
      std::vector<bool> pattern(E);
      for (size_t e = 0; e < E; ++e) pattern[e] = j->plan->available[e] && !j->cond[e].empty();
      by_pattern[pattern].push_back(j);
    }
    for (auto& entry : by_pattern) {  // (not a structured binding: clang 14 cannot capture one)
      const std::vector<bool>& pattern = entry.first;
      RunIsolated(entry.second, [&](const std::vector<Job*>& part) {
        std::vector<BatchRow> in;
        for (Job* j : part) in.push_back(Row(j, j->plan->gate_inputs[g]));
        InputBatch batch(gate.inputs(), in, policy.n_obs_steps());
        std::vector<std::vector<float>> conds(E);
        std::vector<const float*> ptrs(E, nullptr);
        for (size_t e = 0; gate.needs_conditions() && e < E; ++e) {
          if (!pattern[e]) continue;
          for (Job* j : part) conds[e].insert(conds[e].end(), j->cond[e].begin(), j->cond[e].end());
          ptrs[e] = conds[e].data();
        }
        std::vector<float> w(part.size() * E, 0.0f);
        metrics_->ExpertCall(policy.name(), gate.name(), "gate", int(part.size()));
        StageTimer timer(metrics_, policy.name(), "gate/" + gate.name());
        if (Status s = gate.Weights(batch.get(), ptrs.data(), w.data()); !s.ok()) return s;
        for (float v : w)
          if (!std::isfinite(v) || v < 0)
            return Internal("gate '" + gate.name() + "' returned a negative or non-finite weight");
        for (size_t k = 0; k < part.size(); ++k)
          verdicts[part[k]].emplace_back(w.begin() + long(k * E), w.begin() + long((k + 1) * E));
        return Status::Ok();
      });
    }
    int64_t lru = 0, ttl = 0;
    gate.NewEvictions(&lru, &ttl);
    if (lru > 0) metrics_->Evicted("gate_stream", "lru", int(lru));
    if (ttl > 0) metrics_->Evicted("gate_stream", "ttl", int(ttl));
  }
  for (Job* j : rows) {
    if (j->failed()) continue;
    if (Status s = ApplyGates(verdicts[j], j->plan->available, j->plan->mode, &j->plan->weights);
        !s.ok())
      j->Fail(s);
  }
}

void Batcher::EncodeJoined(std::vector<JobPtr>& jobs) {
  const auto start = Clock::now();
  std::map<Policy*, std::vector<Job*>> by_policy;
  for (JobPtr& j : jobs) {
    j->cond.assign(j->plan->policy->num_experts(), {});
    by_policy[j->plan->policy.get()].push_back(j.get());
  }
  for (auto& [policy, group] : by_policy) {
    for (size_t e = 0; e < policy->num_experts(); ++e) {
      std::vector<Job*> whole, framed;
      for (Job* j : group) {
        if (j->failed() || !j->plan->needs(e)) continue;
        if (j->plan->frame_mode[e])
          framed.push_back(j);
        else if (!j->plan->observe_only)  // a whole-history encoder waits for the request
          whole.push_back(j);
      }
      EncodeExpert(*policy, e, whole);
      if (!framed.empty()) EncodeFrames(*policy, e, framed);
    }
    std::vector<Job*> gated;
    for (Job* j : group)
      if (!j->failed() && j->plan->weights.gated && !j->plan->observe_only) gated.push_back(j);
    if (!gated.empty()) RunGates(*policy, gated);
  }
  const double encode_s = Seconds(Clock::now() - start);
  metrics_->EngineStage("encode", encode_s);
  for (JobPtr& j : jobs) {
    if (j->failed()) continue;
    j->encode_s = encode_s;
    if (j->plan->observe_only)  // its frames are in the session now: answered, no chunk
      Finish(std::move(j), Status::Ok());
    else
      StartRows(*j);
  }
  FinishFailed(jobs);
}

void StartRows(Job& j) {
  Plan& plan = *j.plan;
  const size_t n = plan.chunk_size(), E = plan.policy->num_experts();
  auto add = [&](std::unique_ptr<Sampler> sampler, uint64_t seed, bool weak) {
    SampleRow& r = j.rows.emplace_back();
    r.sampler = std::move(sampler);
    r.rng = Rng(seed);
    r.weak = weak;
    r.sampler->Start(n, r.rng);  // x_T from the request's seed (a candidate's own stream)
    r.out.assign(E, {});
    r.grad.assign(E, {});
  };
  j.rows.clear();
  add(std::move(plan.sampler), plan.seed, false);
  const RealTimePlan& rt = plan.real_time;
  // bid: the other candidates, and the weaker sampler's, each on a stream of its own.
  for (int c = 1; c < rt.candidates + rt.weak_candidates; ++c) {
    const bool weak = c >= rt.candidates;
    SamplerSpec spec = plan.sampler_spec;
    if (weak) spec.steps = rt.weak_steps;
    std::unique_ptr<Sampler> s;
    if (!Sampler::Create(plan.policy->family(), spec, 1 << 20, "sampler", &s).ok())
      Sampler::Create(plan.policy->family(), plan.sampler_spec, 1 << 20, "sampler", &s);
    add(std::move(s), plan.seed ^ (0x9E3779B97F4A7C15ull * uint64_t(c)), weak);
  }
}

}  // namespace omnid
