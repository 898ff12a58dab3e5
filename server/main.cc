// accelpos-server: the gRPC service (service.md). Prints `listening on HOST:PORT` as its first
// line so scripts and tests can start it on port 0 without races; SIGTERM/SIGINT drain.
#include <csignal>
#include <cstdio>
#include <thread>

#include <CLI/CLI.hpp>

#include "server/auth.h"
#include "server/log.h"
#include "server/server.h"

namespace {
volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }
}  // namespace

int main(int argc, char** argv) {
  accelpos::server::ServerConfig config;
  CLI::App app{"accelpos-server: accelerometer positioning and calibration service"};
  auto* listen =
      app.add_option("--listen", config.listen_address,
                     "HOST:PORT to listen on (port 0: any free port; env ACCELPOS_LISTEN)")
          ->capture_default_str();
  auto* db =
      app.add_option("--db", config.database_path,
                     "SQLite database file, created and migrated when missing (env ACCELPOS_DB)")
          ->capture_default_str();
  app.add_flag("--insecure", config.insecure,
               "allow a non-loopback listener without TLS and tokens");
  app.add_option("--drain-deadline", config.drain_deadline_s,
                 "seconds to let calls finish on SIGTERM (env ACCELPOS_DRAIN_DEADLINE)")
      ->envname("ACCELPOS_DRAIN_DEADLINE")
      ->capture_default_str();
  app.add_option("--checkpoint-every", config.checkpoint_every_s,
                 "seconds of a session's data between durable checkpoints (env "
                 "ACCELPOS_CHECKPOINT_EVERY)")
      ->envname("ACCELPOS_CHECKPOINT_EVERY")
      ->capture_default_str();
  app.add_option("--periodic-every", config.periodic_every_s,
                 "seconds of a live session's data between its stored periodic results, per "
                 "engine (0: final results only; env ACCELPOS_PERIODIC_EVERY)")
      ->envname("ACCELPOS_PERIODIC_EVERY")
      ->capture_default_str();
  app.add_option("--max-sessions", config.max_sessions, "sessions held at once")
      ->capture_default_str();
  app.add_option("--max-batch-samples", config.max_batch_samples, "samples per batch at most")
      ->capture_default_str();
  app.add_option("--workers", config.workers,
                 "session worker threads (0: one per core); each session runs on one of them")
      ->capture_default_str();
  app.add_option("--idle-timeout", config.idle_timeout_s,
                 "seconds without a batch after which a session is checkpointed and expired "
                 "(resumable; 0: never)")
      ->capture_default_str();
  app.add_option("--keepalive-time", config.keepalive_time_s,
                 "seconds of silence after which the server pings a connection")
      ->capture_default_str();
  app.add_option("--keepalive-timeout", config.keepalive_timeout_s,
                 "seconds to wait for the ping's ack before dropping the connection")
      ->capture_default_str();
  app.add_option("--min-client-ping-interval", config.min_client_ping_interval_s,
                 "seconds a client must leave between keepalive pings without data (faster: "
                 "GOAWAY); the CLI pings every 20 s")
      ->capture_default_str();
  app.add_option("--max-upload-bytes", config.max_upload_bytes,
                 "recording bytes one Upload may send")
      ->capture_default_str();
  auto* metrics =
      app.add_option("--metrics", config.metrics_address,
                     "HOST:PORT serving Prometheus /metrics (port 0: any free port; default: "
                     "none; production: 127.0.0.1:9461; env ACCELPOS_METRICS)");
  std::string backup_path;
  app.add_option("--backup", backup_path,
                 "copy the database online to FILE (sqlite3_backup) and exit");
  app.add_option("--tls-cert", config.tls_cert_path,
                 "PEM certificate chain of the server: serve TLS (env ACCELPOS_TLS_CERT)");
  app.add_option("--tls-key", config.tls_key_path,
                 "PEM private key of --tls-cert (env ACCELPOS_TLS_KEY)");
  app.add_option("--tls-client-ca", config.tls_client_ca_path,
                 "PEM CA bundle: require and verify client certificates, mutual TLS (env "
                 "ACCELPOS_TLS_CLIENT_CA)");
  std::string log_format = "text";
  std::string log_level = "info";
  app.add_option("--log-format", log_format,
                 "text, or json: one object per line with ts, level, msg and the event's fields "
                 "(session, sensor_set, ...) (env ACCELPOS_LOG_FORMAT)")
      ->envname("ACCELPOS_LOG_FORMAT")
      ->capture_default_str();
  app.add_option("--log-level", log_level,
                 "trace, debug, info, warn, error, critical or off (env ACCELPOS_LOG_LEVEL)")
      ->envname("ACCELPOS_LOG_LEVEL")
      ->capture_default_str();
  std::string create_token_scope;
  std::string create_token_description;
  app.add_option("--create-token", create_token_scope,
                 "mint a token with this scope (admin, reader, gateway:SENSOR_SET) in the "
                 "database, print its secret once, and exit (bootstrap before exposing the "
                 "server)");
  app.add_option("--token-description", create_token_description,
                 "description of the --create-token token");
  // Precedence (CLI11): the command line, then the config file, then ACCELPOS_* variables.
  app.set_config("--config", "",
                 "TOML file of flags: `name = value` per line, names without the dashes "
                 "(listen = \"0.0.0.0:50061\", db = \"/var/lib/accelpos/a.sqlite\", "
                 "idle-timeout = 600); the command line wins over it, it over ACCELPOS_* "
                 "variables (env ACCELPOS_CONFIG)")
      ->envname("ACCELPOS_CONFIG");
  app.allow_config_extras(false);  // a misspelt key is an error, not silently ignored
  CLI11_PARSE(app, argc, argv);
  {
    const auto format = accelpos::server::ParseLogFormat(log_format);
    const auto level = accelpos::server::ParseLogLevel(log_level);
    if (!format.ok() || !level.ok()) {
      std::fprintf(stderr, "accelpos-server: %s: %s\n",
                   !format.ok() ? "--log-format" : "--log-level",
                   (!format.ok() ? format.status() : level.status()).message().c_str());
      return 2;
    }
    // Logs go to stderr: stdout's first line is the `listening on HOST:PORT` contract.
    accelpos::server::ConfigureLogging(*format, *level);
  }
  config.ApplyEnvironment(listen->count() > 0, db->count() > 0, metrics->count() > 0);

  if (!backup_path.empty()) {
    auto store = accelpos::server::OpenStore(config.database_path);
    accelpos::Status s = store.ok() ? (*store)->Backup(backup_path) : store.status();
    if (!s.ok()) {
      std::fprintf(stderr, "accelpos-server: backup of %s failed: %s\n",
                   config.database_path.c_str(), s.message().c_str());
      return 1;
    }
    std::printf("backed up %s to %s\n", config.database_path.c_str(), backup_path.c_str());
    return 0;
  }

  if (!create_token_scope.empty()) {
    auto store = accelpos::server::OpenStore(config.database_path);
    auto minted = accelpos::server::MintToken(create_token_scope, create_token_description, "");
    accelpos::Status s = !store.ok()    ? store.status()
                         : !minted.ok() ? minted.status()
                                        : (*store)->CreateToken(minted->record);
    if (!s.ok()) {
      std::fprintf(stderr, "accelpos-server: --create-token: %s\n", s.message().c_str());
      return 1;
    }
    // The secret last and alone on its line, for scripts; it is not stored and not shown again.
    std::printf("created token %s (%s) in %s; its secret, shown only now:\n%s\n",
                minted->record.id.c_str(), minted->record.scope.c_str(),
                config.database_path.c_str(), minted->secret.c_str());
    return 0;
  }

  auto server = accelpos::server::AccelposServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "accelpos-server: %s\n", server.status().message().c_str());
    return 1;
  }
  std::printf("listening on %s\n", (*server)->listen_address().c_str());
  if (!(*server)->metrics_address().empty()) {
    std::printf("metrics on http://%s/metrics\n", (*server)->metrics_address().c_str());
  }
  std::fflush(stdout);
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  accelpos::server::LogInfo("shutting down", {{"drain_deadline_s", config.drain_deadline_s}});
  (*server)->Shutdown(std::chrono::milliseconds(static_cast<long>(config.drain_deadline_s * 1000)));
  return 0;
}
