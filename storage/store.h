#pragma once
// The storage seam: everything the server and the CLI need from a database, in core value
// types and Status codes, with no SQL dialect in sight. SqliteStore (sqlite_store.h) is the
// one implementation today; a shared PostgreSQL store for several replicas would implement
// this same interface.
//
// Error codes: unknown id -> kNotFound; duplicate id -> kAlreadyExists; bad value ->
// kInvalidArgument naming the field; disk or database full -> kResourceExhausted;
// read-only database -> kFailedPrecondition; corrupt file -> kDataLoss.
// Every method is safe to call from any thread.

#include <functional>
#include <future>
#include <optional>
#include <string>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/status.h"
#include "storage/types.h"

namespace accelpos::storage {

// How StoreCalibration files the components of a whole Calibration.
struct CalibrationWriteOptions {
  bool accept = false;         // false: proposed (computed); true: Put (a deliberate act)
  std::string session_id;      // producing session, empty for commands
  std::string created_by;      // authenticated principal
  std::string recording_file;  // source recording file name
};

class Store {
 public:
  virtual ~Store() = default;

  // ---- Sensor sets
  virtual Status CreateSensorSet(const SensorSet& set) = 0;
  // Replaces description, units, gravity and sensors (created_at is kept).
  virtual Status UpdateSensorSet(const SensorSet& set) = 0;
  virtual Result<SensorSet> GetSensorSet(const std::string& id) = 0;
  virtual Result<std::vector<SensorSet>> ListSensorSets() = 0;

  // ---- Calibrations (service.md "Calibrations in force")
  // Files a new proposed version of v.component; id, version, status and times are set by
  // the store and returned.
  virtual Result<CalibrationVersion> ProposeCalibration(const CalibrationVersion& v) = 0;
  // Files a new proposed version of each component in `versions`, all in one transaction:
  // either every one is stored or none (what one procedure computed belongs together).
  virtual Result<std::vector<CalibrationVersion>> ProposeCalibrations(
      const std::vector<CalibrationVersion>& versions) = 0;
  // Files a new version that is accepted at once (CalibrationService.Put).
  virtual Result<CalibrationVersion> PutCalibration(const CalibrationVersion& v) = 0;
  // Splits a whole calibration into components and files one new version of each, all in
  // one transaction. Components absent from `calibration` are left as they are.
  virtual Result<std::vector<CalibrationVersion>> StoreCalibration(
      const Calibration& calibration, const CalibrationWriteOptions& options) = 0;
  // Makes a proposed version current. Accepting an accepted version is a no-op.
  virtual Result<CalibrationVersion> AcceptCalibration(const std::string& sensor_set,
                                                       const std::string& component, int version,
                                                       const std::string& accepted_by) = 0;
  // Freezes `component` at an accepted `version` until unpinned.
  virtual Status PinCalibration(const std::string& sensor_set, const std::string& component,
                                int version) = 0;
  virtual Status UnpinCalibration(const std::string& sensor_set, const std::string& component) = 0;
  virtual Result<CalibrationVersion> GetCalibrationVersion(const std::string& sensor_set,
                                                           const std::string& component,
                                                           int version) = 0;
  // All versions, by component then version; component empty -> every component.
  virtual Result<std::vector<CalibrationVersion>> CalibrationHistory(
      const std::string& sensor_set, const std::string& component) = 0;
  // The version of each component in force at `at_us` (kEndOfTime: now): the pinned version
  // if a pin was in effect then, else the most recently accepted version accepted by then.
  // Sorted by component; empty if nothing was in force.
  virtual Result<std::vector<CalibrationVersion>> VersionsInForce(const std::string& sensor_set,
                                                                  TimeUs at_us) = 0;

  // The sensor set's calibration assembled from VersionsInForce; kNotFound when no component
  // is in force.
  Result<Calibration> CurrentCalibration(const std::string& sensor_set);
  // The default reads the sensor set and VersionsInForce separately; a back end may do both
  // in one snapshot.
  virtual Result<Calibration> CalibrationAsOf(const std::string& sensor_set, TimeUs at_us);
  // What was in force at `at_us` (kEndOfTime: now) with each of `chosen` replaced by that
  // stored version of its component, whatever its status (a deliberate choice: re-running a
  // recording against a past or a still-proposed version). *used gets every version the
  // calibration was assembled from. kNotFound names an unknown component version; a component
  // named twice is kInvalidArgument.
  Result<Calibration> CalibrationWithVersions(const std::string& sensor_set, TimeUs at_us,
                                              const std::vector<ComponentVersion>& chosen,
                                              std::vector<CalibrationVersion>* used);

  // ---- Sessions and checkpoints
  // state must be open; applied/durable seq start at 0.
  virtual Status CreateSession(const SessionRecord& session) = 0;
  virtual Result<SessionRecord> GetSession(const std::string& id) = 0;
  // By creation time; state nullopt -> every state.
  virtual Result<std::vector<SessionRecord>> ListSessions(const std::string& sensor_set,
                                                          std::optional<SessionState> state) = 0;
  virtual Status SetSessionState(const std::string& id, SessionState state) = 0;
  // Queues the session's checkpoint and returns at once (sample processing never waits for
  // the fsync). `done` runs on the storage writer thread (keep it short; never call this
  // store's other write methods from it, they would wait for that same thread) once
  // the transaction holding it committed with synchronous=FULL, i.e. when the session's
  // durable_seq may be reported as checkpoint.seq, or with the error. A checkpoint not yet
  // written when a newer one for the same session arrives is superseded by it: both `done`s
  // run when the newer one commits. seq below the session's durable_seq -> kFailedPrecondition.
  virtual void WriteCheckpointAsync(Checkpoint checkpoint,
                                    std::function<void(const Status&)> done) = 0;
  std::future<Status> WriteCheckpoint(Checkpoint checkpoint);
  virtual Result<Checkpoint> GetCheckpoint(const std::string& session_id) = 0;

  // ---- Results
  // Returns the new result's id; sensor_set is taken from the session.
  virtual Result<std::int64_t> AddResult(const StoredResult& result) = 0;
  // Several results in one transaction (an upload's history and its finals): all are stored
  // or, on the first error (which names the result's index), none.
  virtual Status AddResults(const std::vector<StoredResult>& results) = 0;
  // The same, queued (a live session's periodic results: processing never waits for the
  // commit); `done` runs on the storage writer thread as WriteCheckpointAsync's does.
  virtual void AddResultsAsync(std::vector<StoredResult> results,
                               std::function<void(const Status&)> done) = 0;
  // A live session's end, queued: its final results stored and its state set to closed in one
  // transaction (both or neither), so the session worker never waits for the fsync. `done`
  // runs on the storage writer thread as WriteCheckpointAsync's does; an unknown session ->
  // kNotFound and nothing stored.
  virtual void CloseSessionAsync(const std::string& session_id, std::vector<StoredResult> finals,
                                 std::function<void(const Status&)> done) = 0;
  // An upload: a new session (as CreateSession checks it) stored closed with its results, in one
  // transaction: all or nothing (an upload that fails half-way leaves no session behind). Every
  // result's session_id must be session.id (kInvalidArgument naming the result's index).
  virtual Status StoreClosedSession(const SessionRecord& session,
                                    const std::vector<StoredResult>& results) = 0;
  // Results of a sensor set with from_us <= t_us <= to_us, by time.
  virtual Result<std::vector<StoredResult>> ResultsForSensorSet(const std::string& sensor_set,
                                                                TimeUs from_us, TimeUs to_us,
                                                                bool final_only) = 0;
  virtual Result<std::vector<StoredResult>> ResultsForSession(const std::string& session_id) = 0;

  // ---- API tokens (service.md "Auth"; implemented in the back end's token file)
  // Files a new token; created_at is set by the store. Empty id/scope or a secret_sha256
  // that is not 64 hex characters -> kInvalidArgument; a duplicate id or hash ->
  // kAlreadyExists.
  virtual Status CreateToken(const ApiToken& token) = 0;
  // Every token, revoked ones included, by creation time.
  virtual Result<std::vector<ApiToken>> ListTokens() = 0;
  // Marks the token revoked (kept for the record) and returns it; revoking a revoked token
  // keeps its first revocation time. Unknown id -> kNotFound.
  virtual Result<ApiToken> RevokeToken(const std::string& id) = 0;
  // The token whose secret hashes to secret_sha256 (revoked or not); none -> kNotFound.
  virtual Result<ApiToken> FindTokenBySecretSha256(const std::string& secret_sha256) = 0;
  // True once any token was ever created (revoked ones count: revoking every token must not
  // turn authentication off).
  virtual Result<bool> AnyTokenExists() = 0;

  // ---- Administration
  // Online backup of a consistent snapshot to dest_path (which must not exist), without
  // stopping writers.
  virtual Status Backup(const std::string& dest_path) = 0;

 protected:
  // A Calibration from the versions in force (kNotFound when there are none).
  static Result<Calibration> AssembleCalibration(const std::string& sensor_set, RawUnits raw_units,
                                                 double gravity_mps2,
                                                 const std::vector<CalibrationVersion>& versions,
                                                 TimeUs at_us);
};

}  // namespace accelpos::storage
