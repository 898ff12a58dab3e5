#include "storage/schema.h"

#include <string>

namespace accelpos::storage::sqlite {
namespace {

// v1: sensor sets and versioned calibrations (the first release of storage).
constexpr const char* kMigration1 = R"sql(
CREATE TABLE sensor_sets (
  id TEXT PRIMARY KEY NOT NULL,
  description TEXT NOT NULL,
  raw_units TEXT NOT NULL CHECK (raw_units IN ('volts', 'counts', 'si')),
  gravity_mps2 REAL NOT NULL,
  created_us INTEGER NOT NULL,
  updated_us INTEGER NOT NULL
) STRICT;
CREATE TABLE sensors (
  sensor_set TEXT NOT NULL REFERENCES sensor_sets(id) ON DELETE CASCADE,
  role TEXT NOT NULL,
  model TEXT NOT NULL,
  serial TEXT NOT NULL,
  PRIMARY KEY (sensor_set, role)
) STRICT;
CREATE TABLE calibrations (
  id INTEGER PRIMARY KEY,
  sensor_set TEXT NOT NULL REFERENCES sensor_sets(id),
  component TEXT NOT NULL,
  version INTEGER NOT NULL CHECK (version >= 1),
  status TEXT NOT NULL CHECK (status IN ('proposed', 'accepted')),
  value_json TEXT NOT NULL,
  sigma_json TEXT,
  has_provenance INTEGER NOT NULL,
  method TEXT NOT NULL,
  recording_sha256 TEXT NOT NULL,
  recording_file TEXT NOT NULL,
  samples INTEGER NOT NULL,
  spread REAL,
  provenance_created_at TEXT NOT NULL,
  produced_by TEXT NOT NULL,
  details_json TEXT,
  session_id TEXT NOT NULL,
  created_by TEXT NOT NULL,
  created_us INTEGER NOT NULL,
  accepted_us INTEGER,
  accepted_by TEXT NOT NULL,
  UNIQUE (sensor_set, component, version)
) STRICT;
CREATE INDEX calibrations_accepted ON calibrations (sensor_set, component, accepted_us, version)
  WHERE status = 'accepted';
PRAGMA user_version = 1;
)sql";

// v2: pins, sessions and checkpoints.
constexpr const char* kMigration2 = R"sql(
CREATE TABLE pin_events (
  id INTEGER PRIMARY KEY,
  sensor_set TEXT NOT NULL,
  component TEXT NOT NULL,
  version INTEGER,  -- NULL: unpinned from here on
  t_us INTEGER NOT NULL,
  FOREIGN KEY (sensor_set, component, version)
    REFERENCES calibrations (sensor_set, component, version)
) STRICT;
CREATE INDEX pin_events_by_set ON pin_events (sensor_set, component, t_us);
CREATE TABLE sessions (
  id TEXT PRIMARY KEY NOT NULL,
  sensor_set TEXT NOT NULL REFERENCES sensor_sets(id),
  config_json TEXT NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('open', 'closed', 'expired')),
  applied_seq INTEGER NOT NULL,
  durable_seq INTEGER NOT NULL,
  created_us INTEGER NOT NULL,
  updated_us INTEGER NOT NULL
) STRICT;
CREATE INDEX sessions_by_set ON sessions (sensor_set, created_us);
CREATE TABLE session_calibrations (
  session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  component TEXT NOT NULL,
  version INTEGER NOT NULL,
  PRIMARY KEY (session_id, component)
) STRICT;
CREATE TABLE checkpoints (
  session_id TEXT PRIMARY KEY NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,
  state BLOB NOT NULL,
  written_us INTEGER NOT NULL
) STRICT;
PRAGMA user_version = 2;
)sql";

// v3: position estimates, queryable per sensor set over time.
constexpr const char* kMigration3 = R"sql(
CREATE TABLE results (
  id INTEGER PRIMARY KEY,
  session_id TEXT NOT NULL REFERENCES sessions(id),
  sensor_set TEXT NOT NULL REFERENCES sensor_sets(id),
  t_us INTEGER NOT NULL,
  data_t_s REAL,
  kind TEXT NOT NULL CHECK (kind IN ('periodic', 'final')),
  convergence TEXT NOT NULL CHECK (convergence IN ('converging', 'converged', 'not-converged')),
  method TEXT NOT NULL,
  result_json TEXT NOT NULL
) STRICT;
CREATE INDEX results_by_set ON results (sensor_set, t_us);
CREATE INDEX results_by_session ON results (session_id, t_us);
PRAGMA user_version = 3;
)sql";

// v4: API tokens (service.md "Auth"). Only the SHA-256 of a secret is kept; a revoked token
// stays (revoked_us set) so that `admin token list` shows the record and auth stays on.
constexpr const char* kMigration4 = R"sql(
CREATE TABLE tokens (
  id TEXT PRIMARY KEY NOT NULL,
  secret_sha256 TEXT NOT NULL UNIQUE CHECK (length(secret_sha256) = 64),
  scope TEXT NOT NULL,
  description TEXT NOT NULL,
  created_by TEXT NOT NULL,
  created_us INTEGER NOT NULL,
  revoked_us INTEGER  -- NULL: active
) STRICT;
PRAGMA user_version = 4;
)sql";

constexpr const char* kMigrations[kSchemaVersion] = {kMigration1, kMigration2, kMigration3,
                                                     kMigration4};

}  // namespace

Status Migrate(Connection& connection, int target) {
  ACCELPOS_ASSIGN_OR_RETURN(const std::int64_t current, connection.QueryInt("PRAGMA user_version"));
  if (current > kSchemaVersion) {
    return FailedPrecondition("database '" + connection.uri() + "' has schema version " +
                              std::to_string(current) + ", newer than this accelpos supports (" +
                              std::to_string(kSchemaVersion) +
                              "); refusing to open it (upgrade accelpos); the file is unchanged");
  }
  for (int v = static_cast<int>(current) + 1; v <= target && v <= kSchemaVersion; ++v) {
    ACCELPOS_RETURN_IF_ERROR(connection.BeginImmediate());
    Status status = connection.ExecScript(kMigrations[v - 1]);
    if (status.ok()) status = connection.Commit();
    if (!status.ok()) {
      connection.Rollback();
      return status.WithContext("migrating '" + connection.uri() + "' to schema version " +
                                std::to_string(v));
    }
  }
  return Status::Ok();
}

}  // namespace accelpos::storage::sqlite
