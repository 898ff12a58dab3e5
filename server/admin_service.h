#pragma once
// AdminService (proto/accelpos/v1/admin.proto): server status, API tokens (minted here, only
// their SHA-256 stored) and online backups. Every rpc authorises through server/auth.h.
#include <chrono>
#include <string>

#include "accelpos/v1/admin.grpc.pb.h"
#include "server/server_config.h"
#include "storage/store.h"

namespace accelpos::server {

// The stored record as it travels (never the secret).
accelpos::v1::TokenInfo TokenToProto(const storage::ApiToken& token);

class AdminServiceImpl final : public accelpos::v1::AdminService::CallbackService {
 public:
  // `bound_address` is filled in by the server once it listens (read at each status call).
  AdminServiceImpl(storage::Store* store, const ServerConfig& config,
                   const std::string* bound_address);

  grpc::ServerUnaryReactor* GetServerStatus(
      grpc::CallbackServerContext* context, const accelpos::v1::GetServerStatusRequest* request,
      accelpos::v1::GetServerStatusResponse* response) override;
  grpc::ServerUnaryReactor* CreateToken(grpc::CallbackServerContext* context,
                                        const accelpos::v1::CreateTokenRequest* request,
                                        accelpos::v1::CreateTokenResponse* response) override;
  grpc::ServerUnaryReactor* ListTokens(grpc::CallbackServerContext* context,
                                       const accelpos::v1::ListTokensRequest* request,
                                       accelpos::v1::ListTokensResponse* response) override;
  grpc::ServerUnaryReactor* RevokeToken(grpc::CallbackServerContext* context,
                                        const accelpos::v1::RevokeTokenRequest* request,
                                        accelpos::v1::RevokeTokenResponse* response) override;
  grpc::ServerUnaryReactor* Backup(grpc::CallbackServerContext* context,
                                   const accelpos::v1::BackupRequest* request,
                                   accelpos::v1::BackupResponse* response) override;

 private:
  storage::Store* store_;
  ServerConfig config_;
  const std::string* bound_address_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace accelpos::server
