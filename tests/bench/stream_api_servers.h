#pragma once
// Two minimal PositioningService.Stream servers, one on each of gRPC's server APIs, for the
// comparison issue #7 asks for ("callback API ServerBidiReactor, or the async API if it
// measures better — measure, and say which and why"). Both do the same work per stream as the
// real server's hot path and nothing else:
//   open     → a SessionPipeline (the factory's), an `opened` reply;
//   batch    → SamplesFromBatch, Push, every estimate and convergence change the batch caused,
//              then one ack (applied_seq), one write outstanding per stream;
//   close    → the call finishes OK once its replies are written.
// No authentication, store, checkpoints, observers or metrics: the difference between the real
// server and the callback variant is what the service's own logic costs, the difference
// between the two variants what the API costs.
//
// callback: the real server's structure. gRPC's threads read and write; each batch is handed
//   to the stream's worker (a WorkerPool, sized to the cores), which processes it and starts
//   the writes; a stream queues at most 8 batches and stops reading, resuming at half.
// async: one ServerCompletionQueue per worker thread, and the worker polls it itself: a call
//   lives on the queue that accepted it, so its reads complete on its worker, which processes
//   the batch inline and starts the next read and the writes. No hand-off and no lock; a
//   stream reads its next batch only after processing one (flow control does the rest).
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "accelpos/v1/positioning.pb.h"
#include "core/common/status.h"
#include "core/session/session_pipeline.h"

namespace accelpos::bench {

enum class StreamApi { kCallback, kAsync };

using PipelineFactory =
    std::function<Result<std::unique_ptr<session::SessionPipeline>>(const v1::SessionOpen& open)>;

class StreamApiServer {
 public:
  virtual ~StreamApiServer() = default;
  // "127.0.0.1:PORT", bound when Start returned.
  virtual const std::string& address() const = 0;
  // Samples pushed through the pipelines so far (every stream).
  virtual std::uint64_t samples() const = 0;
  // Ends every call and joins the threads; the destructor calls it.
  virtual void Shutdown() = 0;
};

// Listens on a free loopback port; `workers` threads process the streams.
Result<std::unique_ptr<StreamApiServer>> StartStreamApiServer(StreamApi api, int workers,
                                                              PipelineFactory factory);

}  // namespace accelpos::bench
