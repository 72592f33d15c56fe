#include "engine/engine.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "engine/observation.h"
#include "engine/rng.h"

namespace omnid {

struct Job {
  const v1::PredictRequest* req = nullptr;
  v1::PredictResponse* resp = nullptr;
  Engine::Clock::time_point received, deadline, prepared, joined;
  Engine::CancelledFn cancelled;
  Engine::DoneFn done;
  uint64_t order = 0;

  std::shared_ptr<Policy> policy;
  ObservationBundle bundle;
  std::vector<std::vector<PreparedInput>> inputs;  // per expert
  std::vector<bool> available;                     // per expert
  std::vector<PreparedInput> gate_inputs;
  bool needs_gate = false;
  std::vector<float> weights;  // per expert, final once encoded
  std::string weight_source, experiment, arm;
  std::vector<std::string> skipped;
  CompositionMode mode = CompositionMode::kConvex;
  std::unique_ptr<Scheduler> scheduler;
  uint64_t seed = 0;
  std::unique_ptr<Rng> rng;

  std::vector<std::vector<float>> cond;  // per expert, empty if not encoded
  std::vector<float> x;                  // the current sample, horizon x action_dim
  std::vector<std::vector<float>> out;   // per expert model output of the current tick
  int step = 0;
  bool failed = false;
  double preprocess_s = 0, encode_s = 0, denoise_s = 0;

  size_t chunk_size() const { return size_t(policy->horizon()) * policy->action_dim(); }
  bool uses(size_t e) const { return available[e] && weights[e] != 0.0f; }
};

namespace {

double Seconds(Engine::Clock::duration d) { return std::chrono::duration<double>(d).count(); }
int64_t Micros(double s) { return int64_t(s * 1e6); }

// Contiguous [B, ...] tensors for one plugin call, built from rows' prepared inputs.
class ObservationBatch {
 public:
  ObservationBatch(const std::vector<InputSpec>& specs,
                   const std::vector<const std::vector<PreparedInput>*>& rows,
                   const std::vector<const v1::PredictRequest*>& reqs, int n_steps) {
    const size_t B = rows.size();
    storage_f32_.resize(specs.size());
    storage_u8_.resize(specs.size());
    for (size_t i = 0; i < specs.size(); ++i) {
      const PreparedInput& first = (*rows[0])[i];
      omnid_tensor t{};
      t.name = specs[i].name.c_str();
      t.dtype = first.dtype;
      t.ndim = int32_t(first.shape.size() + 1);
      t.shape[0] = int64_t(B);
      for (size_t d = 0; d < first.shape.size() && d < 5; ++d) t.shape[d + 1] = first.shape[d];
      if (first.dtype == OMNID_DTYPE_U8) {
        auto& buf = storage_u8_[i];
        buf.reserve(first.u8.size() * B);
        for (const auto* r : rows) buf.insert(buf.end(), (*r)[i].u8.begin(), (*r)[i].u8.end());
        t.data = buf.data();
      } else {
        auto& buf = storage_f32_[i];
        buf.reserve(first.f32.size() * B);
        for (const auto* r : rows) buf.insert(buf.end(), (*r)[i].f32.begin(), (*r)[i].f32.end());
        t.data = buf.data();
      }
      tensors_.push_back(t);
    }
    for (const auto* q : reqs) {
      robot_ids_.push_back(q->robot_id().c_str());
      episode_ids_.push_back(q->episode_id().c_str());
    }
    batch_.batch = int64_t(B);
    batch_.n_steps = n_steps;
    batch_.n_inputs = int32_t(tensors_.size());
    batch_.inputs = tensors_.data();
    batch_.robot_ids = robot_ids_.data();
    batch_.episode_ids = episode_ids_.data();
  }
  const omnid_observation_batch& get() const { return batch_; }

 private:
  std::vector<std::vector<float>> storage_f32_;
  std::vector<std::vector<uint8_t>> storage_u8_;
  std::vector<omnid_tensor> tensors_;
  std::vector<const char*> robot_ids_, episode_ids_;
  omnid_observation_batch batch_{};
};

// Runs `call` on all rows at once; if that fails, on each row alone, so that one bad row fails
// only its own request. `fail` is told which rows failed and why.
template <typename Call, typename Fail>
void RunIsolated(std::vector<Job*> rows, Call call, Fail fail) {
  if (rows.empty()) return;
  Status s = call(rows);
  if (s.ok()) return;
  if (rows.size() == 1) {
    fail(rows[0], s);
    return;
  }
  for (Job* j : rows) {
    std::vector<Job*> one{j};
    Status s1 = call(one);
    if (!s1.ok()) fail(j, s1);
  }
}

Status SamplerFrom(const Policy& p, const v1::PredictRequest& r, const LimitsConfig& limits,
                   std::unique_ptr<Scheduler>* out) {
  SamplerKind kind = p.sampler_kind();
  int steps = p.config().sampler.steps;
  float eta = p.config().sampler.eta;
  if (r.has_sampler()) {
    const auto& s = r.sampler();
    if (s.kind() == "ddpm") kind = SamplerKind::kDdpm;
    else if (s.kind() == "ddim") kind = SamplerKind::kDdim;
    else if (!s.kind().empty())
      return InvalidArgument("sampler.kind: expected \"ddpm\" or \"ddim\", got \"" + s.kind() + "\"");
    if (s.steps() != 0) {
      if (int64_t(s.steps()) > limits.max_sampler_steps)
        return InvalidArgument("sampler.steps: " + std::to_string(s.steps()) +
                               " exceeds limits.max_sampler_steps (" +
                               std::to_string(limits.max_sampler_steps) + ")");
      steps = int(s.steps());
    } else if (!s.kind().empty() && kind != p.sampler_kind()) {
      // Switching kind without steps: DDPM defaults to every train timestep.
      steps = kind == SamplerKind::kDdpm ? p.schedule().num_train_timesteps : p.config().sampler.steps;
    }
    if (s.eta() != 0.0f) eta = s.eta();
  }
  return Scheduler::Create(p.schedule(), kind, steps, eta, out);
}

}  // namespace

Engine::Engine(const BatchingConfig& batching, const LimitsConfig& limits, const ThreadsConfig& threads,
               Metrics* metrics)
    : batching_(batching),
      limits_(limits),
      encode_stage_(batching.enabled && threads.encode > 0),
      metrics_(metrics) {
  for (int i = 0; i < std::max(1, threads.preprocess); ++i)
    preprocess_threads_.emplace_back([this] { PreprocessLoop(); });
  if (encode_stage_) {
    for (int i = 0; i < threads.encode; ++i) encode_threads_.emplace_back([this] { EncodeLoop(); });
  }
  if (batching.enabled) {
    for (int i = 1; i < threads.engine; ++i) tick_threads_.emplace_back([this] { TickWorkerLoop(); });
  }
  engine_thread_ = std::thread([this] { EngineLoop(); });
}

Engine::~Engine() { Stop(); }

void Engine::SetPolicies(std::map<std::string, std::shared_ptr<Policy>> policies) {
  std::lock_guard<std::mutex> lock(policies_mu_);
  policies_ = std::move(policies);
  ready_ = true;
}

void Engine::SetArmResolver(ArmResolver resolver) {
  std::lock_guard<std::mutex> lock(policies_mu_);
  arm_resolver_ = std::move(resolver);
}

std::shared_ptr<Policy> Engine::FindPolicy(const std::string& name) const {
  std::lock_guard<std::mutex> lock(policies_mu_);
  auto it = policies_.find(name);
  return it == policies_.end() ? nullptr : it->second;
}

std::vector<std::string> Engine::PolicyNames() const {
  std::lock_guard<std::mutex> lock(policies_mu_);
  std::vector<std::string> out;
  for (const auto& kv : policies_) out.push_back(kv.first);
  return out;
}

void Engine::Submit(const v1::PredictRequest* request, v1::PredictResponse* response,
                    Clock::time_point deadline, CancelledFn cancelled, DoneFn done) {
  bool ready;
  {
    std::lock_guard<std::mutex> lock(policies_mu_);
    ready = ready_;
  }
  if (!ready) {
    done(Status(StatusCode::kUnavailable, "policies are still loading"));
    return;
  }
  std::shared_ptr<Policy> policy = FindPolicy(request->policy());
  if (policy == nullptr) {
    metrics_->RequestDone(request->policy().empty() ? "(none)" : "(unknown)", "NOT_FOUND", nullptr);
    done(NotFound("policy: no policy named '" + request->policy() + "'"));
    return;
  }
  if (inflight_.fetch_add(1) >= limits_.max_inflight) {
    inflight_.fetch_sub(1);
    metrics_->RequestDone(policy->name(), "RESOURCE_EXHAUSTED", nullptr);
    done(Status(StatusCode::kResourceExhausted,
                "server busy: " + std::to_string(limits_.max_inflight) +
                    " requests in flight (limits.max_inflight)"));
    return;
  }
  metrics_->InflightAdd(1);
  auto* job = new Job();
  job->req = request;
  job->resp = response;
  job->received = Clock::now();
  job->deadline = deadline;
  job->cancelled = std::move(cancelled);
  job->done = std::move(done);
  job->policy = std::move(policy);
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (!stopping_) {
      preprocess_queue_.push_back(job);
      ++preparing_;
      job = nullptr;
    }
  }
  if (job != nullptr) {
    Finish(job, Status(StatusCode::kUnavailable, "server is shutting down"));
    return;
  }
  preprocess_cv_.notify_one();
}

void Engine::Stop() {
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

void Engine::PreprocessLoop() {
  for (;;) {
    Job* job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      preprocess_cv_.wait(lock, [&] { return stopping_ || !preprocess_queue_.empty(); });
      if (preprocess_queue_.empty()) return;  // stopping
      job = preprocess_queue_.front();
      preprocess_queue_.pop_front();
      if (stopping_) {
        --preparing_;
        lock.unlock();
        Finish(job, Status(StatusCode::kUnavailable, "server is shutting down"));
        continue;
      }
    }
    const auto start = Clock::now();
    Status s;
    if (job->cancelled && job->cancelled()) {
      s = Status(StatusCode::kCancelled, "cancelled by the client");
    } else if (start > job->deadline) {
      s = Status(StatusCode::kDeadlineExceeded, "deadline exceeded before preprocessing");
    } else {
      s = Prepare(*job);
    }
    job->prepared = Clock::now();
    job->preprocess_s = Seconds(job->prepared - start);
    {
      std::lock_guard<std::mutex> lock(mu_);
      // The next stage may have drained its queue and returned already: fail here instead.
      if (s.ok() && stopping_) s = Status(StatusCode::kUnavailable, "server is shutting down");
      if (s.ok()) {
        job->order = next_order_++;
        if (encode_stage_) {
          encode_queue_.push_back(job);  // still counted in preparing_ until encoded
        } else {
          --preparing_;
          ready_queue_.push_back(job);
        }
      } else {
        --preparing_;
      }
    }
    if (!s.ok()) Finish(job, s);
    if (s.ok() && encode_stage_) encode_cv_.notify_one();
    else engine_cv_.notify_one();
  }
}

namespace {
// Higher priority first, then arrival order.
void SortByPriority(std::vector<Job*>* jobs) {
  std::stable_sort(jobs->begin(), jobs->end(), [](const Job* a, const Job* b) {
    if (a->req->priority() != b->req->priority()) return a->req->priority() > b->req->priority();
    return a->order < b->order;
  });
}
}  // namespace

void Engine::EncodeLoop() {
  for (;;) {
    std::vector<Job*> batch;
    {
      std::unique_lock<std::mutex> lock(mu_);
      encode_cv_.wait(lock, [&] { return stopping_ || !encode_queue_.empty(); });
      if (stopping_) {
        std::vector<Job*> left = std::move(encode_queue_);
        encode_queue_.clear();
        preparing_ -= int(left.size());
        lock.unlock();
        for (Job* j : left) Finish(j, Status(StatusCode::kUnavailable, "server is shutting down"));
        return;
      }
      SortByPriority(&encode_queue_);
      const size_t take = std::min(size_t(batching_.max_batch), encode_queue_.size());
      batch.assign(encode_queue_.begin(), encode_queue_.begin() + long(take));
      encode_queue_.erase(encode_queue_.begin(), encode_queue_.begin() + long(take));
    }
    const int taken = int(batch.size());
    EncodeJoined(batch);  // finishes and deletes the rows that failed
    bool stopped;
    {
      std::lock_guard<std::mutex> lock(mu_);
      preparing_ -= taken;
      stopped = stopping_;  // then the engine loop may have drained its queue and returned
      if (!stopped) ready_queue_.insert(ready_queue_.end(), batch.begin(), batch.end());
    }
    if (stopped) {
      for (Job* j : batch) Finish(j, Status(StatusCode::kUnavailable, "server is shutting down"));
      continue;
    }
    engine_cv_.notify_one();
  }
}

Status Engine::Prepare(Job& job) {
  const v1::PredictRequest& r = *job.req;
  const Policy& p = *job.policy;
  const size_t size = r.ByteSizeLong();
  if (int64_t(size) > limits_.max_request_bytes)
    return InvalidArgument("request: " + std::to_string(size) + " bytes exceed limits.max_request_bytes (" +
                           std::to_string(limits_.max_request_bytes) + ")");

  // Cheap checks first: composition, sampler, weights, profile.
  switch (r.composition()) {
    case v1::COMPOSITION_MODE_UNSPECIFIED: job.mode = p.composition(); break;
    case v1::COMPOSITION_MODE_CONVEX: job.mode = CompositionMode::kConvex; break;
    case v1::COMPOSITION_MODE_LINEAR: job.mode = CompositionMode::kLinear; break;
    case v1::COMPOSITION_MODE_L2: job.mode = CompositionMode::kL2; break;
    default:
      return InvalidArgument("composition: unknown mode " + std::to_string(int(r.composition())));
  }
  if (Status s = SamplerFrom(p, r, limits_, &job.scheduler); !s.ok()) {
    if (s.message().rfind("sampler", 0) == 0) return s;
    return InvalidArgument("sampler: " + s.message());
  }
  job.seed = r.has_seed() ? r.seed() : std::random_device{}() * 0x100000001ull + std::random_device{}();
  job.rng = std::make_unique<Rng>(job.seed);

  const size_t E = p.num_experts();
  std::vector<float> weights;
  if (!r.weights().empty()) {
    std::map<std::string, float> named(r.weights().begin(), r.weights().end());
    if (Status s = WeightsFromMap(p, named, job.mode, "weights", &weights); !s.ok()) return s;
    job.weight_source = "request";
  }
  if (weights.empty() && (!r.experiment().empty() || !p.config().default_experiment.empty())) {
    ArmResolver resolver;
    {
      std::lock_guard<std::mutex> lock(policies_mu_);
      resolver = arm_resolver_;
    }
    if (!resolver) {
      if (!r.experiment().empty())
        return NotFound("experiment: no experiment named '" + r.experiment() + "'");
    } else {
      bool in_arm = false;
      if (Status s = resolver(p, r, &in_arm, &weights, &job.experiment, &job.arm); !s.ok()) return s;
      if (in_arm && !weights.empty()) job.weight_source = "experiment";
    }
  }
  if (weights.empty() && p.gate() != nullptr) {
    job.needs_gate = true;
    job.weight_source = "gate";
  }
  if (weights.empty() && !job.needs_gate && !r.profile().empty()) {
    auto it = p.profiles().find(r.profile());
    if (it == p.profiles().end()) {
      std::string list;
      for (const auto& kv : p.profiles()) list += (list.empty() ? "" : ", ") + kv.first;
      return InvalidArgument("profile: policy '" + p.name() + "' has no profile '" + r.profile() +
                             "' (profiles: " + (list.empty() ? "none" : list) + ")");
    }
    weights = it->second;
    job.weight_source = "profile";
  }
  if (weights.empty() && !job.needs_gate) {
    weights = p.default_weights();
    job.weight_source = "default";
  }
  if (job.mode != CompositionMode::kLinear) {
    for (size_t e = 0; e < weights.size(); ++e) {
      if (weights[e] < 0)
        return InvalidArgument("composition: " + std::string(CompositionModeName(job.mode)) +
                               " needs non-negative weights, but the " + job.weight_source +
                               " weight of '" + p.expert(e).name() + "' is " +
                               std::to_string(weights[e]));
    }
  }

  // Decode and prepare each expert's inputs once for the whole request.
  ObservationExpectations expect;
  expect.n_steps = p.n_obs_steps();
  expect.proprio_dim = p.proprio_dim();
  if (Status s = DecodeObservations(r.observations(), expect, limits_, &job.bundle); !s.ok()) return s;
  job.bundle.seed = job.seed;
  job.inputs.resize(E);
  job.available.assign(E, false);
  for (size_t e = 0; e < E; ++e) {
    std::string missing;
    const Expert& ex = p.expert(e);
    if (Status s = PrepareInputs(ex.spec().inputs, job.bundle, ex.name(), &job.inputs[e], &missing); !s.ok())
      return s;
    job.available[e] = missing.empty();
    if (!missing.empty()) job.skipped.push_back(ex.name() + ": " + missing);
  }
  if (job.needs_gate) {
    std::string missing;
    if (Status s = PrepareInputs(p.gate()->inputs(), job.bundle, p.gate()->name(), &job.gate_inputs, &missing);
        !s.ok())
      return s;
    if (!missing.empty()) {
      // The gate cannot see what it needs: fall back to the profile or the defaults.
      job.needs_gate = false;
      weights = p.default_weights();
      job.weight_source = "default";
      if (!r.profile().empty() && p.profiles().count(r.profile())) {
        weights = p.profiles().at(r.profile());
        job.weight_source = "profile";
      }
    }
  }
  if (!job.needs_gate) {
    if (Status s = RenormalizeAvailable(job.mode, job.available, &weights); !s.ok())
      return InvalidArgument("observations: " + s.message() + " (skipped: " +
                             std::to_string(job.skipped.size()) + " experts)");
    job.weights = std::move(weights);
  } else {
    // Until the gate speaks, every available expert is encoded.
    job.weights.assign(E, 1.0f);
  }
  return Status::Ok();
}

void Engine::EngineLoop() {
  std::vector<Job*> active;
  for (;;) {
    std::vector<Job*> joined;
    {
      std::unique_lock<std::mutex> lock(mu_);
      engine_cv_.wait(lock, [&] { return stopping_ || !ready_queue_.empty() || !active.empty(); });
      if (stopping_) {
        std::vector<Job*> left = std::move(ready_queue_);
        ready_queue_.clear();
        lock.unlock();
        for (Job* j : left) Finish(j, Status(StatusCode::kUnavailable, "server is shutting down"));
        for (Job* j : active) Finish(j, Status(StatusCode::kUnavailable, "server is shutting down"));
        return;
      }
      const size_t max_batch = size_t(batching_.max_batch);
      if (active.empty() && batching_.enabled && batching_.max_delay_us > 0 &&
          ready_queue_.size() < max_batch) {
        // An idle engine waits briefly for requests still being prepared, so that a burst
        // starts as one batch; a lone request does not wait.
        engine_cv_.wait_for(lock, std::chrono::microseconds(batching_.max_delay_us), [&] {
          return stopping_ || ready_queue_.size() >= max_batch || preparing_ == 0;
        });
      }
      const size_t capacity = batching_.enabled ? (active.size() < max_batch ? max_batch - active.size() : 0)
                                                : (active.empty() ? 1 : 0);
      if (capacity > 0 && !ready_queue_.empty()) {
        SortByPriority(&ready_queue_);
        const size_t take = std::min(capacity, ready_queue_.size());
        joined.assign(ready_queue_.begin(), ready_queue_.begin() + long(take));
        ready_queue_.erase(ready_queue_.begin(), ready_queue_.begin() + long(take));
      }
    }
    if (!joined.empty()) {
      if (!encode_stage_) EncodeJoined(joined);
      const auto now = Clock::now();
      for (Job* j : joined) {
        j->joined = now;
        active.push_back(j);
      }
    }
    if (!active.empty()) Tick(active);
  }
}

void Engine::EncodeJoined(std::vector<Job*>& joined) {
  const auto start = Clock::now();
  auto fail = [this](Job* j, const Status& s) {
    if (!j->failed) {
      j->failed = true;
      Finish(j, s);
    }
  };
  // Group by policy, then by expert.
  std::map<Policy*, std::vector<Job*>> by_policy;
  for (Job* j : joined) by_policy[j->policy.get()].push_back(j);
  for (auto& [policy, jobs] : by_policy) {
    const size_t E = policy->num_experts();
    const bool gate_needs_conds = policy->gate() != nullptr && policy->gate()->needs_conditions();
    for (size_t e = 0; e < E; ++e) {
      Expert& ex = policy->expert(e);
      std::vector<Job*> rows;
      for (Job* j : jobs) {
        j->cond.resize(E);
        const bool need = j->available[e] && (j->needs_gate ? gate_needs_conds || j->weights[e] != 0 : j->weights[e] != 0);
        if (!j->failed && need) rows.push_back(j);
      }
      for (size_t begin = 0; begin < rows.size(); begin += size_t(batching_.max_batch)) {
        std::vector<Job*> chunk(rows.begin() + long(begin),
                                rows.begin() + long(std::min(rows.size(), begin + size_t(batching_.max_batch))));
        RunIsolated(
            chunk,
            [&](const std::vector<Job*>& part) {
              std::vector<const std::vector<PreparedInput>*> in;
              std::vector<const v1::PredictRequest*> reqs;
              for (Job* j : part) {
                in.push_back(&j->inputs[e]);
                reqs.push_back(j->req);
              }
              ObservationBatch batch(ex.spec().inputs, in, reqs, policy->n_obs_steps());
              const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
              std::vector<float> cond(part.size() * cd);
              metrics_->ExpertCall(policy->name(), ex.name(), "encode", int(part.size()));
              if (Status s = ex.Encode(batch.get(), cond.data()); !s.ok()) return s;
              for (size_t k = 0; k < part.size(); ++k)
                part[k]->cond[e].assign(cond.begin() + long(k * cd), cond.begin() + long((k + 1) * cd));
              return Status::Ok();
            },
            fail);
      }
    }
    // Gate: weights per row from its inputs (and the conditions), then renormalized. Rows are
    // grouped by which experts have a condition, so a row missing an expert does not hide that
    // expert's condition from the other rows.
    if (policy->gate() != nullptr) {
      std::map<std::vector<bool>, std::vector<Job*>> by_pattern;
      for (Job* j : jobs) {
        if (j->failed || !j->needs_gate) continue;
        std::vector<bool> pattern(E);
        for (size_t e = 0; e < E; ++e) pattern[e] = j->available[e] && !j->cond[e].empty();
        by_pattern[pattern].push_back(j);
      }
      for (auto& [pattern, rows] : by_pattern) {
        RunIsolated(
          rows,
          [&](const std::vector<Job*>& part) {
            std::vector<const std::vector<PreparedInput>*> in;
            std::vector<const v1::PredictRequest*> reqs;
            for (Job* j : part) {
              in.push_back(&j->gate_inputs);
              reqs.push_back(j->req);
            }
            ObservationBatch batch(policy->gate()->inputs(), in, reqs, policy->n_obs_steps());
            std::vector<std::vector<float>> conds(E);
            std::vector<const float*> cond_ptrs(E, nullptr);
            if (gate_needs_conds) {
              for (size_t e = 0; e < E; ++e) {
                bool all = true;
                for (Job* j : part) all = all && j->available[e] && !j->cond[e].empty();
                if (!all) continue;
                for (Job* j : part) conds[e].insert(conds[e].end(), j->cond[e].begin(), j->cond[e].end());
                cond_ptrs[e] = conds[e].data();
              }
            }
            std::vector<float> w(part.size() * E, 0.0f);
            metrics_->ExpertCall(policy->name(), policy->gate()->name(), "gate", int(part.size()));
            if (Status s = policy->gate()->Weights(batch.get(), cond_ptrs.data(), w.data()); !s.ok()) return s;
            for (size_t k = 0; k < part.size(); ++k) {
              std::vector<float> row(w.begin() + long(k * E), w.begin() + long((k + 1) * E));
              for (float& v : row) {
                if (!std::isfinite(v) || v < 0) return Internal("gate '" + policy->gate()->name() + "' returned a negative or non-finite weight");
              }
              if (Status s = RenormalizeAvailable(CompositionMode::kConvex, part[k]->available, &row); !s.ok())
                return Internal("gate '" + policy->gate()->name() + "': " + s.message());
              part[k]->weights = std::move(row);
            }
            return Status::Ok();
          },
          fail);
      }
    }
  }
  const double encode_s = Seconds(Clock::now() - start);
  metrics_->EngineStage("encode", encode_s);
  for (Job* j : joined) {
    if (j->failed) continue;
    j->encode_s = encode_s;
    j->x.resize(j->chunk_size());
    j->rng->FillNormal(j->x.data(), j->x.size());  // x_T ~ N(0, I) from the request's seed
    j->out.assign(j->policy->num_experts(), {});
  }
  joined.erase(std::remove_if(joined.begin(), joined.end(), [](Job* j) {
                 const bool failed = j->failed;
                 if (failed) delete j;
                 return failed;
               }),
               joined.end());
}

void Engine::Tick(std::vector<Job*>& active) {
  const auto start = Clock::now();
  // Requests whose client gave up leave before any work is spent on them.
  for (Job*& j : active) {
    if (j->cancelled && j->cancelled()) {
      Finish(j, Status(StatusCode::kCancelled, "cancelled by the client"));
      j = nullptr;
    } else if (start > j->deadline) {
      Finish(j, Status(StatusCode::kDeadlineExceeded,
                       "deadline exceeded after " + std::to_string(j->step) + " of " +
                           std::to_string(j->scheduler->num_steps()) + " denoising steps"));
      j = nullptr;
    }
  }
  active.erase(std::remove(active.begin(), active.end(), nullptr), active.end());
  if (active.empty()) return;
  metrics_->EngineRows(int(active.size()));

  // Failures are collected and applied after every call of the tick, so that calls of different
  // experts can run in parallel on the tick workers.
  std::mutex failures_mu;
  std::vector<std::pair<Job*, Status>> failures;
  auto fail = [&](Job* j, const Status& s) {
    std::lock_guard<std::mutex> lock(failures_mu);
    failures.emplace_back(j, s);
  };
  std::map<std::pair<Policy*, size_t>, std::vector<Job*>> groups;
  for (Job* j : active) {
    for (size_t e = 0; e < j->policy->num_experts(); ++e) {
      if (j->uses(e)) groups[{j->policy.get(), e}].push_back(j);
    }
  }
  std::vector<std::function<void()>> tasks;
  for (auto& [key, rows] : groups) {
    Policy* policy = key.first;
    const size_t e = key.second;
    for (size_t begin = 0; begin < rows.size(); begin += size_t(batching_.max_batch)) {
      std::vector<Job*> chunk(rows.begin() + long(begin),
                              rows.begin() + long(std::min(rows.size(), begin + size_t(batching_.max_batch))));
      tasks.emplace_back([this, policy, e, chunk = std::move(chunk), &fail] {
        Expert& ex = policy->expert(e);
        const size_t n = size_t(policy->horizon()) * policy->action_dim();
        const size_t cd = size_t(std::max(ex.spec().cond_dim, 0));
        RunIsolated(
            chunk,
            [&](const std::vector<Job*>& part) {
              const size_t B = part.size();
              std::vector<float> x(B * n), cond(B * cd), out(B * n);
              std::vector<int64_t> t(B);
              for (size_t k = 0; k < B; ++k) {
                std::copy(part[k]->x.begin(), part[k]->x.end(), x.begin() + long(k * n));
                std::copy(part[k]->cond[e].begin(), part[k]->cond[e].end(), cond.begin() + long(k * cd));
                t[k] = part[k]->scheduler->timesteps()[size_t(part[k]->step)];
              }
              metrics_->ExpertCall(policy->name(), ex.name(), "predict", int(B));
              if (Status s = ex.Predict(int64_t(B), x.data(), t.data(), cond.data(), out.data()); !s.ok())
                return s;
              for (size_t k = 0; k < B; ++k) {
                for (size_t i = 0; i < n; ++i) {
                  if (!std::isfinite(out[k * n + i]))
                    return Internal("expert '" + ex.name() + "' predicted a non-finite value");
                }
                part[k]->out[e].assign(out.begin() + long(k * n), out.begin() + long((k + 1) * n));
              }
              return Status::Ok();
            },
            fail);
      });
    }
  }
  RunTickTasks(tasks);
  for (auto& [j, s] : failures) {
    if (!j->failed) {
      j->failed = true;
      Finish(j, s);
    }
  }
  const double tick_s = Seconds(Clock::now() - start);
  metrics_->EngineStage("denoise", tick_s);
  for (Job*& j : active) {
    if (j->failed) {
      delete j;
      j = nullptr;
      continue;
    }
    const size_t n = j->chunk_size();
    std::vector<const float*> outs(j->policy->num_experts(), nullptr);
    for (size_t e = 0; e < outs.size(); ++e) {
      if (j->uses(e)) outs[e] = j->out[e].data();
    }
    std::vector<float> composed(n);
    Compose(j->mode, outs, j->weights, n, composed.data());
    j->scheduler->Step(j->step, composed.data(), j->x.data(), n, *j->rng);
    j->denoise_s += tick_s;
    if (++j->step == j->scheduler->num_steps()) {
      Finish(j, Status::Ok());
      j = nullptr;
    }
  }
  active.erase(std::remove(active.begin(), active.end(), nullptr), active.end());
}

void Engine::RunTickTasks(const std::vector<std::function<void()>>& tasks) {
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

void Engine::TickWorkerLoop() {
  std::unique_lock<std::mutex> lock(tick_mu_);
  for (;;) {
    tick_cv_.wait(lock, [&] { return tick_stop_ || (tick_tasks_ != nullptr && tick_next_ < tick_tasks_->size()); });
    if (tick_stop_) return;
    const auto* tasks = tick_tasks_;
    const size_t i = tick_next_++;
    lock.unlock();
    (*tasks)[i]();
    lock.lock();
    if (--tick_pending_ == 0) tick_done_cv_.notify_all();
  }
}

void Engine::Finish(Job* job, const Status& status) {
  const auto now = Clock::now();
  RequestTimings t;
  t.total_s = Seconds(now - job->received);
  t.preprocess_s = job->preprocess_s;
  t.encode_s = job->encode_s;
  t.denoise_s = job->denoise_s;
  t.queue_s = std::max(0.0, t.total_s - t.preprocess_s - t.encode_s - t.denoise_s);
  if (status.ok()) {
    const Policy& p = *job->policy;
    v1::PredictResponse& r = *job->resp;
    std::vector<float> chunk = job->x;
    p.Unnormalize(chunk.data());
    r.mutable_actions()->Assign(chunk.begin(), chunk.end());
    r.set_horizon(uint32_t(p.horizon()));
    r.set_action_dim(uint32_t(p.action_dim()));
    r.set_n_action_steps(uint32_t(p.n_action_steps()));
    r.set_dt(p.dt());
    for (size_t e = 0; e < p.num_experts(); ++e)
      (*r.mutable_applied_weights())[p.expert(e).name()] = job->weights[e];
    for (const auto& s : job->skipped) r.add_skipped_experts(s.substr(0, s.find(':')));
    r.set_experiment(job->experiment);
    r.set_arm(job->arm);
    r.set_seed(job->seed);
    r.set_weight_source(job->weight_source);
    r.set_policy(p.name());
    r.set_robot_id(job->req->robot_id());
    r.set_episode_id(job->req->episode_id());
    auto* tm = r.mutable_timings();
    tm->set_queue_us(Micros(t.queue_s));
    tm->set_preprocess_us(Micros(t.preprocess_s));
    tm->set_encode_us(Micros(t.encode_s));
    tm->set_denoise_us(Micros(t.denoise_s));
    tm->set_total_us(Micros(t.total_s));
  }
  metrics_->RequestDone(job->policy->name(), status.code_name(), status.ok() ? &t : nullptr);
  metrics_->InflightAdd(-1);
  inflight_.fetch_sub(1);
  DoneFn done = std::move(job->done);
  if (!job->failed) delete job;  // failed jobs are deleted by the loop that owns them
  done(status);
}

}  // namespace omnid
