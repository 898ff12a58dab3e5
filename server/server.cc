#include "server/server.h"

#include <chrono>
#include <cmath>
#include <filesystem>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>

#include "server/admin_service.h"
#include "server/calibration_service.h"
#include "server/positioning_service.h"
#include "server/sensor_set_service.h"
#include "server/tls.h"
#include "storage/sqlite_store.h"

namespace accelpos::server {

Result<std::unique_ptr<storage::Store>> OpenStore(const std::string& database_path) {
  const std::filesystem::path path(database_path);
  if (database_path.rfind("file:", 0) != 0 && path.has_parent_path()) {
    std::error_code ec;
    std::filesystem::create_directories(path.parent_path(), ec);
    if (ec) {
      return FailedPrecondition("cannot create the database folder " + path.parent_path().string() +
                                ": " + ec.message());
    }
  }
  ACCELPOS_ASSIGN_OR_RETURN(auto store, storage::SqliteStore::Open(database_path, {}));
  return std::unique_ptr<storage::Store>(std::move(store));
}

struct AccelposServer::Services {
  std::unique_ptr<AdminServiceImpl> admin;
  std::unique_ptr<PositioningServiceImpl> positioning;
  std::unique_ptr<CalibrationServiceImpl> calibration;
  std::unique_ptr<SensorSetServiceImpl> sensor_sets;
};

Result<std::unique_ptr<AccelposServer>> AccelposServer::Start(const ServerConfig& config) {
  ACCELPOS_RETURN_IF_ERROR(config.Validate());
  std::unique_ptr<AccelposServer> self(new AccelposServer());
  // The database first: a corrupt, future-versioned or unwritable file refuses start-up
  // with storage's message, and the health service never reports SERVING without it.
  ACCELPOS_ASSIGN_OR_RETURN(self->store_, OpenStore(config.database_path));
  ACCELPOS_ASSIGN_OR_RETURN(const bool tokens_exist, self->store_->AnyTokenExists());
  ACCELPOS_RETURN_IF_ERROR(CheckListenerExposure(config, tokens_exist));
  ACCELPOS_ASSIGN_OR_RETURN(auto credentials, MakeServerCredentials(config));
  self->metrics_ = std::make_unique<Metrics>();
  self->services_ = std::make_unique<Services>();
  self->services_->admin =
      std::make_unique<AdminServiceImpl>(self->store_.get(), config, &self->bound_address_);
  self->services_->positioning = std::make_unique<PositioningServiceImpl>(
      self->store_.get(),
      PositioningLimits{.max_batch_samples = static_cast<size_t>(config.max_batch_samples),
                        .max_sessions = static_cast<size_t>(config.max_sessions),
                        .checkpoint_every_s = config.checkpoint_every_s,
                        .periodic_every_s = config.periodic_every_s,
                        .workers = config.workers,
                        .idle_timeout_s = config.idle_timeout_s,
                        .max_upload_bytes = static_cast<size_t>(config.max_upload_bytes)},
      self->metrics_.get());
  self->services_->calibration =
      std::make_unique<CalibrationServiceImpl>(self->store_.get(), CalibrationLimits{});
  self->services_->sensor_sets = std::make_unique<SensorSetServiceImpl>(self->store_.get());

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen_address, credentials, &self->port_);
  builder.RegisterService(self->services_->admin.get());
  builder.RegisterService(self->services_->positioning.get());
  builder.RegisterService(self->services_->calibration.get());
  builder.RegisterService(self->services_->sensor_sets.get());
  // A batch is at most PositioningLimits::max_batch_samples × 8 columns of doubles (640 kB).
  builder.SetMaxReceiveMessageSize(4 * 1024 * 1024);
  // Keepalive (ServerConfig): our pings, and the enforcement policy for the clients'.
  const auto ms = [](double s) { return static_cast<int>(std::lround(s * 1000.0)); };
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, ms(config.keepalive_time_s));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ms(config.keepalive_timeout_s));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);  // keep pinging idle ones
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                             ms(config.min_client_ping_interval_s));
  self->server_ = builder.BuildAndStart();
  if (!self->server_ || self->port_ == 0) {
    return Unavailable("could not listen on " + config.listen_address +
                       " (address in use or not available)");
  }
  const auto colon = config.listen_address.rfind(':');
  self->bound_address_ = config.listen_address.substr(0, colon + 1) + std::to_string(self->port_);
  if (!config.metrics_address.empty()) {
    auto http = MetricsHttpServer::Start(config.metrics_address, self->metrics_.get());
    if (!http.ok()) return http.status();  // ~AccelposServer stops the gRPC server
    self->metrics_http_ = std::move(http).value();
    self->metrics_address_ = self->metrics_http_->address();
  }
  // Serving only once everything behind the services is ready (service.md).
  self->server_->GetHealthCheckService()->SetServingStatus(true);
  return self;
}

AccelposServer::~AccelposServer() {
  if (server_) Shutdown(std::chrono::milliseconds(0));
}

void AccelposServer::Shutdown(std::chrono::milliseconds drain_deadline) {
  if (!server_) return;
  server_->GetHealthCheckService()->SetServingStatus(false);
  services_->positioning->BeginShutdown();
  server_->Shutdown(std::chrono::system_clock::now() + drain_deadline);
  server_->Wait();
  // Every stream has ended: no session is being processed, so each one's final state can be
  // written (service.md: checkpoints at shutdown) and the gateways resume from it.
  services_->positioning->CheckpointAll();
  server_.reset();
  if (metrics_http_) metrics_http_->Stop();
}

void AccelposServer::Wait() {
  if (server_) server_->Wait();
}

}  // namespace accelpos::server
