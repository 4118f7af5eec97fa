#include "server/job_store.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <string>

namespace mtc::server {
namespace {

// RAII prepared statement.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    rc_ = sqlite3_prepare_v2(db, sql, -1, &stmt_, nullptr);
  }
  ~Stmt() { sqlite3_finalize(stmt_); }
  bool ok() const { return rc_ == SQLITE_OK; }
  std::string error() const { return sqlite3_errmsg(db_); }
  Stmt& Bind(int i, const std::string& s) {
    sqlite3_bind_blob(stmt_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindText(int i, const std::string& s) {
    sqlite3_bind_text(stmt_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& Bind(int i, int64_t v) {
    sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  int Step() { return sqlite3_step(stmt_); }
  std::string Blob(int col) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    int n = sqlite3_column_bytes(stmt_, col);
    return p ? std::string(static_cast<const char*>(p), n) : std::string();
  }
  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  int rc_;
};

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS jobs(
  id TEXT PRIMARY KEY, n INTEGER UNIQUE NOT NULL, kind TEXT NOT NULL,
  state INTEGER NOT NULL, status BLOB NOT NULL, created_ms INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS events(
  job_id TEXT NOT NULL, seq INTEGER NOT NULL, event BLOB NOT NULL,
  PRIMARY KEY(job_id, seq));
CREATE TABLE IF NOT EXISTS results(
  job_id TEXT NOT NULL, task_key TEXT NOT NULL, metrics BLOB NOT NULL,
  PRIMARY KEY(job_id, task_key));
CREATE TABLE IF NOT EXISTS artifacts(
  job_id TEXT NOT NULL, name TEXT NOT NULL, path TEXT NOT NULL,
  PRIMARY KEY(job_id, name));
CREATE TABLE IF NOT EXISTS meta(k TEXT PRIMARY KEY, v BLOB);
)sql";

}  // namespace

namespace {

// Why the store at `path` is not an intact store of this schema (empty when
// it is, or when there is no file yet).
std::string Damage(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return "";
  if (!std::filesystem::is_regular_file(path, ec)) return "it is not a regular file";
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return "its size cannot be read: " + ec.message();
  if (size == 0) return "it is empty (0 bytes): the jobs it held are gone";
  sqlite3* db = nullptr;
  std::string why;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    why = std::string("it cannot be opened: ") + (db ? sqlite3_errmsg(db) : "out of memory");
    sqlite3_close(db);
    return why;
  }
  sqlite3_busy_timeout(db, 5000);
  sqlite3_stmt* q = nullptr;
  // quick_check reads every page: a zeroed or overwritten page, a truncated
  // file or a broken index is reported here.
  if (sqlite3_prepare_v2(db, "PRAGMA quick_check", -1, &q, nullptr) != SQLITE_OK) {
    why = std::string("it is not an SQLite database: ") + sqlite3_errmsg(db);
  } else {
    int rc = sqlite3_step(q);
    if (rc == SQLITE_ROW) {
      const char* text = reinterpret_cast<const char*>(sqlite3_column_text(q, 0));
      std::string first = text ? text : "";
      if (first != "ok") why = "PRAGMA quick_check reports: " + first;
    } else {
      why = std::string("PRAGMA quick_check failed: ") + sqlite3_errmsg(db);
    }
  }
  sqlite3_finalize(q);
  if (why.empty()) {
    q = nullptr;
    if (sqlite3_prepare_v2(db, "SELECT 1 FROM sqlite_master WHERE type='table' AND name='jobs'",
                           -1, &q, nullptr) != SQLITE_OK ||
        sqlite3_step(q) != SQLITE_ROW) {
      why = "it is an SQLite database without the jobs table (not an mtc store)";
    }
    sqlite3_finalize(q);
  }
  sqlite3_close(db);
  return why;
}

}  // namespace

StatusOr<std::unique_ptr<JobStore>> JobStore::Open(const std::string& path,
                                                   bool replace_damaged) {
  if (path != ":memory:") {
    const std::string why = Damage(path);
    if (!why.empty() && !replace_damaged) {
      return DataLoss("job store " + path + " is damaged: " + why +
                      ". Refusing to start on it (nothing was changed). Restore it from a "
                      "backup, or start with --init to move it aside and create a new store");
    }
    if (!why.empty()) {
      const std::string aside =
          path + ".damaged-" +
          std::to_string(std::chrono::duration_cast<std::chrono::seconds>(
                             std::chrono::system_clock::now().time_since_epoch())
                             .count());
      std::error_code ec;
      std::filesystem::rename(path, aside, ec);
      if (ec) return Unavailable("cannot move the damaged store " + path + " aside: " + ec.message());
      for (const char* ext : {"-wal", "-shm"}) {
        if (std::filesystem::exists(path + ext, ec)) std::filesystem::rename(path + ext, aside + ext, ec);
      }
      spdlog::warn("job store {} was damaged ({}); moved to {}, starting a new store", path, why,
                   aside);
    }
  }
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
      SQLITE_OK) {
    std::string err = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    return Unavailable("cannot open job store " + path + ": " + err);
  }
  std::unique_ptr<JobStore> store(new JobStore(db));
  sqlite3_busy_timeout(db, 5000);
  if (path != ":memory:") {
    auto st = store->Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL;");
    if (!st.ok()) return DataLoss("job store " + path + " is not usable: " + st.message());
  }
  auto st = store->Exec(kSchema);
  if (!st.ok()) return DataLoss("job store " + path + " has a bad schema: " + st.message());
  return store;
}

JobStore::~JobStore() { sqlite3_close(db_); }

Status JobStore::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    return Internal(msg);
  }
  return Status::Ok();
}

StatusOr<mtc::v1::JobStatus> JobStore::CreateJob(const mtc::v1::SubmitJob& submit, int64_t now_ms) {
  MTC_RETURN_IF_ERROR(Exec("BEGIN IMMEDIATE"));
  int64_t n = 1;
  {
    Stmt q(db_, "SELECT COALESCE(MAX(n), 0) + 1 FROM jobs");
    if (q.Step() == SQLITE_ROW) n = q.Int(0);
  }
  mtc::v1::JobStatus status;
  status.set_job_id("job-" + std::to_string(n));
  status.set_state(mtc::v1::JOB_STATE_QUEUED);
  status.set_created_unix_ms(now_ms);
  if (submit.has_train()) {
    status.set_kind("train");
    *status.mutable_train() = submit.train();
    status.set_name(submit.train().name());
  } else {
    status.set_kind("eval");
    *status.mutable_eval() = submit.eval();
    status.set_name(submit.eval().name());
  }
  Stmt ins(db_, "INSERT INTO jobs(id, n, kind, state, status, created_ms) VALUES(?,?,?,?,?,?)");
  ins.BindText(1, status.job_id()).Bind(2, n).BindText(3, status.kind());
  ins.Bind(4, int64_t{status.state()}).Bind(5, status.SerializeAsString()).Bind(6, now_ms);
  if (ins.Step() != SQLITE_DONE) {
    std::string err = ins.error();
    (void)Exec("ROLLBACK");
    return Internal("cannot insert job: " + err);
  }
  MTC_RETURN_IF_ERROR(Exec("COMMIT"));
  return status;
}

Status JobStore::UpdateJob(const mtc::v1::JobStatus& status) {
  Stmt up(db_, "UPDATE jobs SET state = ?, status = ? WHERE id = ?");
  up.Bind(1, int64_t{status.state()}).Bind(2, status.SerializeAsString());
  up.BindText(3, status.job_id());
  if (up.Step() != SQLITE_DONE) return Internal("cannot update job: " + up.error());
  if (sqlite3_changes(db_) == 0) return NotFound("no job " + status.job_id());
  return Status::Ok();
}

StatusOr<mtc::v1::JobStatus> JobStore::GetJob(const std::string& job_id) const {
  Stmt q(db_, "SELECT status FROM jobs WHERE id = ?");
  q.BindText(1, job_id);
  if (q.Step() != SQLITE_ROW) return NotFound("no job '" + job_id + "'");
  mtc::v1::JobStatus status;
  if (!status.ParseFromString(q.Blob(0)))
    return DataLoss("stored status of " + job_id + " is corrupt");
  return status;
}

std::vector<mtc::v1::JobStatus> JobStore::ListJobs(uint32_t limit) const {
  Stmt q(db_, "SELECT status FROM jobs ORDER BY n DESC LIMIT ?");
  q.Bind(1, limit == 0 ? int64_t{-1} : int64_t{limit});
  std::vector<mtc::v1::JobStatus> out;
  while (q.Step() == SQLITE_ROW) {
    mtc::v1::JobStatus s;
    if (s.ParseFromString(q.Blob(0))) out.push_back(std::move(s));
  }
  return out;
}

std::vector<mtc::v1::JobStatus> JobStore::ActiveJobs() const {
  Stmt q(db_, "SELECT status FROM jobs WHERE state IN (?, ?) ORDER BY n ASC");
  q.Bind(1, int64_t{mtc::v1::JOB_STATE_QUEUED}).Bind(2, int64_t{mtc::v1::JOB_STATE_RUNNING});
  std::vector<mtc::v1::JobStatus> out;
  while (q.Step() == SQLITE_ROW) {
    mtc::v1::JobStatus s;
    if (s.ParseFromString(q.Blob(0))) out.push_back(std::move(s));
  }
  return out;
}

StatusOr<uint64_t> JobStore::AppendEvent(mtc::v1::JobEvent event) {
  MTC_RETURN_IF_ERROR(Exec("BEGIN IMMEDIATE"));
  int64_t seq = 1;
  {
    Stmt q(db_, "SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?");
    q.BindText(1, event.job_id());
    if (q.Step() == SQLITE_ROW) seq = q.Int(0);
  }
  event.set_seq(static_cast<uint64_t>(seq));
  Stmt ins(db_, "INSERT INTO events(job_id, seq, event) VALUES(?,?,?)");
  ins.BindText(1, event.job_id()).Bind(2, seq).Bind(3, event.SerializeAsString());
  if (ins.Step() != SQLITE_DONE) {
    std::string err = ins.error();
    (void)Exec("ROLLBACK");
    return Internal("cannot append event: " + err);
  }
  MTC_RETURN_IF_ERROR(Exec("COMMIT"));
  return static_cast<uint64_t>(seq);
}

std::vector<mtc::v1::JobEvent> JobStore::Events(const std::string& job_id, uint64_t after_seq,
                                                uint32_t limit) const {
  Stmt q(db_, "SELECT event FROM events WHERE job_id = ? AND seq > ? ORDER BY seq LIMIT ?");
  q.BindText(1, job_id).Bind(2, static_cast<int64_t>(after_seq)).Bind(3, int64_t{limit});
  std::vector<mtc::v1::JobEvent> out;
  while (q.Step() == SQLITE_ROW) {
    mtc::v1::JobEvent e;
    if (e.ParseFromString(q.Blob(0))) out.push_back(std::move(e));
  }
  return out;
}

Status JobStore::PutResult(const std::string& job_id, const std::string& task_key,
                           const mtc::v1::EpisodeMetrics& metrics) {
  Stmt ins(db_, "INSERT OR REPLACE INTO results(job_id, task_key, metrics) VALUES(?,?,?)");
  ins.BindText(1, job_id).BindText(2, task_key).Bind(3, metrics.SerializeAsString());
  if (ins.Step() != SQLITE_DONE) return Internal("cannot store result: " + ins.error());
  return Status::Ok();
}

std::vector<mtc::v1::EpisodeMetrics> JobStore::Results(const std::string& job_id) const {
  Stmt q(db_, "SELECT metrics FROM results WHERE job_id = ? ORDER BY task_key");
  q.BindText(1, job_id);
  std::vector<mtc::v1::EpisodeMetrics> out;
  while (q.Step() == SQLITE_ROW) {
    mtc::v1::EpisodeMetrics m;
    if (m.ParseFromString(q.Blob(0))) out.push_back(std::move(m));
  }
  return out;
}

std::vector<std::string> JobStore::ResultKeys(const std::string& job_id) const {
  Stmt q(db_, "SELECT task_key FROM results WHERE job_id = ? ORDER BY task_key");
  q.BindText(1, job_id);
  std::vector<std::string> out;
  while (q.Step() == SQLITE_ROW) out.push_back(q.Blob(0));
  return out;
}

Status JobStore::PutArtifact(const std::string& job_id, const std::string& name,
                             const std::string& path) {
  Stmt ins(db_, "INSERT OR REPLACE INTO artifacts(job_id, name, path) VALUES(?,?,?)");
  ins.BindText(1, job_id).BindText(2, name).BindText(3, path);
  if (ins.Step() != SQLITE_DONE) return Internal("cannot store artifact: " + ins.error());
  return Status::Ok();
}

Status JobStore::CheckWritable(int64_t now_ms) {
  Stmt ins(db_, "INSERT OR REPLACE INTO meta(k, v) VALUES('last_write_probe_ms', ?)");
  ins.Bind(1, now_ms);
  if (ins.Step() != SQLITE_DONE) return Unavailable("the job store cannot be written: " + ins.error());
  return Status::Ok();
}

std::optional<std::string> JobStore::GetArtifact(const std::string& job_id,
                                                 const std::string& name) const {
  Stmt q(db_, "SELECT path FROM artifacts WHERE job_id = ? AND name = ?");
  q.BindText(1, job_id).BindText(2, name);
  if (q.Step() != SQLITE_ROW) return std::nullopt;
  return q.Blob(0);
}

}  // namespace mtc::server
