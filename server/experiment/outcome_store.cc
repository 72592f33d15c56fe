#include "experiment/outcome_store.h"

#include <dlfcn.h>
#include <sqlite3.h>

#include <filesystem>
#include <mutex>

namespace omnid {

namespace {

// Prepared statement with RAII finalize.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) { rc_ = sqlite3_prepare_v2(db, sql, -1, &s_, nullptr); }
  ~Stmt() { sqlite3_finalize(s_); }
  bool ok() const { return rc_ == SQLITE_OK; }
  sqlite3_stmt* get() { return s_; }
  void Text(int i, const std::string& v) {
    sqlite3_bind_text(s_, i, v.c_str(), int(v.size()), SQLITE_TRANSIENT);
  }
  std::string Column(int i) {
    const unsigned char* t = sqlite3_column_text(s_, i);
    return t ? reinterpret_cast<const char*>(t) : "";
  }

 private:
  sqlite3_stmt* s_ = nullptr;
  int rc_;
};

class SqliteStore final : public OutcomeStore {
 public:
  ~SqliteStore() override {
    if (db_ != nullptr) sqlite3_close(db_);
  }
  Status Open(const std::string& path);
  Status Assign(const StoredAssignment& a, std::string* stored) override;
  Status Lookup(const std::string& experiment, const std::string& robot_id,
                const std::string& episode_id, std::string* arm) override;
  Status Record(const StoredOutcome& o, const std::string& metrics_json, bool* duplicate) override;
  Status Totals(const std::string& experiment, std::map<std::string, ArmTotals>* out) override;
  bool shared() const override { return false; }

 private:
  Status Exec(const std::string& sql);
  Status Error(const std::string& what) {
    return Internal("outcomes database: " + what + ": " + sqlite3_errmsg(db_));
  }
  Status LookupLocked(const std::string& experiment, const std::string& robot_id,
                      const std::string& episode_id, std::string* arm);
  sqlite3* db_ = nullptr;
  std::mutex mu_;
};

Status SqliteStore::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string m = err ? err : "unknown error";
    sqlite3_free(err);
    return Internal("outcomes database: " + m);
  }
  return Status::Ok();
}

Status SqliteStore::Open(const std::string& path) {
  // The database's folder is made on first use (the shipped config keeps it under runs/).
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty() && path != ":memory:") std::filesystem::create_directories(parent, ec);
  if (ec)
    return Internal("outcomes database " + path + ": cannot create its folder: " + ec.message());
  if (sqlite3_open_v2(path.c_str(), &db_,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK)
    return Internal("outcomes database " + path + ": cannot open: " + sqlite3_errmsg(db_));
  sqlite3_busy_timeout(db_, 5000);
  for (const char* sql :
       {"PRAGMA journal_mode=WAL;", "PRAGMA synchronous=FULL;",
        "CREATE TABLE IF NOT EXISTS assignments (experiment TEXT NOT NULL, robot_id TEXT NOT NULL,"
        " episode_id TEXT NOT NULL, arm TEXT NOT NULL, created REAL NOT NULL,"
        " PRIMARY KEY (experiment, robot_id, episode_id));",
        "CREATE TABLE IF NOT EXISTS outcomes (experiment TEXT NOT NULL, robot_id TEXT NOT NULL,"
        " episode_id TEXT NOT NULL, arm TEXT NOT NULL, success INTEGER NOT NULL, reward REAL NOT "
        "NULL,"
        " metrics TEXT NOT NULL, created REAL NOT NULL, PRIMARY KEY (experiment, robot_id, "
        "episode_id));"}) {
    if (Status st = Exec(sql); !st.ok()) return Internal(path + ": " + st.message());
  }
  return Status::Ok();
}

Status SqliteStore::LookupLocked(const std::string& experiment, const std::string& robot_id,
                                 const std::string& episode_id, std::string* arm) {
  Stmt st(db_,
          "SELECT arm FROM assignments WHERE experiment = ? AND robot_id = ? AND episode_id = ?;");
  if (!st.ok()) return Error("prepare");
  st.Text(1, experiment);
  st.Text(2, robot_id);
  st.Text(3, episode_id);
  arm->clear();
  if (sqlite3_step(st.get()) == SQLITE_ROW) *arm = st.Column(0);
  return Status::Ok();
}

Status SqliteStore::Lookup(const std::string& experiment, const std::string& robot_id,
                           const std::string& episode_id, std::string* arm) {
  std::lock_guard<std::mutex> lock(mu_);
  return LookupLocked(experiment, robot_id, episode_id, arm);
}

Status SqliteStore::Assign(const StoredAssignment& a, std::string* stored) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(db_, "INSERT OR IGNORE INTO assignments VALUES (?, ?, ?, ?, julianday('now'));");
  if (!st.ok()) return Error("prepare");
  st.Text(1, a.experiment);
  st.Text(2, a.robot_id);
  st.Text(3, a.episode_id);
  st.Text(4, a.arm);
  if (sqlite3_step(st.get()) != SQLITE_DONE) return Error("insert assignment");
  if (sqlite3_changes(db_) == 1) return *stored = a.arm, Status::Ok();
  return LookupLocked(a.experiment, a.robot_id, a.episode_id, stored);
}

Status SqliteStore::Record(const StoredOutcome& o, const std::string& metrics_json,
                           bool* duplicate) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(db_, "INSERT OR IGNORE INTO outcomes VALUES (?, ?, ?, ?, ?, ?, ?, julianday('now'));");
  if (!st.ok()) return Error("prepare");
  st.Text(1, o.experiment);
  st.Text(2, o.robot_id);
  st.Text(3, o.episode_id);
  st.Text(4, o.arm);
  sqlite3_bind_int(st.get(), 5, o.success ? 1 : 0);
  sqlite3_bind_double(st.get(), 6, o.reward);
  st.Text(7, metrics_json);
  if (sqlite3_step(st.get()) != SQLITE_DONE) return Error("insert outcome");
  *duplicate = sqlite3_changes(db_) == 0;
  return Status::Ok();
}

Status SqliteStore::Totals(const std::string& experiment, std::map<std::string, ArmTotals>* out) {
  std::lock_guard<std::mutex> lock(mu_);
  out->clear();
  Stmt a(db_, "SELECT arm, COUNT(*) FROM assignments WHERE experiment = ? GROUP BY arm;");
  if (!a.ok()) return Error("prepare");
  a.Text(1, experiment);
  while (sqlite3_step(a.get()) == SQLITE_ROW)
    (*out)[a.Column(0)].assigned = sqlite3_column_int64(a.get(), 1);
  Stmt o(db_,
         "SELECT arm, COUNT(*), SUM(success), SUM(reward) FROM outcomes WHERE experiment = ? GROUP "
         "BY arm;");
  if (!o.ok()) return Error("prepare");
  o.Text(1, experiment);
  while (sqlite3_step(o.get()) == SQLITE_ROW) {
    ArmTotals& t = (*out)[o.Column(0)];
    t.episodes = sqlite3_column_int64(o.get(), 1);
    t.successes = sqlite3_column_int64(o.get(), 2);
    t.reward_sum = sqlite3_column_double(o.get(), 3);
  }
  return Status::Ok();
}

}  // namespace

Status OutcomeStore::OpenSqlite(const std::string& path, std::unique_ptr<OutcomeStore>* out) {
  auto s = std::make_unique<SqliteStore>();
  if (Status st = s->Open(path.empty() ? ":memory:" : path); !st.ok()) return st;
  *out = std::move(s);
  return Status::Ok();
}

// The postgres backend lives in libomnid_outcomes_postgres.so (postgres_store.cc says why), found
// in the module folders (the plugin folders).
Status OpenPostgres(const OutcomesConfig& config, std::unique_ptr<OutcomeStore>* out) {
  std::string searched;
  for (const std::string& dir : config.module_dirs) {
    const std::string path =
        (std::filesystem::path(dir) / "libomnid_outcomes_postgres.so").string();
    searched += (searched.empty() ? "" : ", ") + dir;
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) continue;
    void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);  // kept open for the server's life
    if (h == nullptr) return Internal("outcomes database: cannot open " + path + ": " + dlerror());
    using OpenFn = void (*)(const OutcomesConfig*, std::unique_ptr<OutcomeStore>*, Status*);
    auto open = reinterpret_cast<OpenFn>(dlsym(h, "omnid_open_postgres_store"));
    if (open == nullptr)
      return Internal("outcomes database: " + path + " lacks omnid_open_postgres_store");
    Status s;
    open(&config, out, &s);
    return s;
  }
  return Internal(
      "outcomes database: postgres needs libomnid_outcomes_postgres.so, not found in [" + searched +
      "]");
}

Status OutcomeStore::Open(const OutcomesConfig& config, std::unique_ptr<OutcomeStore>* out) {
  if (config.backend == "postgres") return OpenPostgres(config, out);
  return OpenSqlite(config.path, out);
}

}  // namespace omnid
