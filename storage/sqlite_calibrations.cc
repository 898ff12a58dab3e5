// SqliteStore: versioned calibration components, acceptance, pins and "in force" queries.
#include <map>
#include <unordered_map>
#include <utility>

#include "storage/calibration_components.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_store.h"
#include "storage/sqlite_writer.h"

namespace accelpos::storage {

using sqlite::Connection;
using sqlite::Statement;

namespace {

// Columns 0..20 of a calibration version row, in the order VersionFromRow reads them.
#define ACCELPOS_CALIBRATION_COLUMNS                                                     \
  "id, sensor_set, component, version, status, value_json, sigma_json, has_provenance, " \
  "method, recording_sha256, recording_file, samples, spread, provenance_created_at, "   \
  "produced_by, details_json, session_id, created_by, created_us, accepted_us, accepted_by "

Result<nlohmann::json> ParseStoredJson(const std::string& text, const char* what) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return DataLoss(std::string("stored ") + what + " is not valid JSON");
  return j;
}

Result<CalibrationVersion> VersionFromRow(const Statement& s) {
  CalibrationVersion v;
  v.id = s.Int(0);
  v.sensor_set = s.Text(1);
  v.component = s.Text(2);
  v.version = static_cast<int>(s.Int(3));
  v.status = s.Text(4) == "accepted" ? CalibrationStatus::kAccepted : CalibrationStatus::kProposed;
  ACCELPOS_ASSIGN_OR_RETURN(v.value, ParseStoredJson(s.Text(5), "calibration value"));
  if (!s.IsNull(6)) {
    ACCELPOS_ASSIGN_OR_RETURN(v.sigma, ParseStoredJson(s.Text(6), "calibration sigma"));
    v.sigma = CanonicalSigma(v.component, v.sigma);
  }
  if (s.Int(7) != 0) {
    Provenance p;
    p.method = s.Text(8);
    p.recording_sha256 = s.Text(9);
    p.samples = s.Int(11);
    p.spread = s.OptionalDouble(12);
    p.created_at = s.Text(13);
    p.by = s.Text(14);
    if (!s.IsNull(15)) {
      ACCELPOS_ASSIGN_OR_RETURN(p.details, ParseStoredJson(s.Text(15), "provenance details"));
    }
    v.provenance = std::move(p);
  }
  v.recording_file = s.Text(10);
  v.session_id = s.Text(16);
  v.created_by = s.Text(17);
  v.created_at_us = s.Int(18);
  v.accepted_at_us = s.OptionalInt(19);
  v.accepted_by = s.Text(20);
  return v;
}

Result<bool> SensorSetExists(Connection& c, const std::string& id) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, c.Prepare("SELECT 1 FROM sensor_sets WHERE id = ?1"));
  stmt.Bind(1, id);
  return stmt.Step();
}

Result<CalibrationVersion> ReadVersion(Connection& c, const std::string& sensor_set,
                                       const std::string& component, int version) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                            c.Prepare("SELECT " ACCELPOS_CALIBRATION_COLUMNS "FROM calibrations "
                                      "WHERE sensor_set = ?1 AND component = ?2 AND version = ?3"));
  stmt.Bind(1, sensor_set).Bind(2, component).Bind(3, version);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) {
    return NotFound("sensor set '" + sensor_set + "' has no version " + std::to_string(version) +
                    " of calibration component '" + component + "'");
  }
  return VersionFromRow(stmt);
}

Status ValidateVersionInput(const CalibrationVersion& v) {
  if (v.sensor_set.empty()) return InvalidArgument("calibration: field 'sensor_set' is empty");
  return ValidateComponent({v.component, v.value, v.sigma, v.provenance});
}

// Inserts v as the next version of its component; fills id, version, status and times.
Status InsertVersion(Connection& c, CalibrationVersion& v, bool accept, TimeUs now) {
  ACCELPOS_ASSIGN_OR_RETURN(const bool exists, SensorSetExists(c, v.sensor_set));
  if (!exists) return NotFound("sensor set '" + v.sensor_set + "' does not exist");
  {
    ACCELPOS_ASSIGN_OR_RETURN(Statement next,
                              c.Prepare("SELECT COALESCE(MAX(version), 0) + 1 FROM calibrations "
                                        "WHERE sensor_set = ?1 AND component = ?2"));
    next.Bind(1, v.sensor_set).Bind(2, v.component);
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, next.Step());
    if (!row) return Internal("no next calibration version");
    v.version = static_cast<int>(next.Int(0));
  }
  v.status = accept ? CalibrationStatus::kAccepted : CalibrationStatus::kProposed;
  v.created_at_us = now;
  v.accepted_at_us = accept ? std::optional<TimeUs>(now) : std::nullopt;
  v.accepted_by = accept ? v.created_by : std::string();
  const std::string value_text = v.value.dump();
  v.sigma = CanonicalSigma(v.component, v.sigma);
  const std::string sigma_text = v.sigma.is_null() ? std::string() : v.sigma.dump();
  const Provenance p = v.provenance.value_or(Provenance{});
  const std::string details_text = p.details.is_null() ? std::string() : p.details.dump();

  ACCELPOS_ASSIGN_OR_RETURN(
      Statement ins,
      c.Prepare("INSERT INTO calibrations (sensor_set, component, version, status, value_json, "
                "sigma_json, has_provenance, method, recording_sha256, recording_file, samples, "
                "spread, provenance_created_at, produced_by, details_json, session_id, "
                "created_by, created_us, accepted_us, accepted_by) VALUES (?1, ?2, ?3, ?4, ?5, "
                "?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20) "
                "RETURNING id"));
  ins.Bind(1, v.sensor_set).Bind(2, v.component).Bind(3, v.version);
  ins.Bind(4, CalibrationStatusName(v.status)).Bind(5, value_text);
  if (v.sigma.is_null()) {
    ins.BindNull(6);
  } else {
    ins.Bind(6, sigma_text);
  }
  ins.Bind(7, v.provenance ? 1 : 0).Bind(8, p.method).Bind(9, p.recording_sha256);
  ins.Bind(10, v.recording_file).Bind(11, p.samples).Bind(12, p.spread);
  ins.Bind(13, p.created_at).Bind(14, p.by);
  if (p.details.is_null()) {
    ins.BindNull(15);
  } else {
    ins.Bind(15, details_text);
  }
  ins.Bind(16, v.session_id).Bind(17, v.created_by).Bind(18, now);
  ins.Bind(19, v.accepted_at_us).Bind(20, v.accepted_by);
  ACCELPOS_ASSIGN_OR_RETURN(const bool row, ins.Step());
  if (!row) return Internal("INSERT ... RETURNING gave no row");
  v.id = ins.Int(0);
  return ins.Run();
}

// The pin in effect at `at_us` per component (absent: none).
Result<std::map<std::string, int>> PinsAt(Connection& c, const std::string& sensor_set,
                                          TimeUs at_us) {
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, c.Prepare("SELECT component, version FROM pin_events "
                                                      "WHERE sensor_set = ?1 AND t_us <= ?2 "
                                                      "ORDER BY component, t_us, id"));
  stmt.Bind(1, sensor_set).Bind(2, at_us);
  std::map<std::string, int> pins;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return pins;
    if (stmt.IsNull(1)) {
      pins.erase(stmt.Text(0));
    } else {
      pins[stmt.Text(0)] = static_cast<int>(stmt.Int(1));
    }
  }
}

// The versions in force at `at_us`; `c` is inside a read transaction, so that pins and
// versions come from the same snapshot.
Result<std::vector<CalibrationVersion>> VersionsInForceOn(Connection& c,
                                                          const std::string& sensor_set,
                                                          TimeUs at_us) {
  ACCELPOS_ASSIGN_OR_RETURN(const auto pins, PinsAt(c, sensor_set, at_us));
  std::vector<CalibrationVersion> out;
  {
    // Most recently accepted per component; ties (same microsecond) -> the higher version.
    // Components are enumerated by index seeks (a recursive skip scan) and each one's
    // version found by a seek on calibrations_accepted, so the cost grows with the number
    // of components, not with the length of the history.
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement stmt,
        c.Prepare("WITH RECURSIVE k(component) AS ("
                  "SELECT MIN(component) FROM calibrations WHERE sensor_set = ?1 UNION ALL "
                  "SELECT (SELECT MIN(component) FROM calibrations WHERE sensor_set = ?1 AND "
                  "component > k.component) FROM k WHERE k.component IS NOT NULL) "
                  "SELECT " ACCELPOS_CALIBRATION_COLUMNS "FROM calibrations WHERE id IN ("
                  "SELECT (SELECT c2.id FROM calibrations AS c2 WHERE c2.sensor_set = ?1 AND "
                  "c2.component = k.component AND c2.status = 'accepted' AND "
                  "c2.accepted_us <= ?2 ORDER BY c2.accepted_us DESC, c2.version DESC LIMIT 1) "
                  "FROM k WHERE k.component IS NOT NULL) ORDER BY component"));
    stmt.Bind(1, sensor_set).Bind(2, at_us);
    for (;;) {
      ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      ACCELPOS_ASSIGN_OR_RETURN(CalibrationVersion v, VersionFromRow(stmt));
      out.push_back(std::move(v));
    }
  }
  for (CalibrationVersion& v : out) {
    const auto pin = pins.find(v.component);
    if (pin != pins.end() && pin->second != v.version) {
      ACCELPOS_ASSIGN_OR_RETURN(v, ReadVersion(c, sensor_set, v.component, pin->second));
    }
  }
  return out;
}

}  // namespace

Result<CalibrationVersion> SqliteStore::FileVersion(const CalibrationVersion& input, bool accept) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store a calibration"));
  ACCELPOS_RETURN_IF_ERROR(ValidateVersionInput(input));
  CalibrationVersion v = input;
  const TimeUs now = Now();
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) {
    v = input;  // the writer may re-run a job whose group failed
    return InsertVersion(c, v, accept, now);
  }));
  return v;
}

Result<CalibrationVersion> SqliteStore::ProposeCalibration(const CalibrationVersion& v) {
  return FileVersion(v, /*accept=*/false);
}

Result<std::vector<CalibrationVersion>> SqliteStore::ProposeCalibrations(
    const std::vector<CalibrationVersion>& inputs) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store a calibration"));
  if (inputs.empty()) return InvalidArgument("calibration: no components to propose");
  for (const CalibrationVersion& v : inputs) ACCELPOS_RETURN_IF_ERROR(ValidateVersionInput(v));
  std::vector<CalibrationVersion> out;
  const TimeUs now = Now();
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) -> Status {
    out = inputs;  // the writer may re-run a job whose group failed
    for (CalibrationVersion& v : out) {
      ACCELPOS_RETURN_IF_ERROR(InsertVersion(c, v, /*accept=*/false, now));
    }
    return Status::Ok();
  }));
  return out;
}

Result<CalibrationVersion> SqliteStore::PutCalibration(const CalibrationVersion& v) {
  return FileVersion(v, /*accept=*/true);
}

Result<std::vector<CalibrationVersion>> SqliteStore::StoreCalibration(
    const Calibration& calibration, const CalibrationWriteOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("store a calibration"));
  ACCELPOS_ASSIGN_OR_RETURN(const SensorSet set, GetSensorSet(calibration.sensor_set));
  if (set.raw_units != calibration.raw_units) {
    return FailedPrecondition(std::string("calibration raw_units '") +
                              RawUnitsName(calibration.raw_units) + "' do not match sensor set '" +
                              set.id + "' (" + RawUnitsName(set.raw_units) + ")");
  }
  std::vector<CalibrationVersion> inputs;
  for (ComponentValue& cv : SplitIntoComponents(calibration)) {
    CalibrationVersion v;
    v.sensor_set = calibration.sensor_set;
    v.component = std::move(cv.component);
    v.value = std::move(cv.value);
    v.sigma = std::move(cv.sigma);
    v.provenance = std::move(cv.provenance);
    v.recording_file = options.recording_file;
    v.session_id = options.session_id;
    v.created_by = options.created_by;
    ACCELPOS_RETURN_IF_ERROR(ValidateVersionInput(v));
    inputs.push_back(std::move(v));
  }
  if (inputs.empty()) {
    return InvalidArgument("calibration for '" + calibration.sensor_set + "' has no components");
  }
  std::vector<CalibrationVersion> out;
  const TimeUs now = Now();
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) -> Status {
    out = inputs;
    for (CalibrationVersion& v : out) {
      ACCELPOS_RETURN_IF_ERROR(InsertVersion(c, v, options.accept, now));
    }
    return Status::Ok();
  }));
  return out;
}

Result<CalibrationVersion> SqliteStore::AcceptCalibration(const std::string& sensor_set,
                                                          const std::string& component, int version,
                                                          const std::string& accepted_by) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("accept a calibration"));
  CalibrationVersion out;
  const TimeUs now = Now();
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(out, ReadVersion(c, sensor_set, component, version));
    if (out.status == CalibrationStatus::kAccepted) return Status::Ok();
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c.Prepare("UPDATE calibrations SET status = 'accepted', "
                                        "accepted_us = ?2, accepted_by = ?3 WHERE id = ?1"));
    stmt.Bind(1, out.id).Bind(2, now).Bind(3, accepted_by);
    ACCELPOS_RETURN_IF_ERROR(stmt.Run());
    out.status = CalibrationStatus::kAccepted;
    out.accepted_at_us = now;
    out.accepted_by = accepted_by;
    return Status::Ok();
  }));
  return out;
}

Status SqliteStore::PinCalibration(const std::string& sensor_set, const std::string& component,
                                   int version) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("pin a calibration"));
  const TimeUs now = Now();
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(const CalibrationVersion v,
                              ReadVersion(c, sensor_set, component, version));
    if (v.status != CalibrationStatus::kAccepted) {
      return FailedPrecondition("cannot pin version " + std::to_string(version) + " of '" +
                                component + "' for sensor set '" + sensor_set +
                                "': it is proposed, accept it first");
    }
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c.Prepare("INSERT INTO pin_events (sensor_set, component, version, "
                                        "t_us) VALUES (?1, ?2, ?3, ?4)"));
    stmt.Bind(1, sensor_set).Bind(2, component).Bind(3, version).Bind(4, now);
    return stmt.Run();
  });
}

Status SqliteStore::UnpinCalibration(const std::string& sensor_set, const std::string& component) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("unpin a calibration"));
  const TimeUs now = Now();
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(const auto pins, PinsAt(c, sensor_set, kEndOfTime));
    if (pins.count(component) == 0) {
      return FailedPrecondition("calibration component '" + component + "' of sensor set '" +
                                sensor_set + "' is not pinned");
    }
    ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                              c.Prepare("INSERT INTO pin_events (sensor_set, component, version, "
                                        "t_us) VALUES (?1, ?2, NULL, ?3)"));
    stmt.Bind(1, sensor_set).Bind(2, component).Bind(3, now);
    return stmt.Run();
  });
}

Result<CalibrationVersion> SqliteStore::GetCalibrationVersion(const std::string& sensor_set,
                                                              const std::string& component,
                                                              int version) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  return ReadVersion(*c, sensor_set, component, version);
}

Result<std::vector<CalibrationVersion>> SqliteStore::CalibrationHistory(
    const std::string& sensor_set, const std::string& component) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt,
                            c->Prepare("SELECT " ACCELPOS_CALIBRATION_COLUMNS "FROM calibrations "
                                       "WHERE sensor_set = ?1 AND (?2 = '' OR component = ?2) "
                                       "ORDER BY component, version"));
  stmt.Bind(1, sensor_set).Bind(2, component);
  std::vector<CalibrationVersion> out;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return out;
    ACCELPOS_ASSIGN_OR_RETURN(CalibrationVersion v, VersionFromRow(stmt));
    out.push_back(std::move(v));
  }
}

Result<std::vector<CalibrationVersion>> SqliteStore::VersionsInForce(const std::string& sensor_set,
                                                                     TimeUs at_us) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  ACCELPOS_ASSIGN_OR_RETURN(std::vector<CalibrationVersion> out,
                            VersionsInForceOn(*c, sensor_set, at_us));
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  return out;
}

namespace {

// Current calibrations assembled on one reader connection, valid while its data_version is.
struct CurrentMemo {
  std::int64_t data_version = -1;
  std::unordered_map<std::string, Calibration> by_sensor_set;
};

}  // namespace

// One connection and one snapshot for the sensor set's units and its versions (the hot
// lookup of every session start and of the CLI). The current calibration is memoised per
// reader connection until any other connection commits (PRAGMA data_version), which also
// catches writes by other processes.
Result<Calibration> SqliteStore::CalibrationAsOf(const std::string& sensor_set, TimeUs at_us) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_RETURN_IF_ERROR(c->BeginRead());
  CurrentMemo* memo = nullptr;
  if (at_us == kEndOfTime) {
    // Read inside the transaction: the snapshot is at least as new as this data_version.
    ACCELPOS_ASSIGN_OR_RETURN(const std::int64_t data_version, c->QueryInt("PRAGMA data_version"));
    memo = std::any_cast<CurrentMemo>(&c->memo());
    if (memo == nullptr) memo = &c->memo().emplace<CurrentMemo>();
    if (memo->data_version != data_version) {
      memo->by_sensor_set.clear();
      memo->data_version = data_version;
    }
    const auto hit = memo->by_sensor_set.find(sensor_set);
    if (hit != memo->by_sensor_set.end()) {
      ACCELPOS_RETURN_IF_ERROR(c->Commit());
      return hit->second;
    }
  }
  RawUnits raw_units = RawUnits::kVolts;
  double gravity_mps2 = kStandardGravityMps2;
  {
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement stmt,
        c->Prepare("SELECT raw_units, gravity_mps2 FROM sensor_sets WHERE id = ?1"));
    stmt.Bind(1, sensor_set);
    ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
    if (!found) return NotFound("sensor set '" + sensor_set + "' does not exist");
    ACCELPOS_ASSIGN_OR_RETURN(raw_units, ParseRawUnits(stmt.Text(0)));
    gravity_mps2 = stmt.Double(1);
  }
  ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> versions,
                            VersionsInForceOn(*c, sensor_set, at_us));
  ACCELPOS_RETURN_IF_ERROR(c->Commit());
  Result<Calibration> calibration =
      AssembleCalibration(sensor_set, raw_units, gravity_mps2, versions, at_us);
  if (memo != nullptr && calibration.ok()) memo->by_sensor_set[sensor_set] = *calibration;
  return calibration;
}

}  // namespace accelpos::storage
