#pragma once
// PositioningService (proto/accelpos/v1/positioning.proto): live sessions. Each Stream call
// is a ServerBidiReactor (callback API) with at most one read and one write outstanding. The
// gRPC threads only read and write: every message is handed to the worker its session is
// pinned to (WorkerPool, by session id), which validates, runs the pipeline and queues the
// replies. A stream keeps at most PositioningLimits::max_queued_batches batches queued; at the
// limit it stops reading until the worker drains, so a slow session pushes back on its gateway
// through HTTP/2 flow control instead of buffering; outbound estimates and acks to a slow
// reader are coalesced (the newest of an engine, the newest ack, replaces a queued older one).
//
// Why the callback API: measured against the async one on minimal servers doing the same hot
// path (tests/bench/stream_api_servers.h, README "Pipeline and service speed"), polling a
// completion queue on each worker saved 15–18 % of the CPU per sample with the default engines
// and nothing consistent with `rls`; the saving needs a session's work on the thread of the
// queue that accepted its stream, while sessions are pinned by id so that resume, restore,
// idle expiry and checkpoints run in order on one worker.
//
// Sessions outlive their stream (a gateway that loses its connection resumes with
// `resume {session_id}`); the registry enforces one live writer per sensor set.
#include <atomic>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "server/metrics.h"
#include "server/worker_pool.h"
#include "storage/store.h"

namespace accelpos::server {

struct LiveSession;

struct PositioningLimits {
  size_t max_batch_samples = 10000;
  size_t max_sessions = 1000;
  double checkpoint_every_s = 5.0;  // seconds of session data between checkpoints
  // Seconds of session data between each engine's stored "periodic" result (the convergence
  // history `accelpos report --session` draws); 0: final results only.
  double periodic_every_s = 10.0;
  // Session worker threads (`--workers`; 0: std::thread::hardware_concurrency()).
  int workers = 0;
  // Batches a stream may have read but not yet processed; at the limit the stream stops
  // reading until its worker catches up (HTTP/2 flow control then holds the gateway back).
  size_t max_queued_batches = 8;
  // A session without a batch for this long is checkpointed and expired (service.md); its
  // gateway may resume it later from that checkpoint. 0: never (`--idle-timeout`).
  double idle_timeout_s = 300.0;
  // Recording bytes one Upload may send; beyond, RESOURCE_EXHAUSTED and nothing is stored
  // (`--max-upload-bytes`, default 512 MiB).
  size_t max_upload_bytes = size_t{512} << 20;
};

class PositioningServiceImpl final : public accelpos::v1::PositioningService::CallbackService {
 public:
  // `metrics`: the server's registry (outlives the service); null: counted privately.
  PositioningServiceImpl(storage::Store* store, PositioningLimits limits,
                         Metrics* metrics = nullptr);
  // Stops the idle sweeper, then runs what the workers have queued and joins them.
  ~PositioningServiceImpl() override;

  grpc::ServerBidiReactor<accelpos::v1::GatewayMessage, accelpos::v1::ServerMessage>* Stream(
      grpc::CallbackServerContext* context) override;
  // positioning_upload.cc
  grpc::ServerReadReactor<accelpos::v1::UploadChunk>* Upload(
      grpc::CallbackServerContext* context, accelpos::v1::UploadResult* result) override;
  // positioning_queries.cc
  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* context,
                                       const accelpos::v1::GetSessionRequest* request,
                                       accelpos::v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* context,
                                         const accelpos::v1::ListSessionsRequest* request,
                                         accelpos::v1::ListSessionsResponse* response) override;
  grpc::ServerUnaryReactor* CloseSession(grpc::CallbackServerContext* context,
                                         const accelpos::v1::CloseSessionRequest* request,
                                         accelpos::v1::SessionClosed* response) override;
  grpc::ServerUnaryReactor* GetResults(grpc::CallbackServerContext* context,
                                       const accelpos::v1::GetResultsRequest* request,
                                       accelpos::v1::GetResultsResponse* response) override;
  // watch.cc
  grpc::ServerWriteReactor<accelpos::v1::ServerMessage>* Watch(
      grpc::CallbackServerContext* context, const accelpos::v1::WatchRequest* request) override;

  // Registry operations used by the reactors (thread-safe).
  std::shared_ptr<LiveSession> FindSession(const std::string& id);
  // The live (not closed) session of a sensor set, or null.
  std::shared_ptr<LiveSession> FindLiveSessionOfSensorSet(const std::string& sensor_set);
  Status Register(const std::shared_ptr<LiveSession>& s);
  void Forget(const std::string& id);
  storage::Store* store() { return store_; }
  // Lets the workers finish what they have queued, then writes a checkpoint of every live
  // session and waits for the commits (shutdown).
  void CheckpointAll();
  // The session workers (every stream's messages run on its session's worker).
  WorkerPool& workers() { return *workers_; }
  // Checkpoints and expires every session idle for longer than limits().idle_timeout_s (the
  // sweeper calls it about every timeout / 4; on each session's own worker). Returns how many
  // were handed to their workers to be expired.
  int ExpireIdleSessions();
  // From now on every stream ends at its next message with UNAVAILABLE ("resume"), after a
  // checkpoint of its session, so gateways move on at once instead of holding the drain.
  // Watchers end at once with UNAVAILABLE.
  void BeginShutdown();
  bool shutting_down() const { return shutting_down_; }
  // A session of the store (state open) rebuilt from its configuration and last checkpoint,
  // after a server restart. NotFound when the store has no such open session.
  Result<std::shared_ptr<LiveSession>> RestoreSession(const std::string& id);
  const PositioningLimits& limits() const { return limits_; }
  Metrics& metrics() { return *metrics_; }

 private:
  storage::Store* store_;
  PositioningLimits limits_;
  Metrics own_metrics_;
  Metrics* metrics_;
  std::atomic<bool> shutting_down_{false};
  std::mutex mu_;
  std::map<std::string, std::shared_ptr<LiveSession>> sessions_;  // by session id
  std::unique_ptr<WorkerPool> workers_;
  // The idle sweeper (only with an idle timeout).
  std::mutex sweeper_mu_;
  std::condition_variable sweeper_cv_;
  bool sweeper_stop_ = false;
  std::thread sweeper_;
};

}  // namespace accelpos::server
