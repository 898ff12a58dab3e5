#pragma once
// The `/metrics` HTTP endpoint (Prometheus text format) on its own listener and thread
// (cpp-httplib), apart from the gRPC port so a scraper needs no gRPC.
#include <memory>
#include <string>
#include <thread>

#include "core/common/status.h"
#include "server/metrics.h"

namespace httplib {
class Server;
}

namespace accelpos::server {

class MetricsHttpServer {
 public:
  // Binds HOST:PORT (port 0: any free port) and serves `metrics` until Stop() or destruction.
  static Result<std::unique_ptr<MetricsHttpServer>> Start(const std::string& host_port,
                                                          const Metrics* metrics);
  ~MetricsHttpServer();
  // HOST:PORT actually bound.
  const std::string& address() const { return address_; }
  void Stop();

 private:
  MetricsHttpServer() = default;
  std::unique_ptr<httplib::Server> http_;
  std::thread thread_;
  std::string address_;
};

}  // namespace accelpos::server
