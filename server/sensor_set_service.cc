#include "server/sensor_set_service.h"

#include <cmath>
#include <exception>
#include <string>

#include "server/authorized_unary.h"

namespace accelpos::server {

namespace v1 = accelpos::v1;

namespace {

// The longest id a gateway may send as x-accelpos-sensor-set (proto comment).
constexpr std::size_t kMaxSensorSetIdChars = 128;

v1::Units UnitsToProto(RawUnits u) {
  switch (u) {
    case RawUnits::kVolts:
      return v1::UNITS_VOLTS;
    case RawUnits::kCounts:
      return v1::UNITS_COUNTS;
    case RawUnits::kSi:
      return v1::UNITS_SI;
  }
  return v1::UNITS_UNSPECIFIED;
}

}  // namespace

v1::SensorSet SensorSetToProto(const storage::SensorSet& set) {
  v1::SensorSet out;
  out.set_id(set.id);
  out.set_description(set.description);
  out.set_units(UnitsToProto(set.raw_units));
  out.set_gravity_mps2(set.gravity_mps2);
  for (const auto& s : set.sensors) {
    v1::SensorInfo* info = out.add_sensors();
    info->set_role(s.role);
    info->set_model(s.model);
    info->set_serial(s.serial);
  }
  out.set_created_at(storage::FormatTimeUtc(set.created_at_us));
  out.set_updated_at(storage::FormatTimeUtc(set.updated_at_us));
  return out;
}

Result<storage::SensorSet> SensorSetFromProto(const v1::SensorSet& set, const std::string& field) {
  storage::SensorSet out;
  if (set.id().empty()) return InvalidArgument(field + ".id: required");
  if (set.id().size() > kMaxSensorSetIdChars) {
    return InvalidArgument(field + ".id: longer than " + std::to_string(kMaxSensorSetIdChars) +
                           " characters");
  }
  out.id = set.id();
  out.description = set.description();
  switch (set.units()) {
    case v1::UNITS_VOLTS:
      out.raw_units = RawUnits::kVolts;
      break;
    case v1::UNITS_COUNTS:
      out.raw_units = RawUnits::kCounts;
      break;
    case v1::UNITS_SI:
      out.raw_units = RawUnits::kSi;
      break;
    default:
      return InvalidArgument(field + ".units: must be VOLTS, COUNTS or SI");
  }
  if (set.gravity_mps2() == 0.0) {
    out.gravity_mps2 = kStandardGravityMps2;
  } else if (!(set.gravity_mps2() > 0.0) || !std::isfinite(set.gravity_mps2())) {
    return InvalidArgument(field + ".gravity_mps2: must be > 0 (0: standard gravity)");
  } else {
    out.gravity_mps2 = set.gravity_mps2();
  }
  for (int i = 0; i < set.sensors_size(); ++i) {
    const v1::SensorInfo& s = set.sensors(i);
    if (s.role().empty()) {
      return InvalidArgument(field + ".sensors[" + std::to_string(i) + "].role: required");
    }
    out.sensors.push_back({s.role(), s.model(), s.serial()});
  }
  return out;
}

grpc::ServerUnaryReactor* SensorSetServiceImpl::Create(grpc::CallbackServerContext* context,
                                                       const v1::CreateSensorSetRequest* request,
                                                       v1::SensorSetResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kSensorSetCreate, request->sensor_set().id(), [&]() -> Status {
        ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet set,
                                  SensorSetFromProto(request->sensor_set(), "sensor_set"));
        ACCELPOS_RETURN_IF_ERROR(store_->CreateSensorSet(set));
        ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet stored, store_->GetSensorSet(set.id));
        *response->mutable_sensor_set() = SensorSetToProto(stored);
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* SensorSetServiceImpl::Get(grpc::CallbackServerContext* context,
                                                    const v1::GetSensorSetRequest* request,
                                                    v1::SensorSetResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kSensorSetGet, request->id(), [&]() -> Status {
    if (request->id().empty()) return InvalidArgument("id: required");
    ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet set, store_->GetSensorSet(request->id()));
    *response->mutable_sensor_set() = SensorSetToProto(set);
    return Status::Ok();
  });
}

grpc::ServerUnaryReactor* SensorSetServiceImpl::List(grpc::CallbackServerContext* context,
                                                     const v1::ListSensorSetsRequest*,
                                                     v1::ListSensorSetsResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kSensorSetList, {}, [&]() -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(const std::vector<storage::SensorSet> sets, store_->ListSensorSets());
    for (const auto& s : sets) *response->add_sensor_sets() = SensorSetToProto(s);
    return Status::Ok();
  });
}

grpc::ServerUnaryReactor* SensorSetServiceImpl::Update(grpc::CallbackServerContext* context,
                                                       const v1::UpdateSensorSetRequest* request,
                                                       v1::SensorSetResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kSensorSetUpdate, request->sensor_set().id(), [&]() -> Status {
        ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet set,
                                  SensorSetFromProto(request->sensor_set(), "sensor_set"));
        ACCELPOS_RETURN_IF_ERROR(store_->UpdateSensorSet(set));
        ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet stored, store_->GetSensorSet(set.id));
        *response->mutable_sensor_set() = SensorSetToProto(stored);
        return Status::Ok();
      });
}

}  // namespace accelpos::server
