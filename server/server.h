#pragma once
// Assembles the accelpos gRPC server: services, health (grpc.health.v1), reflection, and the
// listener. Handlers live in their own files; this file only wires them.
#include <chrono>
#include <memory>
#include <string>

#include <grpcpp/server.h>

#include "core/common/status.h"
#include "server/metrics.h"
#include "server/metrics_http.h"
#include "server/server_config.h"
#include "storage/store.h"

namespace accelpos::server {

// Opens (creating the folder and the file when missing) and migrates the SQLite database.
Result<std::unique_ptr<storage::Store>> OpenStore(const std::string& database_path);

class AccelposServer {
 public:
  // Binds and starts serving. On success the bound address (with the real port when the
  // config asked for port 0) is available from listen_address().
  static Result<std::unique_ptr<AccelposServer>> Start(const ServerConfig& config);
  ~AccelposServer();

  const std::string& listen_address() const { return bound_address_; }
  int port() const { return port_; }
  // Stops accepting, lets calls in flight finish until the deadline, then cancels them.
  void Shutdown(std::chrono::milliseconds drain_deadline);
  void Wait();
  storage::Store& store() { return *store_; }
  Metrics& metrics() { return *metrics_; }
  // HOST:PORT the `/metrics` listener bound (real port for port 0); empty when off.
  const std::string& metrics_address() const { return metrics_address_; }

 private:
  AccelposServer() = default;
  struct Services;
  // Before store_: the store's writer thread times checkpoint commits into it until the
  // store is destroyed.
  std::unique_ptr<Metrics> metrics_;
  std::unique_ptr<storage::Store> store_;  // opened, checked and migrated before serving
  std::unique_ptr<MetricsHttpServer> metrics_http_;
  std::string metrics_address_;
  std::unique_ptr<Services> services_;
  std::unique_ptr<grpc::Server> server_;
  std::string bound_address_;
  int port_ = 0;
};

}  // namespace accelpos::server
