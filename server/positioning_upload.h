#pragma once
// PositioningService.Upload (positioning_upload.cc): the work an upload does, callable without
// gRPC plumbing (tests, tools).
#include <cstddef>
#include <functional>
#include <string>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/status.h"
#include "server/metrics.h"
#include "storage/store.h"

namespace accelpos::server {

// The byte limit of one uploaded recording is PositioningLimits::max_upload_bytes (the
// server's --max-upload-bytes).

// Uploads processed at once; one more is refused with RESOURCE_EXHAUSTED (retry later).
inline constexpr int kMaxConcurrentUploads = 2;

// The checks of the start message, before any byte is accepted: sensor set named (and
// present unless create_sensor_set: NOT_FOUND), every method known (INVALID_ARGUMENT).
Status ValidateUploadStart(storage::Store* store, const accelpos::v1::UploadStart& start);

// Parses the CSV, resolves the calibration, runs the engines (core SolveWithMethod, as
// `accelpos solve` does) and stores a closed session with one final result per engine that
// succeeded; the calibration refined from the recording is filed as proposed versions (a
// failure there counts in `metrics` when given, and leaves the results standing). `cancelled`,
// when given, is polled between engines.
Result<accelpos::v1::UploadResult> ProcessUpload(storage::Store* store,
                                                 const accelpos::v1::UploadStart& start,
                                                 const std::string& csv,
                                                 const std::function<bool()>& cancelled = {},
                                                 Metrics* metrics = nullptr);

}  // namespace accelpos::server
