#include "storage/store.h"

#include <algorithm>
#include <memory>

#include "storage/calibration_components.h"

namespace accelpos::storage {

Result<Calibration> Store::CurrentCalibration(const std::string& sensor_set) {
  return CalibrationAsOf(sensor_set, kEndOfTime);
}

Result<Calibration> Store::CalibrationAsOf(const std::string& sensor_set, TimeUs at_us) {
  ACCELPOS_ASSIGN_OR_RETURN(const SensorSet set, GetSensorSet(sensor_set));
  ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> versions,
                            VersionsInForce(sensor_set, at_us));
  return AssembleCalibration(set.id, set.raw_units, set.gravity_mps2, versions, at_us);
}

Result<Calibration> Store::CalibrationWithVersions(const std::string& sensor_set, TimeUs at_us,
                                                   const std::vector<ComponentVersion>& chosen,
                                                   std::vector<CalibrationVersion>* used) {
  ACCELPOS_ASSIGN_OR_RETURN(const SensorSet set, GetSensorSet(sensor_set));
  ACCELPOS_ASSIGN_OR_RETURN(std::vector<CalibrationVersion> versions,
                            VersionsInForce(sensor_set, at_us));
  for (std::size_t i = 0; i < chosen.size(); ++i) {
    const ComponentVersion& c = chosen[i];
    for (std::size_t j = 0; j < i; ++j) {
      if (chosen[j].component == c.component) {
        return InvalidArgument("calibration version: component '" + c.component +
                               "' is chosen twice");
      }
    }
    ACCELPOS_ASSIGN_OR_RETURN(CalibrationVersion v,
                              GetCalibrationVersion(sensor_set, c.component, c.version));
    auto in_force =
        std::find_if(versions.begin(), versions.end(),
                     [&](const CalibrationVersion& f) { return f.component == c.component; });
    if (in_force != versions.end()) {
      *in_force = std::move(v);
    } else {
      versions.push_back(std::move(v));
    }
  }
  ACCELPOS_ASSIGN_OR_RETURN(
      Calibration calibration,
      AssembleCalibration(set.id, set.raw_units, set.gravity_mps2, versions, at_us));
  if (used != nullptr) *used = std::move(versions);
  return calibration;
}

Result<Calibration> Store::AssembleCalibration(const std::string& sensor_set, RawUnits raw_units,
                                               double gravity_mps2,
                                               const std::vector<CalibrationVersion>& versions,
                                               TimeUs at_us) {
  if (versions.empty()) {
    return NotFound("sensor set '" + sensor_set + "' has no accepted calibration" +
                    (at_us == kEndOfTime ? std::string() : " at " + FormatTimeUtc(at_us)));
  }
  Calibration base;
  base.sensor_set = sensor_set;
  base.raw_units = raw_units;
  base.gravity_mps2 = gravity_mps2;
  std::vector<ComponentValue> components;
  components.reserve(versions.size());
  for (const CalibrationVersion& v : versions) {
    components.push_back({v.component, v.value, v.sigma, v.provenance});
  }
  return MergeComponents(std::move(base), components);
}

std::future<Status> Store::WriteCheckpoint(Checkpoint checkpoint) {
  auto promise = std::make_shared<std::promise<Status>>();
  std::future<Status> future = promise->get_future();
  WriteCheckpointAsync(std::move(checkpoint),
                       [promise](const Status& status) { promise->set_value(status); });
  return future;
}

}  // namespace accelpos::storage
