// Experiments: A/B tests of expert weightings, per policy and per episode.
//
// An Experiment splits a policy's traffic between arms (each arm: weights, a profile, or the
// policy's gate). Assignment is `sticky` (a stable FNV-1a hash of the experiment's salt and the
// robot id: the same robot gets the same arm on every replica and across restarts) or
// `per_episode` (the hash also covers the episode id). In `thompson` and `epsilon_greedy` modes a
// new episode's arm is chosen by the bandit from the recorded outcomes (never mid-episode), with a
// minimum exploration share per arm. Episode assignments and outcomes live in an OutcomeStore
// (SQLite); on start every experiment's state is rebuilt from it.
//
// Thread safety: all public methods are thread-safe.
#pragma once

#include <chrono>
#include <deque>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"
#include "engine/generation.h"
#include "engine/policy.h"
#include "engine/weights.h"
#include "experiment/experiment_types.h"
#include "experiment/outcome_store.h"
#include "metrics/metrics.h"

namespace omnid {

enum class AssignmentKind { kSticky, kPerEpisode };
enum class BanditMode { kFixed, kThompson, kEpsilonGreedy };

struct ArmConfig {
  std::string name;
  WeightMap weights;  // one of weights, profile, gate
  std::string profile;
  bool gate = false;
  double split = 0;  // percent
};

struct ExperimentConfig {
  std::string file;
  std::string name, policy, salt;
  std::vector<ArmConfig> arms;  // arms[0] is the control unless `control` names another
  std::string control;
  AssignmentKind assignment = AssignmentKind::kSticky;
  BanditMode mode = BanditMode::kFixed;
  double epsilon = 0.1;
  double min_exploration = 0.05;  // bandits: each arm keeps at least this share of new episodes
};

Status LoadExperimentConfig(const std::string& path, ExperimentConfig* out);

// FNV-1a 64 of the bytes: stable across processes, machines and versions.
uint64_t StableHash(const std::string& s);

// Per-arm figures the bandit reads.
struct ArmStats {
  int64_t episodes = 0, successes = 0;
  double reward_sum = 0;
  int64_t assigned = 0;  // episodes assigned to this arm
};

// The bandit's choice for a new episode, from a uniform stream `u` (deterministic in tests).
int ChooseArm(BanditMode mode, const std::vector<ArmStats>& stats, double epsilon,
              double min_exploration, std::mt19937_64& rng);

// How many episodes' arms an experiment keeps in memory (the store has them all), and how stale
// its view of a shared store's outcomes may get.
struct ExperimentLimits {
  size_t max_episodes = 100000;
  double episode_idle_s = 86400;
  double refresh_s = 1.0;  // a shared store's totals are read at most this long ago
};

class Experiment {
 public:
  Experiment(ExperimentConfig config, std::shared_ptr<Policy> policy, ExperimentLimits limits = {},
             Metrics* metrics = nullptr);

  const ExperimentConfig& config() const { return config_; }
  // Validates the arms against the policy (experts, profiles, gate).
  Status Validate() const;

  // The arm of this request's episode: the cached one, else the store's, else a new assignment
  // (fixed split: a stable hash; bandits: drawn from the store's totals), stored first-writer-wins.
  // The store is read and written outside the experiment's lock, so a slow store delays only the
  // robots whose episodes it is assigning, not the others' cached arms.
  Status Assign(const std::string& robot_id, const std::string& episode_id, OutcomeStore* store,
                int* arm);
  // Weights (expert order) for an arm; empty for a gate arm.
  std::vector<float> ArmWeights(int arm) const;
  void RecordLatency(int arm, double ms);
  Status Report(const OutcomeReport& r, OutcomeStore* store, OutcomeAck* out, int* arm);
  // Reads every arm's totals from the store (every replica's outcomes).
  Status Refresh(OutcomeStore* store);
  ExperimentSummary Summary() const;
  int ArmIndex(const std::string& name) const;
  size_t cached_episodes() const;
  // This replica's new assignments since it started (time since the epoch in seconds, arm
  // index), the latest kHistory of them: the status page's traffic share over time.
  std::vector<std::pair<double, int>> AssignmentHistory() const;
  static constexpr size_t kHistory = 20000;

 private:
  using Key = std::pair<std::string, std::string>;  // (robot, episode)
  struct Cached {
    Key key;
    int arm;
    std::chrono::steady_clock::time_point used;
  };
  bool CachedArm(const Key& key, int* arm);
  void Remember(const Key& key, int arm);
  void EvictIdle(std::chrono::steady_clock::time_point now);
  int ChooseNew(const std::string& robot_id, const std::string& episode_id);
  void ApplyTotals(const std::map<std::string, ArmTotals>& totals);

  ExperimentConfig config_;
  std::shared_ptr<Policy> policy_;
  ExperimentLimits limits_;
  Metrics* metrics_;
  std::vector<std::vector<float>> arm_weights_;
  int control_ = 0;
  mutable std::mutex mu_;
  std::vector<ArmStats> stats_;
  std::chrono::steady_clock::time_point refreshed_{};
  std::list<Cached> lru_;  // most recently used first
  std::map<Key, std::list<Cached>::iterator> index_;
  std::vector<std::vector<double>> latency_ms_;  // recent per-arm latencies (this replica's)
  std::vector<size_t> latency_next_;
  std::deque<std::pair<double, int>> history_;
  std::mt19937_64 rng_;
};

class ExperimentRegistry {
 public:
  // Loads every experiment file against the loaded policies; their state is rebuilt from the
  // store (shared by every generation of a server, and by replicas on a shared database).
  static Status Create(const std::vector<std::string>& files, std::shared_ptr<OutcomeStore> store,
                       const std::map<std::string, std::shared_ptr<Policy>>& policies,
                       Metrics* metrics, std::unique_ptr<ExperimentRegistry>* out,
                       ExperimentLimits limits = {});

  // The engine's arm resolver: `experiment`, else the policy's default experiment.
  Status ResolveArm(const Policy& policy, const std::string& experiment,
                    const std::string& robot_id, const std::string& episode_id, ArmChoice* out);
  void RecordLatency(const std::string& experiment, const std::string& arm, double ms);
  Status ReportOutcome(const OutcomeReport& r, OutcomeAck* out);
  // Every arm's figures after reading every replica's outcomes from the store.
  Status GetExperiment(const std::string& name, ExperimentSummary* out);
  std::vector<std::string> Names() const;
  // An experiment's assignment history on this replica (Experiment::AssignmentHistory), with its
  // arms' names in index order; false when there is no such experiment.
  bool History(const std::string& name, std::vector<std::string>* arms,
               std::vector<std::pair<double, int>>* history) const;

 private:
  std::map<std::string, std::unique_ptr<Experiment>> experiments_;
  std::shared_ptr<OutcomeStore> store_;
  Metrics* metrics_ = nullptr;
};

}  // namespace omnid
