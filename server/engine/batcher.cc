#include "engine/batcher.h"

#include <algorithm>

#include "engine/result.h"

namespace omnid {
namespace {

Status ShuttingDown() {
  return Status(StatusCode::kUnavailable, "server is shutting down");
}

// Higher priority first, then arrival order.
void SortByPriority(std::vector<JobPtr>* jobs) {
  std::stable_sort(jobs->begin(), jobs->end(), [](const JobPtr& a, const JobPtr& b) {
    if (a->priority != b->priority) return a->priority > b->priority;
    return a->order < b->order;
  });
}

// Moves the first `n` jobs of `from` to the end of `to`.
void TakeFront(std::vector<JobPtr>* from, size_t n, std::vector<JobPtr>* to) {
  n = std::min(n, from->size());
  for (size_t i = 0; i < n; ++i) to->push_back(std::move((*from)[i]));
  from->erase(from->begin(), from->begin() + long(n));
}

}  // namespace

Batcher::Batcher(const BatchingConfig& batching, const LimitsConfig& limits,
                 const ThreadsConfig& threads, Metrics* metrics)
    : batching_(batching),
      limits_(limits),
      encode_stage_(batching.enabled && threads.encode > 0),
      metrics_(metrics) {
  for (int i = 0; i < std::max(1, threads.preprocess); ++i)
    preprocess_threads_.emplace_back([this] { PreprocessLoop(); });
  if (encode_stage_)
    for (int i = 0; i < threads.encode; ++i) encode_threads_.emplace_back([this] { EncodeLoop(); });
  if (batching.enabled)
    for (int i = 1; i < threads.engine; ++i)
      tick_threads_.emplace_back([this] { TickWorkerLoop(); });
  engine_thread_ = std::thread([this] { EngineLoop(); });
}

Batcher::~Batcher() {
  Stop();
}

void Batcher::SetGeneration(std::shared_ptr<const Generation> generation) {
  std::lock_guard<std::mutex> lock(generation_mu_);
  generation_ = std::move(generation);
}

std::shared_ptr<const Generation> Batcher::generation() const {
  std::lock_guard<std::mutex> lock(generation_mu_);
  return generation_;
}

void Batcher::Submit(PredictInput input, Clock::time_point deadline, CancelledFn cancelled,
                     DoneFn done) {
  SubmitOn(generation(), std::move(input), deadline, std::move(cancelled), std::move(done));
}

void Batcher::SubmitOn(std::shared_ptr<const Generation> gen, PredictInput input,
                       Clock::time_point deadline, CancelledFn cancelled, DoneFn done) {
  if (gen == nullptr)
    return done(Status(StatusCode::kUnavailable, "policies are still loading"), {});
  metrics_->RobotSeen(input.robot_id, input.policy, input.session != nullptr);
  auto refuse = [&](const std::string& label, const Status& s) {
    metrics_->RequestDone(label, s.code_name(), nullptr);
    metrics_->RequestError(label, s.code_name(), s.message());
    done(s, {});
  };
  if (input.resolved == nullptr) input.resolved = gen->Find(input.policy);
  const std::string label = input.resolved != nullptr ? input.policy
                            : input.policy.empty()    ? "(none)"
                                                      : "(unknown)";
  if (input.resolved == nullptr) return refuse(label, NoSuchPolicy(input.policy));
  const int64_t bytes = input.size_bytes;
  if (inflight_.fetch_add(1) >= limits_.max_inflight) {
    inflight_.fetch_sub(1);
    return refuse(label, Status(StatusCode::kResourceExhausted,
                                "server busy: " + std::to_string(limits_.max_inflight) +
                                    " requests in flight (limits.max_inflight)"));
  }
  if (queued_bytes_.fetch_add(bytes) + bytes > limits_.max_queued_bytes) {
    queued_bytes_.fetch_sub(bytes);
    inflight_.fetch_sub(1);
    return refuse(label, Status(StatusCode::kResourceExhausted,
                                "server busy: queued requests hold more than "
                                "limits.max_queued_bytes (" +
                                    std::to_string(limits_.max_queued_bytes) + ")"));
  }
  metrics_->InflightAdd(1);
  auto job = std::make_unique<Job>();
  job->input = std::move(input);
  job->generation = std::move(gen);
  job->received = Clock::now();
  job->deadline = deadline;
  job->cancelled = std::move(cancelled);
  job->done = std::move(done);
  job->priority = job->input.priority;
  job->bytes = bytes;
  job->policy_label = label;
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (!stopping_) {
      job->order = next_order_++;
      preprocess_queue_.push_back(std::move(job));
      ++preparing_;
    }
  }
  if (job != nullptr) return Finish(std::move(job), ShuttingDown());
  preprocess_cv_.notify_one();
}

void Batcher::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return;
    stopping_ = true;
  }
  preprocess_cv_.notify_all();
  encode_cv_.notify_all();
  engine_cv_.notify_all();
  for (auto& t : preprocess_threads_) t.join();
  for (auto& t : encode_threads_) t.join();
  if (engine_thread_.joinable()) engine_thread_.join();
  {
    std::lock_guard<std::mutex> lock(tick_mu_);
    tick_stop_ = true;
  }
  tick_cv_.notify_all();
  for (auto& t : tick_threads_) t.join();
}

void Batcher::Preprocess(Job& job) {
  const auto start = Clock::now();
  Status s;
  if (job.cancelled && job.cancelled()) {
    s = Status(StatusCode::kCancelled, "cancelled by the client");
  } else if (start > job.deadline) {
    s = Status(StatusCode::kDeadlineExceeded, "deadline exceeded before preprocessing");
  } else {
    auto plan = std::make_unique<Plan>();
    s = MakePlan(job.input, job.generation, limits_, plan.get());
    if (s.ok()) {
      const PreparationCounts& c = plan->preparation;
      metrics_->Preparation(c.decoded, c.resized, c.unprojected, c.reused_frames);
      const std::string& name = plan->policy->name();
      metrics_->StageTime(name, "decode", c.decode_s);
      metrics_->StageTime(name, "prepare", c.prepare_s);
      metrics_->StageTime(name, "plan",
                          std::max(0.0, Seconds(Clock::now() - start) - c.decode_s - c.prepare_s));
      job.plan = std::move(plan);
    }
  }
  job.input.observations.clear();  // the plan holds what the experts read
  job.preprocess_s = Seconds(Clock::now() - start);
  if (!s.ok()) job.Fail(s);
}

void Batcher::PreprocessLoop() {
  for (;;) {
    JobPtr job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      preprocess_cv_.wait(lock, [&] { return stopping_ || !preprocess_queue_.empty(); });
      if (preprocess_queue_.empty()) return;  // stopping
      job = std::move(preprocess_queue_.front());
      preprocess_queue_.pop_front();
      if (stopping_) {
        --preparing_;
        lock.unlock();
        Finish(std::move(job), ShuttingDown());
        continue;
      }
    }
    Preprocess(*job);
    bool to_encode = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      // The next stage may have drained its queue and returned already: fail here instead.
      if (stopping_) job->Fail(ShuttingDown());
      if (!job->failed()) {
        to_encode = encode_stage_;
        (encode_stage_ ? encode_queue_ : ready_queue_).push_back(std::move(job));
        if (!encode_stage_) --preparing_;
      } else {
        --preparing_;
      }
    }
    if (job != nullptr) {
      const Status failure = job->failure;
      Finish(std::move(job), failure);
    }
    if (to_encode)
      encode_cv_.notify_one();
    else
      engine_cv_.notify_one();
  }
}

void Batcher::EncodeLoop() {
  for (;;) {
    std::vector<JobPtr> batch;
    {
      std::unique_lock<std::mutex> lock(mu_);
      encode_cv_.wait(lock, [&] { return stopping_ || !encode_queue_.empty(); });
      if (stopping_) {
        std::vector<JobPtr> left = std::move(encode_queue_);
        encode_queue_.clear();
        preparing_ -= int(left.size());
        lock.unlock();
        for (JobPtr& j : left) Finish(std::move(j), ShuttingDown());
        return;
      }
      SortByPriority(&encode_queue_);
      TakeFront(&encode_queue_, size_t(batching_.max_batch), &batch);
    }
    const int taken = int(batch.size());
    EncodeJoined(batch);  // finishes and removes the rows that failed
    bool stopped;
    {
      std::lock_guard<std::mutex> lock(mu_);
      preparing_ -= taken;
      stopped = stopping_;  // then the engine loop may have drained its queue and returned
      if (!stopped)
        for (JobPtr& j : batch) ready_queue_.push_back(std::move(j));
    }
    if (stopped) {
      for (JobPtr& j : batch) Finish(std::move(j), ShuttingDown());
      continue;
    }
    engine_cv_.notify_one();
  }
}

void Batcher::JoinReady(std::vector<JobPtr>& active) {
  std::vector<JobPtr> joined;
  {
    std::unique_lock<std::mutex> lock(mu_);
    const size_t max_batch = size_t(batching_.max_batch);
    if (active.empty() && batching_.enabled && batching_.max_delay_us > 0 &&
        ready_queue_.size() < max_batch) {
      // An idle engine waits briefly for requests still being prepared, so that a burst starts
      // as one batch; a lone request does not wait.
      engine_cv_.wait_for(lock, std::chrono::microseconds(batching_.max_delay_us), [&] {
        return stopping_ || ready_queue_.size() >= max_batch || preparing_ == 0;
      });
    }
    const size_t capacity = batching_.enabled
                                ? (active.size() < max_batch ? max_batch - active.size() : 0)
                                : (active.empty() ? 1 : 0);
    if (capacity > 0 && !ready_queue_.empty()) {
      SortByPriority(&ready_queue_);
      TakeFront(&ready_queue_, capacity, &joined);
    }
  }
  if (joined.empty()) return;
  if (!encode_stage_) EncodeJoined(joined);
  for (JobPtr& j : joined) active.push_back(std::move(j));
}

void Batcher::EngineLoop() {
  std::vector<JobPtr> active;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      engine_cv_.wait(lock, [&] { return stopping_ || !ready_queue_.empty() || !active.empty(); });
      if (stopping_) {
        std::vector<JobPtr> left = std::move(ready_queue_);
        ready_queue_.clear();
        lock.unlock();
        for (JobPtr& j : left) Finish(std::move(j), ShuttingDown());
        for (JobPtr& j : active) Finish(std::move(j), ShuttingDown());
        return;
      }
    }
    JoinReady(active);
    if (!active.empty()) Tick(active);
  }
}

void Batcher::RunTickTasks(const std::vector<std::function<void()>>& tasks) {
  if (tick_threads_.empty() || tasks.size() <= 1) {
    for (const auto& t : tasks) t();
    return;
  }
  std::unique_lock<std::mutex> lock(tick_mu_);
  tick_tasks_ = &tasks;
  tick_next_ = 0;
  tick_pending_ = tasks.size();
  tick_cv_.notify_all();
  while (tick_next_ < tasks.size()) {
    const size_t i = tick_next_++;
    lock.unlock();
    tasks[i]();
    lock.lock();
    --tick_pending_;
  }
  tick_done_cv_.wait(lock, [&] { return tick_pending_ == 0; });
  tick_tasks_ = nullptr;
}

void Batcher::TickWorkerLoop() {
  std::unique_lock<std::mutex> lock(tick_mu_);
  for (;;) {
    tick_cv_.wait(lock, [&] {
      return tick_stop_ || (tick_tasks_ != nullptr && tick_next_ < tick_tasks_->size());
    });
    if (tick_stop_) return;
    const auto* tasks = tick_tasks_;
    const size_t i = tick_next_++;
    lock.unlock();
    (*tasks)[i]();
    lock.lock();
    if (--tick_pending_ == 0) tick_done_cv_.notify_all();
  }
}

void Batcher::FinishFailed(std::vector<JobPtr>& jobs) {
  for (JobPtr& j : jobs) {
    if (j == nullptr || !j->failed()) continue;  // (null: answered already)
    const Status failure = j->failure;
    Finish(std::move(j), failure);
  }
  jobs.erase(std::remove(jobs.begin(), jobs.end(), nullptr), jobs.end());
}

void Batcher::Finish(JobPtr job, const Status& status) {
  RequestTimings t;
  t.total_s = Seconds(Clock::now() - job->received);
  t.preprocess_s = job->preprocess_s;
  t.encode_s = job->encode_s;
  t.denoise_s = job->denoise_s;
  t.queue_s = std::max(0.0, t.total_s - t.preprocess_s - t.encode_s - t.denoise_s);
  PredictResult r;
  const bool chunk = status.ok() && !job->input.observe_only;
  if (chunk) {
    const auto t0 = Clock::now();
    AssembleResult(*job->plan, job->rows, &r);
    r.timings = t;
    metrics_->StageTime(r.policy, "result", Seconds(Clock::now() - t0));
  } else if (status.ok()) {  // observe-only: no chunk, and not in the latency histograms
    r.policy = job->plan->policy->name();
    r.robot_id = job->plan->robot_id;
    r.episode_id = job->plan->episode_id;
    r.timings = t;
  }
  metrics_->RequestDone(job->policy_label, status.code_name(), chunk ? &t : nullptr);
  if (!status.ok()) metrics_->RequestError(job->policy_label, status.code_name(), status.message());
  metrics_->InflightAdd(-1);
  inflight_.fetch_sub(1);
  queued_bytes_.fetch_sub(job->bytes);
  DoneFn done = std::move(job->done);
  job.reset();  // release the plan (and its generation) before answering
  done(status, std::move(r));
}

}  // namespace omnid
