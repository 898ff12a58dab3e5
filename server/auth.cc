#include "server/auth.h"

#include <sys/random.h>

#include <cerrno>
#include <cstdint>
#include <cstring>

#include <fmt/format.h>

#include "accelpos/v1/positioning.pb.h"
#include "core/io/sha256.h"

namespace accelpos::server {
namespace {

// The one table of what each rpc needs (service.md "Auth"; the rules in auth.h).
constexpr std::array<RpcRule, kRpcCount> kRules = {{
    {Rpc::kStream, "/accelpos.v1.PositioningService/Stream", Access::kGateway},
    {Rpc::kUpload, "/accelpos.v1.PositioningService/Upload", Access::kGateway},
    {Rpc::kWatch, "/accelpos.v1.PositioningService/Watch", Access::kRead},
    {Rpc::kGetSession, "/accelpos.v1.PositioningService/GetSession", Access::kRead},
    {Rpc::kListSessions, "/accelpos.v1.PositioningService/ListSessions", Access::kRead},
    {Rpc::kCloseSession, "/accelpos.v1.PositioningService/CloseSession", Access::kGateway},
    {Rpc::kGetResults, "/accelpos.v1.PositioningService/GetResults", Access::kRead},
    {Rpc::kCalibrationGet, "/accelpos.v1.CalibrationService/Get", Access::kRead},
    {Rpc::kCalibrationList, "/accelpos.v1.CalibrationService/List", Access::kRead},
    {Rpc::kCalibrationHistory, "/accelpos.v1.CalibrationService/History", Access::kRead},
    {Rpc::kCalibrationPut, "/accelpos.v1.CalibrationService/Put", Access::kAdmin},
    {Rpc::kCalibrationCompute, "/accelpos.v1.CalibrationService/Compute", Access::kAdmin},
    {Rpc::kCalibrationAccept, "/accelpos.v1.CalibrationService/Accept", Access::kAdmin},
    {Rpc::kCalibrationPin, "/accelpos.v1.CalibrationService/Pin", Access::kAdmin},
    {Rpc::kSensorSetCreate, "/accelpos.v1.SensorSetService/Create", Access::kAdmin},
    {Rpc::kSensorSetGet, "/accelpos.v1.SensorSetService/Get", Access::kRead},
    {Rpc::kSensorSetList, "/accelpos.v1.SensorSetService/List", Access::kRead},
    {Rpc::kSensorSetUpdate, "/accelpos.v1.SensorSetService/Update", Access::kAdmin},
    {Rpc::kGetServerStatus, "/accelpos.v1.AdminService/GetServerStatus", Access::kAuthenticated},
    {Rpc::kCreateToken, "/accelpos.v1.AdminService/CreateToken", Access::kAdmin},
    {Rpc::kListTokens, "/accelpos.v1.AdminService/ListTokens", Access::kAdmin},
    {Rpc::kRevokeToken, "/accelpos.v1.AdminService/RevokeToken", Access::kAdmin},
    {Rpc::kBackup, "/accelpos.v1.AdminService/Backup", Access::kAdmin},
}};

// The table is indexed by Rpc: checked at compile time so that a reordering cannot misfile a
// rule.
constexpr bool TableIsIndexedByRpc() {
  for (std::size_t i = 0; i < kRules.size(); ++i) {
    if (static_cast<std::size_t>(kRules[i].rpc) != i) return false;
  }
  return true;
}
static_assert(TableIsIndexedByRpc(), "kRules must list every Rpc in enum order");

constexpr std::string_view kBearer = "bearer ";
constexpr std::string_view kSecretPrefix = "apt_";

Status RandomBytes(void* out, std::size_t n) {
  auto* p = static_cast<std::uint8_t*>(out);
  while (n > 0) {
    const ssize_t got = getrandom(p, n, 0);
    if (got < 0) {
      if (errno == EINTR) continue;
      return Internal(std::string("getrandom failed: ") + std::strerror(errno));
    }
    p += got;
    n -= static_cast<std::size_t>(got);
  }
  return Status::Ok();
}

std::string Hex(const std::uint8_t* bytes, std::size_t n) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out(2 * n, '0');
  for (std::size_t i = 0; i < n; ++i) {
    out[2 * i] = kDigits[bytes[i] >> 4];
    out[2 * i + 1] = kDigits[bytes[i] & 0xf];
  }
  return out;
}

bool StartsWithCaseInsensitive(std::string_view s, std::string_view prefix) {
  if (s.size() < prefix.size()) return false;
  for (std::size_t i = 0; i < prefix.size(); ++i) {
    const char c = s[i] >= 'A' && s[i] <= 'Z' ? static_cast<char>(s[i] - 'A' + 'a') : s[i];
    if (c != prefix[i]) return false;
  }
  return true;
}

Status Unauthenticated(std::string m) { return {StatusCode::kUnauthenticated, std::move(m)}; }
Status PermissionDenied(std::string m) { return {StatusCode::kPermissionDenied, std::move(m)}; }

}  // namespace

const char* AccessName(Access access) {
  switch (access) {
    case Access::kAuthenticated:
      return "any valid token";
    case Access::kRead:
      return "reader";
    case Access::kGateway:
      return "gateway";
    case Access::kAdmin:
      return "admin";
  }
  return "?";
}

const std::array<RpcRule, kRpcCount>& RpcRules() { return kRules; }

const RpcRule& RuleOf(Rpc rpc) { return kRules[static_cast<std::size_t>(rpc)]; }

Result<Scope> ParseScope(std::string_view text) {
  Scope scope;
  if (text == "admin") {
    scope.kind = Scope::Kind::kAdmin;
    return scope;
  }
  if (text == "reader") {
    scope.kind = Scope::Kind::kReader;
    return scope;
  }
  constexpr std::string_view kGateway = "gateway:";
  if (text.substr(0, kGateway.size()) == kGateway && text.size() > kGateway.size()) {
    scope.kind = Scope::Kind::kGateway;
    scope.sensor_set = std::string(text.substr(kGateway.size()));
    return scope;
  }
  return InvalidArgument(fmt::format(
      "scope '{}' is not one of admin, reader, gateway:<sensor_set> (service.md \"Auth\")", text));
}

std::string ScopeName(const Scope& scope) {
  switch (scope.kind) {
    case Scope::Kind::kAdmin:
      return "admin";
    case Scope::Kind::kReader:
      return "reader";
    case Scope::Kind::kGateway:
      return "gateway:" + scope.sensor_set;
  }
  return "?";
}

std::string Principal::Name() const {
  std::string name = token_id.empty()      ? "anonymous (no tokens configured)"
                     : description.empty() ? "token " + token_id
                                           : "token " + token_id + " (" + description + ")";
  if (!client_certificate.empty()) name += ", client certificate \"" + client_certificate + "\"";
  return name;
}

std::string ClientCertificateName(const grpc::ServerContextBase& context) {
  const auto auth = context.auth_context();
  // Authenticated means the TLS handshake verified the peer's chain against --tls-client-ca.
  if (!auth || !auth->IsPeerAuthenticated()) return {};
  for (const char* property : {"x509_common_name", "x509_subject_alternative_name"}) {
    const auto values = auth->FindPropertyValues(property);
    if (!values.empty()) return std::string(values.front().data(), values.front().size());
  }
  return {};
}

std::string HashTokenSecret(std::string_view secret) {
  Sha256 h;
  h.Update(secret);
  return Sha256::ToHex(h.Final());
}

Result<MintedToken> MintToken(std::string_view scope, std::string description,
                              std::string created_by) {
  ACCELPOS_ASSIGN_OR_RETURN(const Scope parsed, ParseScope(scope));
  std::uint8_t secret[32];  // 256 bits
  std::uint8_t id[8];       // 64 bits: unique enough for a handle, and not secret
  ACCELPOS_RETURN_IF_ERROR(RandomBytes(secret, sizeof secret));
  ACCELPOS_RETURN_IF_ERROR(RandomBytes(id, sizeof id));
  MintedToken t;
  t.secret = std::string(kSecretPrefix) + Hex(secret, sizeof secret);
  t.record.id = "tk-" + Hex(id, sizeof id);
  t.record.scope = ScopeName(parsed);
  t.record.description = std::move(description);
  t.record.created_by = std::move(created_by);
  t.record.secret_sha256 = HashTokenSecret(t.secret);
  return t;
}

Result<Principal> Authenticate(storage::Store* store, const grpc::ServerContextBase& context) {
  const auto& md = context.client_metadata();
  const auto it = md.find("authorization");
  std::string_view presented;
  bool has_header = false;
  if (it != md.end()) {
    has_header = true;
    presented = std::string_view(it->second.data(), it->second.size());
  }
  if (has_header && StartsWithCaseInsensitive(presented, kBearer)) {
    const std::string_view secret = presented.substr(kBearer.size());
    auto token = store->FindTokenBySecretSha256(HashTokenSecret(secret));
    if (token.ok()) {
      if (token->revoked()) {
        return Unauthenticated(fmt::format("token {} was revoked", token->id));
      }
      ACCELPOS_ASSIGN_OR_RETURN(const Scope scope, ParseScope(token->scope));
      return Principal{token->id, token->description, scope, ClientCertificateName(context)};
    }
    if (token.status().code() != StatusCode::kNotFound) return token.status();
  }
  ACCELPOS_ASSIGN_OR_RETURN(const bool any, store->AnyTokenExists());
  if (!any) {
    return Principal{"", "", Scope{Scope::Kind::kAdmin, ""}, ClientCertificateName(context)};
  }
  if (!has_header) {
    return Unauthenticated(
        "this server requires a token: send `authorization: Bearer <token>` (accelpos --token "
        "or ACCELPOS_TOKEN)");
  }
  if (!StartsWithCaseInsensitive(presented, kBearer)) {
    return Unauthenticated("the authorization metadata must be `Bearer <token>`");
  }
  return Unauthenticated("unknown token");
}

Status Permit(const Principal& principal, Rpc rpc, std::string_view sensor_set) {
  const RpcRule& rule = RuleOf(rpc);
  const Scope& scope = principal.scope;
  if (scope.kind == Scope::Kind::kAdmin) return Status::Ok();
  bool allowed = false;
  const bool own_set =
      scope.kind == Scope::Kind::kGateway && !sensor_set.empty() && sensor_set == scope.sensor_set;
  switch (rule.access) {
    case Access::kAuthenticated:
      allowed = true;
      break;
    case Access::kRead:
      allowed = scope.kind == Scope::Kind::kReader || own_set;
      break;
    case Access::kGateway:
      allowed = own_set;
      break;
    case Access::kAdmin:
      allowed = false;
      break;
  }
  if (allowed) return Status::Ok();
  std::string needed;
  switch (rule.access) {
    case Access::kRead:
      needed = sensor_set.empty() ? "reader or admin"
                                  : fmt::format("reader, gateway:{} or admin", sensor_set);
      break;
    case Access::kGateway:
      needed = fmt::format("gateway:{} or admin", sensor_set.empty() ? "<sensor_set>" : sensor_set);
      break;
    default:
      needed = "admin";
      break;
  }
  return PermissionDenied(fmt::format("{} needs scope {}; {} has scope {}", rule.method + 1, needed,
                                      principal.Name(), ScopeName(scope)));
}

Result<Principal> Authorize(storage::Store* store, const grpc::ServerContextBase& context, Rpc rpc,
                            std::string_view sensor_set) {
  ACCELPOS_ASSIGN_OR_RETURN(Principal principal, Authenticate(store, context));
  ACCELPOS_RETURN_IF_ERROR(Permit(principal, rpc, sensor_set));
  return principal;
}

Status AuthorizeStreamOpen(storage::Store* store, const grpc::ServerContextBase& context,
                           const accelpos::v1::GatewayMessage& first) {
  ACCELPOS_ASSIGN_OR_RETURN(const Principal principal, Authenticate(store, context));
  if (first.has_open()) return Permit(principal, Rpc::kStream, first.open().sensor_set());
  if (first.has_resume()) {
    auto record = store->GetSession(first.resume().session_id());
    if (!record.ok()) {
      if (record.status().code() == StatusCode::kNotFound) return Status::Ok();
      return record.status();
    }
    return Permit(principal, Rpc::kStream, record->sensor_set);
  }
  return Status::Ok();  // not an open/resume: the handler says so
}

}  // namespace accelpos::server
