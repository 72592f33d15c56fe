// ServerState: the server's loaded generation (policies, models and experiments) and how it is
// rebuilt. Load builds a generation beside the current one; Install swaps it in atomically, so a
// request planned on the old generation finishes on it. A generation that fails to load leaves
// the current one serving. The outcome store is opened once and shared by every generation.
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "config/server_config.h"
#include "engine/batcher.h"
#include "experiment/experiment.h"
#include "experiment/outcome_store.h"
#include "metrics/metrics.h"
#include "service/policy_service.h"

namespace omnid {

// Runs ReportOutcome's durable writes on its own thread, off the gRPC callback threads.
class OutcomeWriter {
 public:
  OutcomeWriter();
  ~OutcomeWriter();
  void Post(std::function<void()> task);

 private:
  void Loop();
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> tasks_;
  bool stop_ = false;
  std::thread thread_;
};

class ServerState {
 public:
  ServerState(ServerConfig config, std::string config_path, Metrics* metrics, Batcher* batcher);

  // Opens the outcome store (once) and loads generation 1.
  Status Start();
  // Rereads the configuration file, loads the next generation and installs it. On failure the
  // current generation keeps serving and the status says why.
  Status Reload();
  // Reload on the state's own thread (never a gRPC callback thread); done(status, generation).
  void ReloadAsync(const std::string& who, std::function<void(const Status&, uint64_t)> done);
  uint64_t generation_id() const;
  // The experiment handlers for PolicyService, bound to whatever generation is current.
  ExperimentHandlers Handlers();
  const ServerConfig& config() const { return config_; }
  // Called with false while a new generation warms up (service/warmup.h) and true when it
  // serves: the server's readiness.
  void SetReadiness(std::function<void(bool)> ready) { ready_ = std::move(ready); }
  // Warms up the generation serving now (at start), then declares the server ready.
  Status WarmUpCurrent();
  std::shared_ptr<ExperimentRegistry> experiments() const;

 private:
  struct Loaded {
    std::shared_ptr<Generation> generation;
    std::shared_ptr<ExperimentRegistry> experiments;
  };
  Status Load(const ServerConfig& config, uint64_t id, Loaded* out);

  void WarmUp(std::shared_ptr<const Generation> generation);
  ServerConfig config_;
  const std::string config_path_;
  std::function<void(bool)> ready_;
  Metrics* metrics_;
  Batcher* batcher_;
  std::shared_ptr<OutcomeStore> store_;
  mutable std::mutex mu_;
  std::mutex reload_mu_;  // one reload at a time
  Loaded current_;
  OutcomeWriter writer_;
  OutcomeWriter control_;  // reloads
};

}  // namespace omnid
