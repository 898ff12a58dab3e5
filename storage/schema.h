#pragma once
// The SQLite schema and its migrations, tracked with PRAGMA user_version. Version N of the
// schema is what migrations 1..N produce; each migration runs in its own transaction that
// also sets user_version, so a crash leaves the file at a whole version.

#include "core/common/status.h"
#include "storage/sqlite_connection.h"

namespace accelpos::storage::sqlite {

inline constexpr int kSchemaVersion = 4;

// Applies the migrations from the file's user_version up to `target` (tests use a smaller
// target to build older files). A file from a newer accelpos -> kFailedPrecondition.
Status Migrate(Connection& connection, int target = kSchemaVersion);

}  // namespace accelpos::storage::sqlite
