#pragma once
// Server configuration: flags, mirrored by ACCELPOS_* environment variables (service.md).
#include <cstdint>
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
  // A live session's convergence history: each engine's estimate stored as a "periodic"
  // result every this many seconds of the session's data (0: final results only).
  double periodic_every_s = 10.0;
  int max_sessions = 1000;
  int max_batch_samples = 10000;
  // Session worker threads (0: one per core, std::thread::hardware_concurrency()).
  int workers = 0;
  // Seconds without a batch after which a session is checkpointed and expired (service.md;
  // a gateway may resume it later). 0: never.
  double idle_timeout_s = 300.0;
  // Recording bytes one PositioningService.Upload may send (512 MiB).
  std::int64_t max_upload_bytes = std::int64_t{512} << 20;
  // Keepalive (issue #7 "Operations"): the server pings a connection idle this long and drops
  // it when the ack is not back within keepalive_timeout_s (a gateway whose network vanished
  // without a FIN frees its session within 40 s, not at the idle timeout). It accepts client
  // pings as often as every min_client_ping_interval_s even when no data flows (an idle
  // `watch`); a client pinging faster is sent GOAWAY after two strikes. The CLI pings every
  // 20 s (client/net_common.h), twice this floor.
  double keepalive_time_s = 30.0;
  double keepalive_timeout_s = 10.0;
  double min_client_ping_interval_s = 10.0;
  // HOST:PORT of the Prometheus `/metrics` listener (port 0: any free port); empty: none.
  // Off unless asked for (--metrics or ACCELPOS_METRICS; production uses service.md's
  // 127.0.0.1:9461), so that tests starting many servers never contend for one port.
  std::string metrics_address;
  // TLS (service.md): PEM files of the server's certificate chain and private key; both or
  // neither (empty: plaintext). With tls_client_ca_path (PEM CA bundle) the server requires
  // and verifies client certificates (mutual TLS). Env ACCELPOS_TLS_CERT / _KEY / _CLIENT_CA.
  std::string tls_cert_path;
  std::string tls_key_path;
  std::string tls_client_ca_path;
  bool tls_enabled() const { return !tls_cert_path.empty(); }

  // Fills unset values from ACCELPOS_LISTEN / ACCELPOS_DB / ACCELPOS_METRICS (flags win over
  // the environment).
  void ApplyEnvironment(bool listen_from_flag, bool db_from_flag, bool metrics_from_flag = false);
  Status Validate() const;
};

// True for 127.0.0.0/8, localhost and [::1].
bool IsLoopbackHost(const std::string& host_port);

// The one rule for exposing the listener (service.md): a non-loopback address needs TLS and
// tokens (at least one token in the database), unless config.insecure.
Status CheckListenerExposure(const ServerConfig& config, bool tokens_exist);

}  // namespace accelpos::server
