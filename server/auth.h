#pragma once
// Authentication and authorisation of every accelpos rpc (service.md "Auth"), in one place.
//
// Every handler calls Authorize() (or Authenticate() then Permit(), when the sensor set a call
// acts on is known only after a lookup) before it does anything else. The token travels as
// `authorization: Bearer <secret>` request metadata on both kinds of listener: over TLS and on
// an insecure loopback listener alike the handler reads it from the client metadata, so there
// is one code path with one set of rules (a gRPC 1.51 AuthMetadataProcessor would only run
// with secure credentials, and a server interceptor cannot fail a call with a status).
//
// Rules:
//  - No token was ever created: every caller is the anonymous admin (development on
//    loopback). Once one exists (revoked ones count), every call needs a valid token.
//    grpc.health.v1 and reflection are not accelpos services and stay open.
//  - A missing, malformed, unknown or revoked token -> UNAUTHENTICATED; a valid token whose
//    scope does not allow the call -> PERMISSION_DENIED naming the scope needed.
//  - Scopes: `admin` allows everything; `reader` allows every read; `gateway:<S>` allows
//    streaming and uploading into sensor set S, closing S's sessions, and reading S's
//    sessions, results, calibrations and sensor set (a gateway may check what it feeds) —
//    nothing on other sets, no list of all sensor sets, nothing that changes calibrations,
//    sensor sets or tokens. A gateway's open/upload with create_sensor_set may create S
//    itself: the admin who minted `gateway:S` named that set.
//  - The required access of each rpc is the table RpcRules() (auth.cc); a test checks that
//    it names every method of every accelpos service.
#include <array>
#include <cstddef>
#include <string>
#include <string_view>

#include <grpcpp/server_context.h>
#include <grpcpp/support/status.h>

#include "core/common/status.h"
#include "storage/store.h"

namespace accelpos::v1 {
class GatewayMessage;
}  // namespace accelpos::v1

namespace accelpos::server {

// What a call needs.
enum class Access {
  kAuthenticated,  // any valid token (server status)
  kRead,           // reader or admin; gateway:S when the call is about sensor set S
  kGateway,        // gateway:S for sensor set S, or admin (stream, upload, close a session)
  kAdmin,          // admin only
};
const char* AccessName(Access access);

enum class Rpc {
  // PositioningService
  kStream,
  kUpload,
  kWatch,
  kGetSession,
  kListSessions,
  kCloseSession,
  kGetResults,
  // CalibrationService
  kCalibrationGet,
  kCalibrationList,
  kCalibrationHistory,
  kCalibrationPut,
  kCalibrationCompute,
  kCalibrationAccept,
  kCalibrationPin,
  // SensorSetService
  kSensorSetCreate,
  kSensorSetGet,
  kSensorSetList,
  kSensorSetUpdate,
  // AdminService
  kGetServerStatus,
  kCreateToken,
  kListTokens,
  kRevokeToken,
  kBackup,
};
inline constexpr std::size_t kRpcCount = static_cast<std::size_t>(Rpc::kBackup) + 1;

struct RpcRule {
  Rpc rpc;
  const char* method;  // gRPC full method name, "/accelpos.v1.CalibrationService/Put"
  Access access;
};
// Indexed by Rpc.
const std::array<RpcRule, kRpcCount>& RpcRules();
const RpcRule& RuleOf(Rpc rpc);

struct Scope {
  enum class Kind { kAdmin, kReader, kGateway };
  Kind kind = Kind::kReader;
  std::string sensor_set;  // kGateway only
};
// "admin", "reader" or "gateway:<sensor_set>" (sensor_set non-empty).
Result<Scope> ParseScope(std::string_view text);
std::string ScopeName(const Scope& scope);

struct Principal {
  std::string token_id;  // empty: the anonymous admin of a server without tokens
  std::string description;
  Scope scope;
  // Under mutual TLS, the verified client certificate's subject common name (its first DNS or
  // URI subject alternative name when it has no CN); empty otherwise. It identifies the
  // machine, the token grants the scope: a certificate alone authorises nothing.
  std::string client_certificate;
  // Who did it, for provenance (`by`, created_by, accepted_by) and logs:
  // "token tk-0123456789abcdef (ops laptop)", or "anonymous (no tokens configured)", plus
  // `, client certificate "gw-7"` under mutual TLS.
  std::string Name() const;
};

// The verified client certificate's name on this call (Principal::client_certificate), or
// empty when the peer presented none or the listener has no TLS.
std::string ClientCertificateName(const grpc::ServerContextBase& context);

// The caller of `context` (rules above). No store error is hidden: a database failure while
// looking a token up is UNAVAILABLE-ish (the store's code), never a silent admin.
Result<Principal> Authenticate(storage::Store* store, const grpc::ServerContextBase& context);
// Whether `principal` may make `rpc` on `sensor_set` (empty: the call names no sensor set).
Status Permit(const Principal& principal, Rpc rpc, std::string_view sensor_set);
// Authenticate + Permit: the check at the top of every handler.
Result<Principal> Authorize(storage::Store* store, const grpc::ServerContextBase& context, Rpc rpc,
                            std::string_view sensor_set = {});

// PositioningService.Stream's check, on its first message: `open` -> Stream on
// open.sensor_set; `resume` -> Stream on the stored session's sensor set (a session the store
// does not know passes here and is NOT_FOUND in the handler, for an authenticated caller).
Status AuthorizeStreamOpen(storage::Store* store, const grpc::ServerContextBase& context,
                           const accelpos::v1::GatewayMessage& first);

// The secret a client presents and the record the store keeps (only the secret's hash).
struct MintedToken {
  storage::ApiToken record;
  std::string secret;  // "apt_" + 64 hex characters (256 random bits from getrandom(2))
};
// A new token for `scope` (validated with ParseScope); nothing is stored yet.
Result<MintedToken> MintToken(std::string_view scope, std::string description,
                              std::string created_by);
// What the store keeps for a presented secret: lower-case hex SHA-256.
std::string HashTokenSecret(std::string_view secret);

}  // namespace accelpos::server
