#include "service/server_state.h"

#include <iostream>

#include "service/warmup.h"

namespace omnid {

OutcomeWriter::OutcomeWriter() : thread_([this] { Loop(); }) {}

OutcomeWriter::~OutcomeWriter() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void OutcomeWriter::Post(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    tasks_.push_back(std::move(task));
  }
  cv_.notify_one();
}

void OutcomeWriter::Loop() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stop_ || !tasks_.empty(); });
      if (tasks_.empty()) return;  // stopping, and everything posted has run
      task = std::move(tasks_.front());
      tasks_.pop_front();
    }
    task();
  }
}

ServerState::ServerState(ServerConfig config, std::string config_path, Metrics* metrics,
                         Batcher* batcher)
    : config_(std::move(config)),
      config_path_(std::move(config_path)),
      metrics_(metrics),
      batcher_(batcher) {}

Status ServerState::Load(const ServerConfig& config, uint64_t id, Loaded* out) {
  auto gen = std::make_shared<Generation>();
  gen->id = id;
  for (const auto& pc : config.policies) {
    std::shared_ptr<Policy> p;
    const RobotStateLimits state_limits{config.limits.max_sessions, config.limits.session_idle_s};
    if (Status s = Policy::Load(pc, config.plugin_dirs, &p, state_limits); !s.ok())
      return Status(s.code(), "cannot load policy from " + pc.file + ": " + s.message());
    if (gen->policies.count(p->name()))
      return InvalidArgument(pc.file + ": policy '" + p->name() + "' is defined twice");
    gen->policies[p->name()] = std::move(p);
  }
  std::unique_ptr<ExperimentRegistry> reg;
  ExperimentLimits limits;
  limits.max_episodes = size_t(config.limits.max_episodes);
  limits.episode_idle_s = config.limits.episode_idle_s;
  limits.refresh_s = config.outcomes.refresh_s;
  if (Status s = ExperimentRegistry::Create(config.experiment_files, store_, gen->policies,
                                            metrics_, &reg, limits);
      !s.ok())
    return Status(s.code(), "cannot load experiments: " + s.message());
  std::shared_ptr<ExperimentRegistry> experiments(std::move(reg));
  if (!config.experiment_files.empty()) {
    gen->arms = [experiments](const Policy& p, const std::string& e, const std::string& robot,
                              const std::string& episode, ArmChoice* arm) {
      return experiments->ResolveArm(p, e, robot, episode, arm);
    };
  }
  out->generation = std::move(gen);
  out->experiments = std::move(experiments);
  return Status::Ok();
}

Status ServerState::Start() {
  if (!config_.experiment_files.empty()) {
    std::unique_ptr<OutcomeStore> store;
    OutcomesConfig oc = config_.outcomes;
    oc.module_dirs = config_.plugin_dirs;
    if (Status s = OutcomeStore::Open(oc, &store); !s.ok()) return s;
    store_ = std::move(store);
  }
  Loaded loaded;
  if (Status s = Load(config_, 1, &loaded); !s.ok()) return s;
  {
    std::lock_guard<std::mutex> lock(mu_);
    current_ = loaded;
  }
  batcher_->SetGeneration(loaded.generation);
  metrics_->PoliciesLoaded(int(loaded.generation->policies.size()));
  metrics_->ConfigGeneration(1);
  return Status::Ok();
}

Status ServerState::Reload() {
  std::lock_guard<std::mutex> reload(reload_mu_);
  ServerConfig next;
  Status s = LoadServerConfig(config_path_, &next);
  Loaded loaded;
  if (s.ok()) {
    // What the command line overrode stays overridden; listeners, threads and limits stay.
    next.listen = config_.listen;
    next.metrics_listen = config_.metrics_listen;
    next.plugin_dirs = config_.plugin_dirs;
    next.batching = config_.batching;
    next.threads = config_.threads;
    next.limits = config_.limits;
    if (!next.experiment_files.empty() && store_ == nullptr)
      s = Status(StatusCode::kFailedPrecondition,
                 "experiments were added, but the server started without "
                 "any: restart it to open the outcome store");
  }
  if (s.ok()) s = Load(next, generation_id() + 1, &loaded);
  metrics_->ReloadDone(s.ok());
  if (!s.ok()) return s;
  WarmUp(loaded.generation);  // the current generation serves meanwhile
  {
    std::lock_guard<std::mutex> lock(mu_);
    current_ = loaded;
    config_.policies = next.policies;
    config_.experiment_files = next.experiment_files;
  }
  batcher_->SetGeneration(loaded.generation);
  if (ready_) ready_(true);
  metrics_->PoliciesLoaded(int(loaded.generation->policies.size()));
  metrics_->ConfigGeneration(loaded.generation->id);
  return Status::Ok();
}

void ServerState::WarmUp(std::shared_ptr<const Generation> generation) {
  if (!config_.warmup) return;
  if (ready_) ready_(false);
  double seconds = 0;
  const Status s = omnid::WarmUp(*batcher_, generation, config_.batching.max_batch, &seconds);
  if (s.ok())
    std::cout << "omnid-server: generation " << generation->id << " warmed up in "
              << int(seconds * 1000) << " ms" << std::endl;
  else
    std::cerr << "omnid-server: " << s.message() << std::endl;
}

Status ServerState::WarmUpCurrent() {
  std::shared_ptr<Generation> gen;
  {
    std::lock_guard<std::mutex> lock(mu_);
    gen = current_.generation;
  }
  WarmUp(gen);
  if (ready_) ready_(true);
  return Status::Ok();
}

void ServerState::ReloadAsync(const std::string& who,
                              std::function<void(const Status&, uint64_t)> done) {
  control_.Post([this, who, done = std::move(done)] {
    const Status s = Reload();
    if (s.ok())
      std::cout << "omnid-server: reloaded (asked by " << who << "), generation " << generation_id()
                << std::endl;
    else
      std::cerr << "omnid-server: reload asked by " << who << " failed, generation "
                << generation_id() << " keeps serving: " << s.message() << std::endl;
    done(s, generation_id());
  });
}

uint64_t ServerState::generation_id() const {
  std::lock_guard<std::mutex> lock(mu_);
  return current_.generation ? current_.generation->id : 0;
}

std::shared_ptr<ExperimentRegistry> ServerState::experiments() const {
  std::lock_guard<std::mutex> lock(mu_);
  return current_.experiments;
}

ExperimentHandlers ServerState::Handlers() {
  ExperimentHandlers h;
  if (store_ == nullptr) return h;
  h.report = [this](OutcomeReport r, std::function<void(Status, const OutcomeAck&)> done) {
    std::shared_ptr<ExperimentRegistry> reg = experiments();
    writer_.Post([reg, r = std::move(r), done = std::move(done)] {
      OutcomeAck ack;
      const Status s = reg->ReportOutcome(r, &ack);
      done(s, ack);
    });
  };
  h.get = [this](const std::string& name, ExperimentSummary* out) {
    return experiments()->GetExperiment(name, out);
  };
  h.latency = [this](const std::string& e, const std::string& a, double ms) {
    experiments()->RecordLatency(e, a, ms);
  };
  return h;
}

}  // namespace omnid
