// Engine: runs Predict requests with step-level continuous batching.
//
// A request is validated and decoded on a preprocess thread (threads.preprocess). Prepared
// requests are encoded in batches per expert and gated on the encode stage (threads.encode), so
// encoding overlaps the denoising of the requests already in flight; then they join the engine
// loop. Each engine tick (1) every expert runs once on all in-flight rows that use it, whatever
// their timestep, sampler or weights (with threads.engine > 1, different experts' calls run in
// parallel), and (2) each request's composer and scheduler step. Requests leave when done,
// cancelled or past their deadline. With batching off, one request at a time is encoded and
// denoised on the engine thread, as servers without batching work. A request's result depends
// only on the request and its seed: batching never changes it (plugins treat rows independently).
//
// Thread safety: Submit may be called from any thread; `done` callbacks run on engine threads.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/policy.h"
#include "metrics/metrics.h"
#include "omnid/v1/policy.pb.h"

namespace omnid {

struct Job;

// Chooses an experiment arm's weights for a request (the A/B layer). Returns false when the
// request is not in an experiment; fills weights (expert order), experiment and arm names.
using ArmResolver = std::function<Status(const Policy&, const v1::PredictRequest&, bool* in_arm,
                                         std::vector<float>* weights, std::string* experiment,
                                         std::string* arm)>;

class Engine {
 public:
  using Clock = std::chrono::steady_clock;
  using DoneFn = std::function<void(const Status&)>;
  using CancelledFn = std::function<bool()>;

  Engine(const BatchingConfig& batching, const LimitsConfig& limits, const ThreadsConfig& threads,
         Metrics* metrics);
  ~Engine();

  // Installs the loaded policies; until then Submit answers UNAVAILABLE.
  void SetPolicies(std::map<std::string, std::shared_ptr<Policy>> policies);
  void SetArmResolver(ArmResolver resolver);
  std::shared_ptr<Policy> FindPolicy(const std::string& name) const;
  std::vector<std::string> PolicyNames() const;

  // Runs `request` and fills `response`; both must stay alive until `done` is called, which
  // happens exactly once. `deadline` is the client's (steady clock), `cancelled` is polled.
  void Submit(const v1::PredictRequest* request, v1::PredictResponse* response,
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
  // Runs tasks[0..n) on the tick workers and the calling thread; returns when all are done.
  void RunTickTasks(const std::vector<std::function<void()>>& tasks);
  Status Prepare(Job& job);
  void EncodeJoined(std::vector<Job*>& joined);
  void Tick(std::vector<Job*>& active);
  void Finish(Job* job, const Status& status);

  const BatchingConfig batching_;
  const LimitsConfig limits_;
  const bool encode_stage_;  // batching on and threads.encode > 0
  Metrics* metrics_;

  mutable std::mutex policies_mu_;
  std::map<std::string, std::shared_ptr<Policy>> policies_;
  bool ready_ = false;
  ArmResolver arm_resolver_;

  std::mutex mu_;
  std::condition_variable preprocess_cv_, engine_cv_;
  std::condition_variable encode_cv_;
  std::deque<Job*> preprocess_queue_;
  std::vector<Job*> encode_queue_;  // prepared, waiting for the encode stage
  std::vector<Job*> ready_queue_;   // prepared (and encoded, with the encode stage), waiting to join
  int preparing_ = 0;               // submitted and not yet ready to join (or failed)
  uint64_t next_order_ = 0;        // arrival order among equal priorities
  bool stopping_ = false;
  std::atomic<int> inflight_{0};

  std::vector<std::thread> preprocess_threads_, encode_threads_;
  std::thread engine_thread_;

  // Tick workers: run one tick's per-expert calls in parallel (threads.engine - 1 of them).
  std::mutex tick_mu_;
  std::condition_variable tick_cv_, tick_done_cv_;
  const std::vector<std::function<void()>>* tick_tasks_ = nullptr;
  size_t tick_next_ = 0, tick_pending_ = 0;
  bool tick_stop_ = false;
  std::vector<std::thread> tick_threads_;
};

}  // namespace omnid
