#include "server/admin_service.h"

#include <filesystem>
#include <system_error>

#include "server/authorized_unary.h"
#include "server/log.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;

constexpr const char* kVersion = "0.1.0";
// CreateTokenRequest.description (admin.proto).
constexpr std::size_t kMaxDescriptionChars = 200;

}  // namespace

v1::TokenInfo TokenToProto(const storage::ApiToken& token) {
  v1::TokenInfo out;
  out.set_id(token.id);
  out.set_scope(token.scope);
  out.set_description(token.description);
  out.set_created_by(token.created_by);
  out.set_created_at(storage::FormatTimeUtc(token.created_at_us));
  out.set_revoked(token.revoked());
  if (token.revoked_at_us) out.set_revoked_at(storage::FormatTimeUtc(*token.revoked_at_us));
  return out;
}

AdminServiceImpl::AdminServiceImpl(storage::Store* store, const ServerConfig& config,
                                   const std::string* bound_address)
    : store_(store),
      config_(config),
      bound_address_(bound_address),
      start_(std::chrono::steady_clock::now()) {}

grpc::ServerUnaryReactor* AdminServiceImpl::GetServerStatus(grpc::CallbackServerContext* context,
                                                            const v1::GetServerStatusRequest*,
                                                            v1::GetServerStatusResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kGetServerStatus, {}, [&](const Principal& p) -> Status {
        response->set_version(kVersion);
        response->set_uptime_s(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count());
        response->set_listen_address(*bound_address_);
        response->set_database_path(config_.database_path);
        response->set_tls(config_.tls_enabled());
        response->set_mutual_tls(config_.tls_enabled() && !config_.tls_client_ca_path.empty());
        ACCELPOS_ASSIGN_OR_RETURN(const bool any, store_->AnyTokenExists());
        response->set_tokens_required(any);
        response->set_principal(p.Name());
        response->set_client_certificate(p.client_certificate);
        response->set_scope(ScopeName(p.scope));
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* AdminServiceImpl::CreateToken(grpc::CallbackServerContext* context,
                                                        const v1::CreateTokenRequest* request,
                                                        v1::CreateTokenResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kCreateToken, {}, [&](const Principal& p) -> Status {
    if (request->scope().empty()) {
      return InvalidArgument("scope: required (admin, reader or gateway:<sensor_set>)");
    }
    if (request->description().size() > kMaxDescriptionChars) {
      return InvalidArgument("description: longer than " + std::to_string(kMaxDescriptionChars) +
                             " characters");
    }
    auto minted = MintToken(request->scope(), request->description(), p.Name());
    if (!minted.ok()) return Status(minted.status().code(), "scope: " + minted.status().message());
    ACCELPOS_RETURN_IF_ERROR(store_->CreateToken(minted->record));
    // Read back for the store's created_at.
    ACCELPOS_ASSIGN_OR_RETURN(const storage::ApiToken stored,
                              store_->FindTokenBySecretSha256(minted->record.secret_sha256));
    *response->mutable_token() = TokenToProto(stored);
    response->set_secret(minted->secret);
    LogInfo("token created",
            {{"token", stored.id}, {"scope", stored.scope}, {"principal", p.Name()}});
    return Status::Ok();
  });
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListTokens(grpc::CallbackServerContext* context,
                                                       const v1::ListTokensRequest* request,
                                                       v1::ListTokensResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kListTokens, {}, [&](const Principal&) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(const std::vector<storage::ApiToken> tokens, store_->ListTokens());
    for (const auto& t : tokens) {
      if (t.revoked() && !request->include_revoked()) continue;
      *response->add_tokens() = TokenToProto(t);
    }
    return Status::Ok();
  });
}

grpc::ServerUnaryReactor* AdminServiceImpl::RevokeToken(grpc::CallbackServerContext* context,
                                                        const v1::RevokeTokenRequest* request,
                                                        v1::RevokeTokenResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kRevokeToken, {}, [&](const Principal& p) -> Status {
    if (request->id().empty()) return InvalidArgument("id: required (tk-…, see ListTokens)");
    ACCELPOS_ASSIGN_OR_RETURN(const storage::ApiToken t, store_->RevokeToken(request->id()));
    *response->mutable_token() = TokenToProto(t);
    LogInfo("token revoked", {{"token", t.id}, {"principal", p.Name()}});
    return Status::Ok();
  });
}

grpc::ServerUnaryReactor* AdminServiceImpl::Backup(grpc::CallbackServerContext* context,
                                                   const v1::BackupRequest* request,
                                                   v1::BackupResponse* response) {
  return AuthorizedUnary(store_, context, Rpc::kBackup, {}, [&](const Principal& p) -> Status {
    if (request->path().empty()) return InvalidArgument("path: required (a file on the server)");
    // Runs on the gRPC callback thread: one consistent step over the whole file, which reads
    // a WAL snapshot without blocking the writer (SqliteStore::Backup).
    const auto t0 = std::chrono::steady_clock::now();
    ACCELPOS_RETURN_IF_ERROR(store_->Backup(request->path()));
    response->set_duration_s(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    response->set_path(request->path());
    std::error_code ec;
    const auto bytes = std::filesystem::file_size(request->path(), ec);
    response->set_bytes(ec ? 0 : static_cast<std::int64_t>(bytes));
    LogInfo("database backed up", {{"path", request->path()}, {"principal", p.Name()}});
    return Status::Ok();
  });
}

}  // namespace accelpos::server
