// Job: one request on its way through the batcher. A job has one owner at a time (the queue it
// waits in, or the stage that works on it), held as a JobPtr; stages call plugins with plain
// pointers to the jobs they own and finish the failed ones afterwards.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"
#include "engine/planner.h"
#include "engine/request.h"
#include "engine/rng.h"

namespace omnid {

using Clock = std::chrono::steady_clock;

// A duration in seconds (for metrics).
inline double Seconds(Clock::duration d) {
  return std::chrono::duration<double>(d).count();
}
using DoneFn = std::function<void(const Status&, PredictResult&&)>;
using CancelledFn = std::function<bool()>;

// One chunk being sampled. A request has one row; a bid request one per candidate (and per weak
// candidate), all sampled as rows of the same batches.
struct SampleRow {
  std::unique_ptr<Sampler> sampler;
  Rng rng{0};
  bool weak = false;                     // bid: a candidate of the weaker sampler
  std::vector<std::vector<float>> out;   // per expert model output of the current tick
  std::vector<std::vector<float>> grad;  // rtc: per expert vjp of the current tick
  std::vector<float> x0, cotangent;      // rtc: the denoised estimate and W (Y - x0)
};

struct Job {
  PredictInput input;  // until planned
  std::shared_ptr<const Generation> generation;
  std::unique_ptr<Plan> plan;
  Clock::time_point received, deadline;
  CancelledFn cancelled;
  DoneFn done;
  uint64_t order = 0;
  int32_t priority = 0;
  int64_t bytes = 0;  // counted against limits.max_queued_bytes until answered
  std::string policy_label;

  std::vector<std::vector<float>> cond;  // per expert; empty if not encoded
  std::vector<SampleRow> rows;           // from the encode stage on (rows[0]: the plain chunk)
  Status failure;  // set when a call fails for this row (under fail_mu: tick tasks run in parallel)
  mutable std::mutex fail_mu;
  double preprocess_s = 0, encode_s = 0, denoise_s = 0;

  bool failed() const {
    std::lock_guard<std::mutex> lock(fail_mu);
    return !failure.ok();
  }
  void Fail(const Status& s) {
    std::lock_guard<std::mutex> lock(fail_mu);
    if (failure.ok()) failure = s;
  }
  // Expert e runs in the denoising loop for this job.
  bool uses(size_t e) const { return plan->available[e] && plan->weights.weights[e] != 0.0f; }
};

using JobPtr = std::unique_ptr<Job>;

// Builds the job's rows from its plan and starts their samplers (encode_stage.cc).
void StartRows(Job& j);

// Runs `call` on all rows at once; if that fails, on each row alone, so that one bad row fails
// only its own request (omnid_plugin.h: a plugin may see a row twice).
template <typename Call>
void RunIsolated(const std::vector<Job*>& rows, Call call) {
  if (rows.empty()) return;
  Status s = call(rows);
  if (s.ok()) return;
  if (rows.size() == 1) {
    rows[0]->Fail(s);
    return;
  }
  for (Job* j : rows) {
    Status s1 = call(std::vector<Job*>{j});
    if (!s1.ok()) j->Fail(s1);
  }
}

// Splits rows into chunks of at most max_batch.
inline std::vector<std::vector<Job*>> Chunks(const std::vector<Job*>& rows, size_t max_batch) {
  std::vector<std::vector<Job*>> out;
  for (size_t b = 0; b < rows.size(); b += max_batch)
    out.emplace_back(rows.begin() + long(b),
                     rows.begin() + long(std::min(rows.size(), b + max_batch)));
  return out;
}

}  // namespace omnid
