// Batcher: runs planned requests with step-level continuous batching. Threads, queues and ticks
// only; what a request means is the planner's (planner.h) and what a call returns the sampler's.
//
// A request is planned (validated, decoded, its inputs prepared) on a preprocess thread
// (threads.preprocess). Planned requests are encoded in batches per expert and gated on the
// encode stage (threads.encode), so encoding overlaps the denoising of the requests already in
// flight; then they join the engine loop. Each engine tick (1) every expert runs once on all
// in-flight rows that use it, whatever their noise level, sampler or weights (with threads.engine
// > 1, different experts' calls run in parallel), and (2) each request composes and advances its
// sampler. Requests leave when done, cancelled or past their deadline. With batching off, one
// request at a time is encoded and denoised on the engine thread, as servers without batching
// work. A request's result depends only on the request and its seed: batching never changes it.
//
// Admission: at most limits.max_inflight requests, and at most limits.max_queued_bytes of their
// wire bytes, from arrival to answer; beyond either, RESOURCE_EXHAUSTED at once.
//
// Thread safety: Submit may be called from any thread; `done` callbacks run on batcher threads.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "config/server_config.h"
#include "engine/generation.h"
#include "engine/job.h"
#include "metrics/metrics.h"

namespace omnid {

struct FramePlan;  // encode_stage.cc

class Batcher {
 public:
  Batcher(const BatchingConfig& batching, const LimitsConfig& limits, const ThreadsConfig& threads,
          Metrics* metrics);
  ~Batcher();

  // Installs a generation of policies; requests submitted from now on are planned against it,
  // those already submitted finish on theirs. Until the first, Submit answers UNAVAILABLE.
  void SetGeneration(std::shared_ptr<const Generation> generation);
  std::shared_ptr<const Generation> generation() const;

  // Runs the request; `done` is called exactly once, with the result when the status is OK.
  // `deadline` is the client's (steady clock), `cancelled` is polled.
  void Submit(PredictInput input, Clock::time_point deadline, CancelledFn cancelled, DoneFn done);
  // The same on a given generation (warming a new one up before it serves).
  void SubmitOn(std::shared_ptr<const Generation> generation, PredictInput input,
                Clock::time_point deadline, CancelledFn cancelled, DoneFn done);

  // Stops taking work, fails queued work with UNAVAILABLE and joins the threads. Call after the
  // RPC server has drained.
  void Stop();

  int inflight() const { return inflight_.load(); }

 private:
  void PreprocessLoop();
  void EncodeLoop();
  void EngineLoop();
  void TickWorkerLoop();
  // Runs tasks on the tick workers and the calling thread; returns when all are done.
  void RunTickTasks(const std::vector<std::function<void()>>& tasks);
  void Preprocess(Job& job);
  // encode_stage.cc: encodes and gates the joined jobs, starts their samplers; finishes the
  // failed ones and removes them from `jobs`.
  void EncodeJoined(std::vector<JobPtr>& jobs);
  void EncodeExpert(Policy& policy, size_t e, const std::vector<Job*>& rows);
  void EncodeFrames(Policy& policy, size_t e, const std::vector<Job*>& rows);
  void EncodeMissingFrames(Policy& policy, size_t e, FramePlan& plan);
  void RunGates(Policy& policy, const std::vector<Job*>& rows);
  // tick.cc: one denoising step of every active job.
  void Tick(std::vector<JobPtr>& active);
  bool ComposeRows(std::vector<JobPtr>& active,
                   std::vector<std::vector<std::vector<float>>>* composed);
  void PredictGroup(Policy& policy, size_t e, const std::vector<Job*>& rows);
  // rtc: expert e's vector-Jacobian products for the guided rows of `jobs`.
  void VjpGroup(Policy& policy, size_t e, const std::vector<Job*>& jobs);
  // Runs fn(policy, e, jobs) for every expert group of `active` (jobs filtered by `want`) on the
  // tick workers, in chunks of batching.max_batch.
  void RunExpertGroups(std::vector<JobPtr>& active,
                       const std::function<bool(const Job&, size_t)>& want,
                       void (Batcher::*fn)(Policy&, size_t, const std::vector<Job*>&));
  void Finish(JobPtr job, const Status& status);
  // Finishes and removes the failed jobs of `jobs`.
  void FinishFailed(std::vector<JobPtr>& jobs);
  void JoinReady(std::vector<JobPtr>& active);

  const BatchingConfig batching_;
  const LimitsConfig limits_;
  const bool encode_stage_;  // batching on and threads.encode > 0
  Metrics* metrics_;

  mutable std::mutex generation_mu_;
  std::shared_ptr<const Generation> generation_;

  std::mutex mu_;
  std::condition_variable preprocess_cv_, engine_cv_, encode_cv_;
  std::deque<JobPtr> preprocess_queue_;
  std::vector<JobPtr> encode_queue_;  // planned, waiting for the encode stage
  std::vector<JobPtr>
      ready_queue_;          // planned (and encoded, with the encode stage), waiting to join
  int preparing_ = 0;        // submitted and not yet ready to join (or failed)
  uint64_t next_order_ = 0;  // arrival order among equal priorities
  bool stopping_ = false;
  std::atomic<int> inflight_{0};
  std::atomic<int64_t> queued_bytes_{0};

  std::vector<std::thread> preprocess_threads_, encode_threads_;
  std::thread engine_thread_;

  std::mutex tick_mu_;
  std::condition_variable tick_cv_, tick_done_cv_;
  const std::vector<std::function<void()>>* tick_tasks_ = nullptr;
  size_t tick_next_ = 0, tick_pending_ = 0;
  bool tick_stop_ = false;
  std::vector<std::thread> tick_threads_;
};

}  // namespace omnid
