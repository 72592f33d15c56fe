// The PostgreSQL outcome store (libpqxx): the shared store of a fleet of replicas. Built as its own
// module (libomnid_outcomes_postgres.so) that the server opens only when server.yaml asks for
// postgres: linked in, libpqxx's thread-local storage (with libpq's, krb5's, ...) takes static TLS
// from every thread's stack, and the metrics endpoint's small threads overflowed theirs. Every
// write is one transaction committed before the call returns (synchronous_commit is PostgreSQL's
// default, so an acknowledged outcome survives the replica and the database server's crash).
// Assignments and outcomes are keyed by (experiment, robot_id, episode_id): INSERT ... ON CONFLICT
// DO NOTHING makes an episode's first arm and first outcome the ones every replica sees.
#include <chrono>
#include <mutex>
#include <pqxx/pqxx>
#include <thread>

#include "experiment/outcome_store.h"

namespace omnid {
namespace {

class PostgresStore final : public OutcomeStore {
 public:
  explicit PostgresStore(std::string dsn) : dsn_(std::move(dsn)) {}
  Status Open();
  Status Assign(const StoredAssignment& a, std::string* stored) override;
  Status Lookup(const std::string& experiment, const std::string& robot_id,
                const std::string& episode_id, std::string* arm) override;
  Status Record(const StoredOutcome& o, const std::string& metrics_json, bool* duplicate) override;
  Status Totals(const std::string& experiment, std::map<std::string, ArmTotals>* out) override;
  bool shared() const override { return true; }

 private:
  // Runs fn(work) in a transaction on the connection, reconnecting once if it was lost.
  template <typename Fn>
  Status Run(const char* what, Fn&& fn) {
    std::lock_guard<std::mutex> lock(mu_);
    for (int attempt = 0;; ++attempt) {
      try {
        if (!conn_ || !conn_->is_open()) conn_ = std::make_unique<pqxx::connection>(dsn_);
        pqxx::work w(*conn_);
        fn(w);
        w.commit();
        return Status::Ok();
      } catch (const pqxx::broken_connection& e) {
        conn_.reset();
        if (attempt >= 1)
          return Status(StatusCode::kUnavailable,
                        std::string("outcomes database: ") + what + ": " + e.what());
      } catch (const std::exception& e) {
        return Internal(std::string("outcomes database: ") + what + ": " + e.what());
      }
    }
  }

  const std::string dsn_;
  std::mutex mu_;
  std::unique_ptr<pqxx::connection> conn_;
};

Status PostgresStore::Open() {
  // Replicas starting together race on CREATE TABLE IF NOT EXISTS (a unique violation on the
  // catalog): retry a few times.
  Status s;
  for (int i = 0; i < 5; ++i) {
    s = Run("create tables", [](pqxx::work& w) {
      w.exec(
          "CREATE TABLE IF NOT EXISTS omnid_assignments (experiment TEXT NOT NULL, robot_id TEXT "
          "NOT NULL,"
          " episode_id TEXT NOT NULL, arm TEXT NOT NULL, created TIMESTAMPTZ NOT NULL DEFAULT "
          "now(),"
          " PRIMARY KEY (experiment, robot_id, episode_id))");
      w.exec(
          "CREATE TABLE IF NOT EXISTS omnid_outcomes (experiment TEXT NOT NULL, robot_id TEXT NOT "
          "NULL,"
          " episode_id TEXT NOT NULL, arm TEXT NOT NULL, success BOOLEAN NOT NULL, reward DOUBLE "
          "PRECISION NOT NULL,"
          " metrics TEXT NOT NULL, created TIMESTAMPTZ NOT NULL DEFAULT now(),"
          " PRIMARY KEY (experiment, robot_id, episode_id))");
    });
    if (s.ok()) return s;
    std::this_thread::sleep_for(std::chrono::milliseconds(100 * (i + 1)));
  }
  return s;
}

Status PostgresStore::Assign(const StoredAssignment& a, std::string* stored) {
  return Run("assign", [&](pqxx::work& w) {
    const pqxx::result r = w.exec_params(
        "INSERT INTO omnid_assignments (experiment, robot_id, episode_id, arm) VALUES ($1, $2, $3, "
        "$4)"
        " ON CONFLICT DO NOTHING RETURNING arm",
        a.experiment, a.robot_id, a.episode_id, a.arm);
    if (!r.empty()) {
      *stored = r[0][0].as<std::string>();
      return;
    }
    const pqxx::result e = w.exec_params(
        "SELECT arm FROM omnid_assignments WHERE experiment = $1 AND robot_id = $2 AND episode_id "
        "= $3",
        a.experiment, a.robot_id, a.episode_id);
    *stored = e.empty() ? a.arm : e[0][0].as<std::string>();
  });
}

Status PostgresStore::Lookup(const std::string& experiment, const std::string& robot_id,
                             const std::string& episode_id, std::string* arm) {
  return Run("lookup", [&](pqxx::work& w) {
    const pqxx::result r = w.exec_params(
        "SELECT arm FROM omnid_assignments WHERE experiment = $1 AND robot_id = $2 AND episode_id "
        "= $3",
        experiment, robot_id, episode_id);
    *arm = r.empty() ? std::string() : r[0][0].as<std::string>();
  });
}

Status PostgresStore::Record(const StoredOutcome& o, const std::string& metrics_json,
                             bool* duplicate) {
  return Run("record", [&](pqxx::work& w) {
    const pqxx::result r = w.exec_params(
        "INSERT INTO omnid_outcomes (experiment, robot_id, episode_id, arm, success, reward, "
        "metrics)"
        " VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT DO NOTHING",
        o.experiment, o.robot_id, o.episode_id, o.arm, o.success, o.reward, metrics_json);
    *duplicate = r.affected_rows() == 0;
  });
}

Status PostgresStore::Totals(const std::string& experiment, std::map<std::string, ArmTotals>* out) {
  out->clear();
  return Run("totals", [&](pqxx::work& w) {
    for (const auto& row : w.exec_params(
             "SELECT arm, COUNT(*) FROM omnid_assignments WHERE experiment = $1 GROUP BY arm",
             experiment))
      (*out)[row[0].as<std::string>()].assigned = row[1].as<int64_t>();
    for (const auto& row : w.exec_params("SELECT arm, COUNT(*), SUM(CASE WHEN success THEN 1 ELSE "
                                         "0 END), SUM(reward) FROM omnid_outcomes"
                                         " WHERE experiment = $1 GROUP BY arm",
                                         experiment)) {
      ArmTotals& t = (*out)[row[0].as<std::string>()];
      t.episodes = row[1].as<int64_t>();
      t.successes = row[2].as<int64_t>();
      t.reward_sum = row[3].as<double>();
    }
  });
}

}  // namespace

}  // namespace omnid

// The module's one entry: opens the store at config->dsn (same compiler and build as the server).
extern "C" __attribute__((visibility("default"))) void omnid_open_postgres_store(
    const omnid::OutcomesConfig* config, std::unique_ptr<omnid::OutcomeStore>* out,
    omnid::Status* status) {
  try {
    auto s = std::make_unique<omnid::PostgresStore>(config->dsn);
    *status = s->Open();
    if (status->ok()) *out = std::move(s);
  } catch (const std::exception& e) {
    *status = omnid::Internal(std::string("outcomes database: ") + e.what());
  }
}
