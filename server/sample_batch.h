#pragma once
// The columnar SampleBatch of the gateway protocol (proto/accelpos/v1, service.md) and the
// core's row-wise Sample, both ways: the server reads batches, the CLI's gateway (`accelpos
// stream`), the service tests and the load benchmark write them.
#include <cstddef>
#include <vector>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::server {

// Columns → samples. Checks the column lengths first (a column unequal to t_s names itself);
// values and times are the pipeline's to check. More than max_samples → RESOURCE_EXHAUSTED.
Status SamplesFromBatch(const v1::SampleBatch& batch, std::size_t max_samples,
                        std::vector<Sample>* out);

// Appends one sample's t_s, gyro, a1x, a1y, a2x, a2y. The optional encoder column is not
// written: it is all-or-nothing per batch and gateways in the field have no encoder.
void AppendSample(const Sample& sample, v1::SampleBatch* batch);

}  // namespace accelpos::server
