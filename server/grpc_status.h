#pragma once
// The single mapping from accelpos::Status to grpc::Status (codes are numerically equal by
// design, core/common/status.h). Handlers never let an exception cross the gRPC boundary.
#include <grpcpp/support/status.h>

#include "core/common/status.h"

namespace accelpos::server {

inline grpc::Status ToGrpcStatus(const Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return {static_cast<grpc::StatusCode>(status.code()), status.message()};
}

}  // namespace accelpos::server
