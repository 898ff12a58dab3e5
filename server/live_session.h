#pragma once
// A live positioning session as the PositioningService holds it (private to server/).
#include <atomic>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.pb.h"
#include "core/session/session_pipeline.h"
#include "storage/store.h"

namespace accelpos::server {

// Owned by the registry, used by at most one stream at a time. `mu` guards the pipeline,
// applied_seq and closed (a stream's batches, and checkpoints or closes from other threads);
// durable_seq is raised by the storage writer thread.
struct LiveSession {
  std::string id;
  std::string sensor_set;
  nlohmann::json config;  // everything needed to rebuild the pipeline (stored with the session)
  std::mutex mu;
  std::unique_ptr<session::SessionPipeline> pipeline;
  std::uint64_t applied_seq = 0;
  std::uint64_t checkpointed_seq = 0;  // newest seq handed to the store
  double last_checkpoint_t_s = -std::numeric_limits<double>::infinity();
  std::atomic<std::uint64_t> durable_seq{0};
  std::vector<accelpos::v1::CalibrationVersionRef> versions;
  std::atomic<bool> attached{false};
  bool closed = false;
};

// The final results of every engine into `out`, stored as final results; the session's state
// becomes closed in the store. Caller holds s->mu and removes the session from the registry.
void FinalizeSessionLocked(storage::Store* store, LiveSession* s, accelpos::v1::SessionClosed* out);

}  // namespace accelpos::server
