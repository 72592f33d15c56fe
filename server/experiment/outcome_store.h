// OutcomeStore: episode assignments and outcomes of experiments in SQLite (WAL, synchronous FULL).
// A call that returned Ok has been committed: it survives a SIGKILL of the server.
// Thread safety: all methods are thread-safe (one connection behind a mutex).
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"

struct sqlite3;

namespace omnid {

struct StoredAssignment {
  std::string experiment, robot_id, episode_id, arm;
};

struct StoredOutcome {
  std::string experiment, robot_id, episode_id, arm;
  bool success = false;
  double reward = 0;
};

class OutcomeStore {
 public:
  ~OutcomeStore();
  // ":memory:" keeps everything in memory.
  static Status Open(const std::string& path, std::unique_ptr<OutcomeStore>* out);

  // Records an episode's arm; a second call for the same episode keeps the first arm.
  Status Assign(const StoredAssignment& a);
  // Records an outcome once per episode; *duplicate is true (and nothing changes) on a repeat.
  Status Record(const StoredOutcome& o, const std::string& metrics_json, bool* duplicate);
  Status LoadAssignments(const std::string& experiment, std::vector<StoredAssignment>* out);
  Status LoadOutcomes(const std::string& experiment, std::vector<StoredOutcome>* out);

 private:
  OutcomeStore() = default;
  Status Exec(const std::string& sql);
  sqlite3* db_ = nullptr;
  std::mutex mu_;
};

}  // namespace omnid
