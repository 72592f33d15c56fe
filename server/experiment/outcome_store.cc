#include "experiment/outcome_store.h"

#include <sqlite3.h>

#include <filesystem>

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

Status DbError(sqlite3* db, const std::string& what) {
  return Internal("outcomes database: " + what + ": " + sqlite3_errmsg(db));
}

}  // namespace

OutcomeStore::~OutcomeStore() {
  if (db_ != nullptr) sqlite3_close(db_);
}

Status OutcomeStore::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string m = err ? err : "unknown error";
    sqlite3_free(err);
    return Internal("outcomes database: " + m);
  }
  return Status::Ok();
}

Status OutcomeStore::Open(const std::string& path, std::unique_ptr<OutcomeStore>* out) {
  auto s = std::unique_ptr<OutcomeStore>(new OutcomeStore());
  // The database's folder is made on first use (the shipped config keeps it under runs/).
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  if (ec)
    return Internal("outcomes database " + path + ": cannot create its folder: " + ec.message());
  if (sqlite3_open_v2(path.c_str(), &s->db_,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK)
    return Internal("outcomes database " + path + ": cannot open: " + sqlite3_errmsg(s->db_));
  sqlite3_busy_timeout(s->db_, 5000);
  for (const char* sql :
       {"PRAGMA journal_mode=WAL;", "PRAGMA synchronous=FULL;",
        "CREATE TABLE IF NOT EXISTS assignments (experiment TEXT NOT NULL, robot_id TEXT NOT NULL,"
        " episode_id TEXT NOT NULL, arm TEXT NOT NULL, created REAL NOT NULL,"
        " PRIMARY KEY (experiment, robot_id, episode_id));",
        "CREATE TABLE IF NOT EXISTS outcomes (experiment TEXT NOT NULL, robot_id TEXT NOT NULL,"
        " episode_id TEXT NOT NULL, arm TEXT NOT NULL, success INTEGER NOT NULL, reward REAL NOT "
        "NULL,"
        " metrics TEXT NOT NULL, created REAL NOT NULL,"
        " PRIMARY KEY (experiment, robot_id, episode_id));"}) {
    if (Status st = s->Exec(sql); !st.ok()) return Internal(path + ": " + st.message());
  }
  *out = std::move(s);
  return Status::Ok();
}

Status OutcomeStore::Assign(const StoredAssignment& a) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(db_, "INSERT OR IGNORE INTO assignments VALUES (?, ?, ?, ?, julianday('now'));");
  if (!st.ok()) return DbError(db_, "prepare");
  st.Text(1, a.experiment);
  st.Text(2, a.robot_id);
  st.Text(3, a.episode_id);
  st.Text(4, a.arm);
  if (sqlite3_step(st.get()) != SQLITE_DONE) return DbError(db_, "insert assignment");
  return Status::Ok();
}

Status OutcomeStore::Record(const StoredOutcome& o, const std::string& metrics_json,
                            bool* duplicate) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(db_, "INSERT OR IGNORE INTO outcomes VALUES (?, ?, ?, ?, ?, ?, ?, julianday('now'));");
  if (!st.ok()) return DbError(db_, "prepare");
  st.Text(1, o.experiment);
  st.Text(2, o.robot_id);
  st.Text(3, o.episode_id);
  st.Text(4, o.arm);
  sqlite3_bind_int(st.get(), 5, o.success ? 1 : 0);
  sqlite3_bind_double(st.get(), 6, o.reward);
  st.Text(7, metrics_json);
  if (sqlite3_step(st.get()) != SQLITE_DONE) return DbError(db_, "insert outcome");
  *duplicate = sqlite3_changes(db_) == 0;
  return Status::Ok();
}

Status OutcomeStore::LoadAssignments(const std::string& experiment,
                                     std::vector<StoredAssignment>* out) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(
      db_,
      "SELECT robot_id, episode_id, arm FROM assignments WHERE experiment = ? ORDER BY created;");
  if (!st.ok()) return DbError(db_, "prepare");
  st.Text(1, experiment);
  while (sqlite3_step(st.get()) == SQLITE_ROW)
    out->push_back({experiment, st.Column(0), st.Column(1), st.Column(2)});
  return Status::Ok();
}

Status OutcomeStore::LoadOutcomes(const std::string& experiment, std::vector<StoredOutcome>* out) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt st(db_,
          "SELECT robot_id, episode_id, arm, success, reward FROM outcomes WHERE experiment = ? "
          "ORDER BY created;");
  if (!st.ok()) return DbError(db_, "prepare");
  st.Text(1, experiment);
  while (sqlite3_step(st.get()) == SQLITE_ROW) {
    StoredOutcome o{experiment,
                    st.Column(0),
                    st.Column(1),
                    st.Column(2),
                    sqlite3_column_int(st.get(), 3) != 0,
                    sqlite3_column_double(st.get(), 4)};
    out->push_back(o);
  }
  return Status::Ok();
}

}  // namespace omnid
