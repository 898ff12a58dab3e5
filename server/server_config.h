#pragma once
// Server configuration: flags, mirrored by ACCELPOS_* environment variables (service.md).
#include <string>

#include "core/common/status.h"

namespace accelpos::server {

struct ServerConfig {
  std::string listen_address = "127.0.0.1:50061";  // HOST:PORT; port 0 picks a free one
  std::string database_path = "var/accelpos.sqlite";
  bool insecure = false;  // allow a non-loopback listener without TLS and tokens
  double drain_deadline_s = 10.0;
  // service.md: a checkpoint every this many seconds of a session's data (and at a dropped
  // stream and at shutdown); durable_seq advances when one commits.
  double checkpoint_every_s = 5.0;
  int max_sessions = 1000;
  int max_batch_samples = 10000;
  // HOST:PORT of the Prometheus `/metrics` listener (port 0: any free port); empty: none.
  // Off unless asked for (--metrics or ACCELPOS_METRICS; production uses service.md's
  // 127.0.0.1:9461), so that tests starting many servers never contend for one port.
  std::string metrics_address;

  // Fills unset values from ACCELPOS_LISTEN / ACCELPOS_DB / ACCELPOS_METRICS (flags win over
  // the environment).
  void ApplyEnvironment(bool listen_from_flag, bool db_from_flag, bool metrics_from_flag = false);
  Status Validate() const;
};

// True for 127.0.0.0/8, localhost and [::1].
bool IsLoopbackHost(const std::string& host_port);

}  // namespace accelpos::server
