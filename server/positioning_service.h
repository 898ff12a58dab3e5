#pragma once
// PositioningService (proto/accelpos/v1/positioning.proto): live sessions. Each Stream call
// is a ServerBidiReactor with one read and one write outstanding at a time: the next batch is
// read only after the previous one was processed, so a slow session pushes back on its
// gateway through HTTP/2 flow control instead of buffering; outbound estimates to a slow
// reader are coalesced (the newest estimate of an engine replaces a queued older one).
//
// Sessions outlive their stream (a gateway that loses its connection resumes with
// `resume {session_id}`); the registry enforces one live writer per sensor set.
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "server/metrics.h"
#include "storage/store.h"

namespace accelpos::server {

struct LiveSession;

struct PositioningLimits {
  size_t max_batch_samples = 10000;
  size_t max_sessions = 1000;
  double checkpoint_every_s = 5.0;  // seconds of session data between checkpoints
};

class PositioningServiceImpl final : public accelpos::v1::PositioningService::CallbackService {
 public:
  // `metrics`: the server's registry (outlives the service); null: counted privately.
  PositioningServiceImpl(storage::Store* store, PositioningLimits limits,
                         Metrics* metrics = nullptr)
      : store_(store), limits_(limits), metrics_(metrics ? metrics : &own_metrics_) {}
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
  // Writes a checkpoint of every live session and waits for the commits (shutdown).
  void CheckpointAll();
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
};

}  // namespace accelpos::server
