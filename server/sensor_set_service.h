#pragma once
// SensorSetService (proto/accelpos/v1/sensor_set.proto): create, get, list and update the
// sensor sets in storage::Store. Thin: validate, convert, call storage, map Status with
// ToGrpcStatus.
#include "accelpos/v1/sensor_set.grpc.pb.h"
#include "core/common/status.h"
#include "storage/store.h"

namespace accelpos::server {

accelpos::v1::SensorSet SensorSetToProto(const storage::SensorSet& set);
// Errors name the field under `field` ("sensor_set.units: ...").
Result<storage::SensorSet> SensorSetFromProto(const accelpos::v1::SensorSet& set,
                                              const std::string& field);

class SensorSetServiceImpl final : public accelpos::v1::SensorSetService::CallbackService {
 public:
  explicit SensorSetServiceImpl(storage::Store* store) : store_(store) {}

  grpc::ServerUnaryReactor* Create(grpc::CallbackServerContext* context,
                                   const accelpos::v1::CreateSensorSetRequest* request,
                                   accelpos::v1::SensorSetResponse* response) override;
  grpc::ServerUnaryReactor* Get(grpc::CallbackServerContext* context,
                                const accelpos::v1::GetSensorSetRequest* request,
                                accelpos::v1::SensorSetResponse* response) override;
  grpc::ServerUnaryReactor* List(grpc::CallbackServerContext* context,
                                 const accelpos::v1::ListSensorSetsRequest* request,
                                 accelpos::v1::ListSensorSetsResponse* response) override;
  grpc::ServerUnaryReactor* Update(grpc::CallbackServerContext* context,
                                   const accelpos::v1::UpdateSensorSetRequest* request,
                                   accelpos::v1::SensorSetResponse* response) override;

 private:
  storage::Store* store_;
};

}  // namespace accelpos::server
