#pragma once
// The SQLite implementation of Store (store.h). One file; WAL journal, foreign keys on,
// synchronous=FULL on the one write connection (calibrations and checkpoints are reported
// durable only after their COMMIT returned), a busy timeout on every connection, and
// integrity checks before anything is written: a file that is not an accelpos database,
// is corrupt, or comes from a newer schema is refused with a clear message and left
// untouched.
//
// Threads: one writer thread owns the write connection (sqlite_writer.h) and group-commits
// queued jobs, so sample processing never waits for a checkpoint's fsync; readers take
// read-only connections from a pool, so reads never queue behind writes (WAL).

#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "storage/store.h"

namespace accelpos::storage {

namespace sqlite {
class Connection;
class Writer;
}  // namespace sqlite

struct StoreOptions {
  // Start-up check: false -> PRAGMA quick_check (O(size), skips index cross-checks);
  // true -> the full PRAGMA integrity_check.
  bool full_integrity_check = false;
  int busy_timeout_ms = 5000;
  // Jobs per group commit at most.
  std::size_t max_group_jobs = 256;
  // Read-only connections kept open for reuse.
  std::size_t max_idle_readers = 8;
  // PRAGMA max_page_count on the write connection (0: SQLite's default, no limit). Tests
  // use it to simulate a full disk.
  std::int64_t max_page_count = 0;
  // The clock for created/accepted/written times (microseconds since the epoch, UTC);
  // empty -> the system clock. Tests inject one for "as of" queries.
  std::function<TimeUs()> clock;

  Status Validate() const;
};

class SqliteStore final : public Store {
 public:
  // path_or_uri: a file path or an SQLite "file:" URI ("file:x.db?mode=ro" opens read-only:
  // reads work, writes fail with kFailedPrecondition). The file is created and migrated
  // when writable. In-memory databases are not supported (readers need the same file).
  static Result<std::unique_ptr<SqliteStore>> Open(const std::string& path_or_uri,
                                                   const StoreOptions& options);
  ~SqliteStore() override;

  bool read_only() const { return read_only_; }

  Status CreateSensorSet(const SensorSet& set) override;
  Status UpdateSensorSet(const SensorSet& set) override;
  Result<SensorSet> GetSensorSet(const std::string& id) override;
  Result<std::vector<SensorSet>> ListSensorSets() override;

  Result<CalibrationVersion> ProposeCalibration(const CalibrationVersion& v) override;
  Result<std::vector<CalibrationVersion>> ProposeCalibrations(
      const std::vector<CalibrationVersion>& versions) override;
  Result<CalibrationVersion> PutCalibration(const CalibrationVersion& v) override;
  Result<std::vector<CalibrationVersion>> StoreCalibration(
      const Calibration& calibration, const CalibrationWriteOptions& options) override;
  Result<CalibrationVersion> AcceptCalibration(const std::string& sensor_set,
                                               const std::string& component, int version,
                                               const std::string& accepted_by) override;
  Status PinCalibration(const std::string& sensor_set, const std::string& component,
                        int version) override;
  Status UnpinCalibration(const std::string& sensor_set, const std::string& component) override;
  Result<CalibrationVersion> GetCalibrationVersion(const std::string& sensor_set,
                                                   const std::string& component,
                                                   int version) override;
  Result<std::vector<CalibrationVersion>> CalibrationHistory(const std::string& sensor_set,
                                                             const std::string& component) override;
  Result<std::vector<CalibrationVersion>> VersionsInForce(const std::string& sensor_set,
                                                          TimeUs at_us) override;
  Result<Calibration> CalibrationAsOf(const std::string& sensor_set, TimeUs at_us) override;

  Status CreateSession(const SessionRecord& session) override;
  Result<SessionRecord> GetSession(const std::string& id) override;
  Result<std::vector<SessionRecord>> ListSessions(const std::string& sensor_set,
                                                  std::optional<SessionState> state) override;
  Status SetSessionState(const std::string& id, SessionState state) override;
  void WriteCheckpointAsync(Checkpoint checkpoint,
                            std::function<void(const Status&)> done) override;
  Result<Checkpoint> GetCheckpoint(const std::string& session_id) override;

  Result<std::int64_t> AddResult(const StoredResult& result) override;
  Status AddResults(const std::vector<StoredResult>& results) override;
  void AddResultsAsync(std::vector<StoredResult> results,
                       std::function<void(const Status&)> done) override;
  void CloseSessionAsync(const std::string& session_id, std::vector<StoredResult> finals,
                         std::function<void(const Status&)> done) override;
  Status StoreClosedSession(const SessionRecord& session,
                            const std::vector<StoredResult>& results) override;
  Result<std::vector<StoredResult>> ResultsForSensorSet(const std::string& sensor_set,
                                                        TimeUs from_us, TimeUs to_us,
                                                        bool final_only) override;
  Result<std::vector<StoredResult>> ResultsForSession(const std::string& session_id) override;

  // sqlite_tokens.cc
  Status CreateToken(const ApiToken& token) override;
  Result<std::vector<ApiToken>> ListTokens() override;
  Result<ApiToken> RevokeToken(const std::string& id) override;
  Result<ApiToken> FindTokenBySecretSha256(const std::string& secret_sha256) override;
  Result<bool> AnyTokenExists() override;

  Status Backup(const std::string& dest_path) override;

 private:
  // A read-only connection borrowed from the pool for one call.
  class ReaderLease {
   public:
    ReaderLease(SqliteStore* store, std::unique_ptr<sqlite::Connection> connection);
    ReaderLease(ReaderLease&&) = default;
    ~ReaderLease();
    sqlite::Connection& operator*() const { return *connection_; }
    sqlite::Connection* operator->() const { return connection_.get(); }

   private:
    SqliteStore* store_;
    std::unique_ptr<sqlite::Connection> connection_;
  };

  SqliteStore(std::string uri, StoreOptions options, bool read_only);
  TimeUs Now() const;
  Result<ReaderLease> Reader();
  // Refuses writes on a read-only store with a message naming the operation.
  Status CheckWritable(const char* operation) const;
  // Queues `results` in one transaction, with the session `close_session_id` set closed
  // first when it is not empty (AddResultsAsync, CloseSessionAsync).
  void SubmitResults(const char* operation, std::vector<StoredResult> results,
                     const std::string& close_session_id, std::function<void(const Status&)> done);
  Result<CalibrationVersion> FileVersion(const CalibrationVersion& v, bool accept);

  const std::string uri_;
  const StoreOptions options_;
  const bool read_only_;
  std::mutex readers_mutex_;
  std::vector<std::unique_ptr<sqlite::Connection>> idle_readers_;  // guarded by readers_mutex_
  std::unique_ptr<sqlite::Writer> writer_;                         // null when read-only
};

}  // namespace accelpos::storage
