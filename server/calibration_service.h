#pragma once
// CalibrationService (proto/accelpos/v1/calibration.proto): versioned calibrations of a
// sensor set over storage::Store (service.md "Calibrations in force"). Thin: validate,
// convert, call storage or core, map Status with ToGrpcStatus. No exception crosses the gRPC
// boundary: JSON text that does not parse is INVALID_ARGUMENT naming the field.
//
// Compute is a ServerReadReactor: chunks are appended to one buffer (bounded by
// max_recording_bytes); the procedure runs off the gRPC callback threads, on its own thread,
// once the client half-closes (at most max_concurrent_computes at a time).
#include <condition_variable>
#include <cstddef>
#include <mutex>
#include <string>

#include "accelpos/v1/calibration.grpc.pb.h"
#include "core/common/status.h"
#include "storage/store.h"

namespace accelpos::server {

struct CalibrationLimits {
  std::size_t max_recording_bytes = std::size_t{256} << 20;  // a calibration recording as CSV
  int max_concurrent_computes = 2;                           // procedures running at once
};

// The stored version as it travels (value/sigma as JSON text, times RFC 3339).
accelpos::v1::CalibrationComponentVersion VersionToProto(const storage::CalibrationVersion& v);

// Compute's work once the recording is complete (exposed for tests): parses `csv`, runs the
// procedure from the calibration in force and files each component it produced as a
// proposed version. `created_by`: the authenticated principal, stored with each version.
Result<accelpos::v1::ComputeCalibrationResponse> ComputeAndPropose(
    storage::Store* store, const accelpos::v1::ComputeCalibrationStart& start,
    const std::string& csv, const std::string& created_by = "");

class CalibrationServiceImpl final : public accelpos::v1::CalibrationService::CallbackService {
 public:
  CalibrationServiceImpl(storage::Store* store, CalibrationLimits limits)
      : store_(store), limits_(limits) {}
  // Waits for procedures still running (the server has stopped accepting calls by then).
  ~CalibrationServiceImpl() override;

  grpc::ServerUnaryReactor* Get(grpc::CallbackServerContext* context,
                                const accelpos::v1::GetCalibrationRequest* request,
                                accelpos::v1::GetCalibrationResponse* response) override;
  grpc::ServerUnaryReactor* List(grpc::CallbackServerContext* context,
                                 const accelpos::v1::ListCalibrationsRequest* request,
                                 accelpos::v1::ListCalibrationsResponse* response) override;
  grpc::ServerUnaryReactor* History(grpc::CallbackServerContext* context,
                                    const accelpos::v1::CalibrationHistoryRequest* request,
                                    accelpos::v1::CalibrationHistoryResponse* response) override;
  grpc::ServerUnaryReactor* Put(grpc::CallbackServerContext* context,
                                const accelpos::v1::PutCalibrationRequest* request,
                                accelpos::v1::PutCalibrationResponse* response) override;
  grpc::ServerReadReactor<accelpos::v1::ComputeCalibrationMessage>* Compute(
      grpc::CallbackServerContext* context,
      accelpos::v1::ComputeCalibrationResponse* response) override;
  grpc::ServerUnaryReactor* Accept(grpc::CallbackServerContext* context,
                                   const accelpos::v1::AcceptCalibrationRequest* request,
                                   accelpos::v1::AcceptCalibrationResponse* response) override;
  grpc::ServerUnaryReactor* Pin(grpc::CallbackServerContext* context,
                                const accelpos::v1::PinCalibrationRequest* request,
                                accelpos::v1::PinCalibrationResponse* response) override;

  // Used by the Compute reactor.
  storage::Store* store() { return store_; }
  const CalibrationLimits& limits() const { return limits_; }
  // Reserves a slot for one procedure; false when max_concurrent_computes are running.
  bool BeginCompute();
  void EndCompute();

 private:
  storage::Store* store_;
  CalibrationLimits limits_;
  std::mutex mu_;
  std::condition_variable idle_;
  int computing_ = 0;  // guarded by mu_
};

}  // namespace accelpos::server
