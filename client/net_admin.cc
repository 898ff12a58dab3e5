// `accelpos admin token create|list|revoke`, `accelpos admin backup FILE` and
// `accelpos admin status` over AdminService (admin.proto). With --json every command prints
// one JSON object per line, the last line the result.
#include <cstdio>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "accelpos/v1/admin.grpc.pb.h"
#include "client/command_registry.h"
#include "client/net_common.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;
using Json = nlohmann::ordered_json;

struct AdminOptions {
  ServerFlags server;
  std::string scope;
  std::string description;
  std::string id;
  std::string path;
  bool include_revoked = false;
  bool json = false;
};

Json TokenJson(const v1::TokenInfo& t) {
  return {{"id", t.id()},
          {"scope", t.scope()},
          {"description", t.description()},
          {"created_by", t.created_by()},
          {"created_at", t.created_at()},
          {"revoked", t.revoked()},
          {"revoked_at", t.revoked_at()}};
}

void PrintToken(const v1::TokenInfo& t) {
  std::printf("%s  %-24s %s%s%s\n", t.id().c_str(), t.scope().c_str(), t.created_at().c_str(),
              t.revoked() ? ("  revoked " + t.revoked_at()).c_str() : "",
              t.description().empty() ? "" : ("  " + t.description()).c_str());
}

std::unique_ptr<v1::AdminService::Stub> Stub(const ServerFlags& flags) {
  return v1::AdminService::NewStub(MakeChannel(flags));
}

int RunCreate(const AdminOptions& o) {
  v1::CreateTokenRequest request;
  request.set_scope(o.scope);
  request.set_description(o.description);
  v1::CreateTokenResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->CreateToken(&context, request, &response);
  if (!st.ok()) return ExitForStatus("admin token create", o.server, st);
  if (o.json) {
    Json j = TokenJson(response.token());
    j["secret"] = response.secret();
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("created token %s (%s)\n", response.token().id().c_str(),
                response.token().scope().c_str());
    std::printf("secret (shown only now; the server keeps only its hash):\n%s\n",
                response.secret().c_str());
  }
  return kExitOk;
}

int RunList(const AdminOptions& o) {
  v1::ListTokensRequest request;
  request.set_include_revoked(o.include_revoked);
  v1::ListTokensResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->ListTokens(&context, request, &response);
  if (!st.ok()) return ExitForStatus("admin token list", o.server, st);
  Json all = Json::array();
  for (const auto& t : response.tokens()) {
    if (o.json) {
      std::printf("%s\n", TokenJson(t).dump().c_str());
    } else {
      PrintToken(t);
    }
    all.push_back(TokenJson(t));
  }
  if (o.json) {
    std::printf("%s\n", Json{{"tokens", all}}.dump().c_str());
  } else if (response.tokens_size() == 0) {
    std::printf("no tokens (every caller is admin until one is created)\n");
  }
  return kExitOk;
}

int RunRevoke(const AdminOptions& o) {
  v1::RevokeTokenRequest request;
  request.set_id(o.id);
  v1::RevokeTokenResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->RevokeToken(&context, request, &response);
  if (!st.ok()) return ExitForStatus("admin token revoke", o.server, st);
  if (o.json) {
    std::printf("%s\n", TokenJson(response.token()).dump().c_str());
  } else {
    std::printf("revoked token %s (%s) at %s\n", response.token().id().c_str(),
                response.token().scope().c_str(), response.token().revoked_at().c_str());
  }
  return kExitOk;
}

int RunBackup(const AdminOptions& o) {
  v1::BackupRequest request;
  request.set_path(o.path);
  v1::BackupResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->Backup(&context, request, &response);
  if (!st.ok()) return ExitForStatus("admin backup", o.server, st);
  if (o.json) {
    std::printf("%s\n", Json{{"path", response.path()},
                             {"bytes", response.bytes()},
                             {"duration_s", response.duration_s()}}
                            .dump()
                            .c_str());
  } else {
    std::printf("backed up to %s on the server (%lld bytes, %.3f s)\n", response.path().c_str(),
                static_cast<long long>(response.bytes()), response.duration_s());
  }
  return kExitOk;
}

int RunStatus(const AdminOptions& o) {
  v1::GetServerStatusRequest request;
  v1::GetServerStatusResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->GetServerStatus(&context, request, &response);
  if (!st.ok()) return ExitForStatus("admin status", o.server, st);
  const Json j = {{"version", response.version()},
                  {"uptime_s", response.uptime_s()},
                  {"listen_address", response.listen_address()},
                  {"database_path", response.database_path()},
                  {"tls", response.tls()},
                  {"mutual_tls", response.mutual_tls()},
                  {"tokens_required", response.tokens_required()},
                  {"principal", response.principal()},
                  {"scope", response.scope()},
                  {"client_certificate", response.client_certificate()}};
  if (o.json) {
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("accelpos-server %s on %s, up %.0f s, database %s\n", response.version().c_str(),
                response.listen_address().c_str(), response.uptime_s(),
                response.database_path().c_str());
    std::printf("tls %s, tokens %s; you are %s (%s)\n",
                response.mutual_tls() ? "mutual" : (response.tls() ? "on" : "off"),
                response.tokens_required() ? "required" : "not required (everyone is admin)",
                response.principal().c_str(), response.scope().c_str());
  }
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(admin, [](CLI::App& app) -> std::function<int()> {
  auto o = std::make_shared<AdminOptions>();
  auto* cmd = app.add_subcommand("admin", "Administer a server: tokens, backups, status");
  cmd->require_subcommand(1);

  auto* token = cmd->add_subcommand("token", "API tokens (create, list, revoke)");
  token->require_subcommand(1);
  auto* create = token->add_subcommand("create", "Mint a token; its secret is printed once");
  create
      ->add_option("--scope", o->scope, "admin, reader or gateway:SENSOR_SET (service.md \"Auth\")")
      ->required();
  create->add_option("--description", o->description, "who or what it is for");
  create->footer(
      "Example: accelpos admin token create --scope gateway:pendulum-1 --description 'gw 7'\n"
      "The first token is created on a server without tokens (everyone is admin there); from\n"
      "then on every call needs --token (or ACCELPOS_TOKEN).");

  auto* list = token->add_subcommand("list", "List the tokens (never their secrets)");
  list->add_flag("--all", o->include_revoked, "include revoked tokens");
  list->footer("Example: accelpos admin token list --all --json");

  auto* revoke = token->add_subcommand("revoke", "Revoke a token at once");
  revoke->add_option("ID", o->id, "the token's id (tk-…, from list)")->required();
  revoke->footer("Example: accelpos admin token revoke tk-0123456789abcdef");

  auto* backup = cmd->add_subcommand("backup", "Online backup of the server's database");
  backup->add_option("FILE", o->path, "path ON THE SERVER of the copy (must not exist)")
      ->required();
  backup->footer("Example: accelpos admin backup /var/backups/accelpos-2026-12-13.sqlite");

  auto* status = cmd->add_subcommand("status", "Version, uptime, TLS and who you are");
  status->footer("Example: accelpos admin status --server 127.0.0.1:50061");

  for (auto* sub : {create, list, revoke, backup, status}) {
    AddServerFlags(sub, &o->server);
    sub->add_flag("--json", o->json, "one JSON object per line, the last line the result");
  }
  return [o, create, list, revoke, backup, status]() -> int {
    if (create->parsed()) return RunCreate(*o);
    if (list->parsed()) return RunList(*o);
    if (revoke->parsed()) return RunRevoke(*o);
    if (backup->parsed()) return RunBackup(*o);
    if (status->parsed()) return RunStatus(*o);
    return kExitUsage;
  };
});

}  // namespace
}  // namespace accelpos::cli
