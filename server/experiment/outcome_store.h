// OutcomeStore: where experiments keep episode assignments and outcomes, durably: an outcome is
// acknowledged only once committed (it survives a SIGKILL of the server). Two backends:
//
//   sqlite    one server (WAL, synchronous FULL); the embedded default
//   postgres  a fleet of replicas on one shared database (libpqxx): an episode is assigned and
//             counted once wherever it is reported, and every replica reads every outcome
//
// Assignments follow "first writer wins": Assign stores the arm unless the episode has one and
// returns the arm actually stored, so replicas (and a server that evicted its cache) agree.
// Thread safety: all methods are thread-safe.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "config/server_config.h"

namespace omnid {

struct StoredAssignment {
  std::string experiment, robot_id, episode_id, arm;
};

struct StoredOutcome {
  std::string experiment, robot_id, episode_id, arm;
  bool success = false;
  double reward = 0;
};

// One arm's totals over the whole store (every replica's reports).
struct ArmTotals {
  int64_t assigned = 0, episodes = 0, successes = 0;
  double reward_sum = 0;
};

class OutcomeStore {
 public:
  virtual ~OutcomeStore() = default;
  // sqlite at config.path ("" or ":memory:" = in memory), or postgres at config.dsn.
  static Status Open(const OutcomesConfig& config, std::unique_ptr<OutcomeStore>* out);
  // The SQLite store at `path` (tests).
  static Status OpenSqlite(const std::string& path, std::unique_ptr<OutcomeStore>* out);

  // Records the episode's arm unless it already has one; *stored is the arm it has now.
  virtual Status Assign(const StoredAssignment& a, std::string* stored) = 0;
  // The episode's arm, or "" when it has none.
  virtual Status Lookup(const std::string& experiment, const std::string& robot_id,
                        const std::string& episode_id, std::string* arm) = 0;
  // Records an outcome once per episode; *duplicate is true (and nothing changes) on a repeat.
  virtual Status Record(const StoredOutcome& o, const std::string& metrics_json,
                        bool* duplicate) = 0;
  // Per arm name: assignments and outcomes of the experiment.
  virtual Status Totals(const std::string& experiment, std::map<std::string, ArmTotals>* out) = 0;
  // Whether other processes write to it too (their outcomes appear between reads).
  virtual bool shared() const = 0;
};

}  // namespace omnid
