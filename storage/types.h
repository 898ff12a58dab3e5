#pragma once
// Value types of the storage layer (what a Store returns). They carry no SQL: a PostgreSQL
// store would return the same types (store.h).
//
// Times are integer microseconds since 1970-01-01T00:00:00Z (UTC), so that "as of" queries
// compare exactly in SQL and in C++; FormatTimeUtc gives the ISO 8601 form for humans and
// for Provenance::created_at.

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::storage {

using TimeUs = std::int64_t;  // microseconds since the Unix epoch, UTC
inline constexpr TimeUs kEndOfTime = std::numeric_limits<TimeUs>::max();

// "2026-12-13T14:03:38.123456Z".
std::string FormatTimeUtc(TimeUs t_us);
// Accepts "YYYY-MM-DDTHH:MM:SS[.ffffff]Z" (the form FormatTimeUtc writes).
Result<TimeUs> ParseTimeUtc(const std::string& text);

// One physical sensor of a set. role: "a1".."a8" or "gyro".
struct SensorInfo {
  std::string role;
  std::string model;
  std::string serial;
  bool operator==(const SensorInfo&) const = default;
};

struct SensorSet {
  std::string id;  // the name a gateway uses (x-accelpos-sensor-set)
  std::string description;
  RawUnits raw_units = RawUnits::kVolts;  // the units its recordings and calibrations use
  double gravity_mps2 = kStandardGravityMps2;
  std::vector<SensorInfo> sensors;  // sorted by role when read back
  TimeUs created_at_us = 0;         // set by the store
  TimeUs updated_at_us = 0;         // set by the store
  bool operator==(const SensorSet&) const = default;
};

// service.md "Calibrations in force": computed versions are proposed until accepted.
enum class CalibrationStatus { kProposed, kAccepted };
const char* CalibrationStatusName(CalibrationStatus status);  // "proposed", "accepted"

// One version of one component (formats.md table: "gyro.offset", "accel.a2.bias", ...).
// Versions are never overwritten: a new value is a new row with version = previous + 1.
// Its implicit constructors are noexcept by the members' declarations; clang-tidy follows
// nlohmann::json's null construction into code that can throw only for other value types.
// NOLINTNEXTLINE(bugprone-exception-escape)
struct CalibrationVersion {
  std::int64_t id = 0;  // store-wide row id, set by the store
  std::string sensor_set;
  std::string component;
  int version = 0;  // 1, 2, ... per (sensor_set, component), set by the store
  CalibrationStatus status = CalibrationStatus::kProposed;
  nlohmann::json value;  // the component's fields, formats.md shape (calibration_components.h)
  nlohmann::json sigma;  // its standard uncertainty, same shape as the main value; null if none
  std::optional<Provenance> provenance;  // method, recording hash, samples, spread, by, details
  std::string recording_file;            // file name of the source recording, empty if none
  std::string session_id;                // session that produced it, empty for commands
  std::string created_by;                // authenticated principal, empty until auth exists
  TimeUs created_at_us = 0;              // set by the store
  std::optional<TimeUs> accepted_at_us;  // set by the store on Put/Accept
  std::string accepted_by;               // principal that accepted it
  bool operator==(const CalibrationVersion&) const = default;
};

// A (component, version) pair, e.g. what a session used.
struct ComponentVersion {
  std::string component;
  int version = 0;
  bool operator==(const ComponentVersion&) const = default;
};

enum class SessionState { kOpen, kClosed, kExpired };
const char* SessionStateName(SessionState state);  // "open", "closed", "expired"

struct SessionRecord {
  std::string id;
  std::string sensor_set;
  nlohmann::json config = nlohmann::json::object();  // the session's configuration as given
  SessionState state = SessionState::kOpen;
  std::vector<ComponentVersion> calibration_versions;  // sorted by component when read back
  std::int64_t applied_seq = 0;  // highest batch sequence processed (as of the last checkpoint)
  std::int64_t durable_seq = 0;  // highest one covered by a committed checkpoint (0: none)
  TimeUs created_at_us = 0;      // set by the store
  TimeUs updated_at_us = 0;      // set by the store
  bool operator==(const SessionRecord&) const = default;
};

// A session's serialised pipeline state; opaque bytes to storage. One per session: a newer
// checkpoint replaces the older (only the latest is needed to resume).
struct Checkpoint {
  std::string session_id;
  std::int64_t seq = 0;      // the batch sequence number the state covers
  std::string state;         // opaque bytes (std::string as a byte container)
  TimeUs written_at_us = 0;  // set by the store
  bool operator==(const Checkpoint&) const = default;
};

enum class ResultKind { kPeriodic, kFinal };
const char* ResultKindName(ResultKind kind);  // "periodic", "final"
enum class ConvergenceState { kConverging, kConverged, kNotConverged };
const char* ConvergenceStateName(ConvergenceState state);  // "converging", ...

// A position estimate of a session, kept so that a user can follow a sensor set over weeks.
struct StoredResult {
  std::int64_t id = 0;  // set by the store
  std::string session_id;
  std::string sensor_set;          // set by the store from the session
  TimeUs t_us = 0;                 // wall time of the estimate; 0 -> the store's clock
  std::optional<double> data_t_s;  // time within the session's data, s
  ResultKind kind = ResultKind::kPeriodic;
  ConvergenceState convergence = ConvergenceState::kConverging;
  PositioningResult result;  // method, estimates and their sigmas
  bool operator==(const StoredResult&) const = default;
};

// An API token (service.md "Auth"). The secret a client presents is never stored: only its
// SHA-256, so that a copy of the database (or a backup) grants nothing.
struct ApiToken {
  std::string id;             // public handle ("tk-" + 16 hex), shown by list, used by revoke
  std::string scope;          // "admin", "reader" or "gateway:<sensor_set>"
  std::string description;    // free text from the admin who created it; may be empty
  std::string secret_sha256;  // 64 lower-case hex characters: SHA-256 of the secret
  std::string created_by;     // principal that created it (empty: created offline)
  TimeUs created_at_us = 0;   // set by the store
  std::optional<TimeUs> revoked_at_us;  // set by RevokeToken; nullopt: active
  bool revoked() const { return revoked_at_us.has_value(); }
  bool operator==(const ApiToken&) const = default;
};

}  // namespace accelpos::storage
