// Authentication and authorisation (server/auth.h, service.md "Auth") against the real server
// on an ephemeral loopback port with a real SQLite file: the rule table covers every rpc, no
// tokens means everyone is admin, once a token exists every rpc refuses a missing, unknown
// or revoked one with UNAUTHENTICATED, each scope gets exactly the calls service.md gives it
// (PERMISSION_DENIED otherwise), tokens are stored hashed, provenance names the principal,
// and the admin backup is an intact database. TLS and mutual TLS with certificates generated
// at test time by tests/data/tls/make_test_certs.sh.
#include "server/auth.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <google/protobuf/descriptor.h>
#include <grpcpp/grpcpp.h>

#include "accelpos/v1/admin.grpc.pb.h"
#include "accelpos/v1/calibration.grpc.pb.h"
#include "accelpos/v1/positioning.grpc.pb.h"
#include "accelpos/v1/sensor_set.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server/server.h"
#include "storage/sqlite_store.h"
#include "tests/server/server_testing.h"
#include "tests/server/tls_testing.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;
using server_testing::TempDbPath;
using ::testing::HasSubstr;

// Generous for a loaded 2-core machine; a refusal comes back in milliseconds.
constexpr auto kCallDeadline = std::chrono::seconds(20);

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void Prepare(grpc::ClientContext* context, const std::string& token) {
  context->set_deadline(std::chrono::system_clock::now() + kCallDeadline);
  if (!token.empty()) context->AddMetadata("authorization", "Bearer " + token);
}

bool IsAuthCode(const grpc::Status& st) {
  return st.error_code() == grpc::StatusCode::UNAUTHENTICATED ||
         st.error_code() == grpc::StatusCode::PERMISSION_DENIED;
}

// ---- The table and the pure rules

TEST(AuthRules, TableNamesEveryMethodOfEveryAccelposService) {
  std::set<std::string> in_proto;
  for (const char* service : {"accelpos.v1.PositioningService", "accelpos.v1.CalibrationService",
                              "accelpos.v1.SensorSetService", "accelpos.v1.AdminService"}) {
    const auto* d = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(service);
    ASSERT_NE(d, nullptr) << service;
    for (int i = 0; i < d->method_count(); ++i) {
      in_proto.insert("/" + std::string(service) + "/" + d->method(i)->name());
    }
  }
  std::set<std::string> in_table;
  for (const RpcRule& r : RpcRules()) in_table.insert(r.method);
  EXPECT_EQ(in_table, in_proto);
  EXPECT_EQ(in_table.size(), kRpcCount);  // no method listed twice
}

TEST(AuthScope, ParsesTheThreeScopesAndRefusesOthers) {
  EXPECT_EQ(ParseScope("admin")->kind, Scope::Kind::kAdmin);
  EXPECT_EQ(ParseScope("reader")->kind, Scope::Kind::kReader);
  const auto g = ParseScope("gateway:rig-1");
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->kind, Scope::Kind::kGateway);
  EXPECT_EQ(g->sensor_set, "rig-1");
  EXPECT_EQ(ScopeName(*g), "gateway:rig-1");
  for (const char* bad : {"", "gateway:", "gateway", "Admin", "writer", "reader "}) {
    const auto s = ParseScope(bad);
    EXPECT_EQ(s.status().code(), StatusCode::kInvalidArgument) << "'" << bad << "'";
  }
}

TEST(AuthPermit, DeniedCallsNameTheScopeNeeded) {
  const Principal reader{"tk-r", "dashboards", Scope{Scope::Kind::kReader, ""}, ""};
  const Status s = Permit(reader, Rpc::kCalibrationPut, "rig");
  EXPECT_EQ(s.code(), StatusCode::kPermissionDenied);
  EXPECT_THAT(s.message(), HasSubstr("admin"));
  EXPECT_THAT(s.message(), HasSubstr("CalibrationService/Put"));
  const Principal gateway{"tk-g", "", Scope{Scope::Kind::kGateway, "rig"}, ""};
  const Status g = Permit(gateway, Rpc::kStream, "other");
  EXPECT_EQ(g.code(), StatusCode::kPermissionDenied);
  EXPECT_THAT(g.message(), HasSubstr("gateway:other"));
  // A gateway token never acts on "no sensor set" (e.g. listing every set).
  EXPECT_EQ(Permit(gateway, Rpc::kSensorSetList, "").code(), StatusCode::kPermissionDenied);
}

TEST(AuthTokens, MintedSecretsAreLongRandomAndOnlyTheirHashIsKept) {
  const auto a = MintToken("reader", "a", "");
  const auto b = MintToken("reader", "b", "");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->secret.size(), 4u + 64u);  // "apt_" + 256 bits in hex
  EXPECT_NE(a->secret, b->secret);
  EXPECT_NE(a->record.id, b->record.id);
  EXPECT_EQ(a->record.secret_sha256, HashTokenSecret(a->secret));
  EXPECT_EQ(a->record.secret_sha256.find(a->secret.substr(4)), std::string::npos);
  EXPECT_EQ(MintToken("root", "", "").status().code(), StatusCode::kInvalidArgument);
}

// ---- The real server

class AuthServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    db_path_ = TempDbPath(std::string("auth-") +
                          ::testing::UnitTest::GetInstance()->current_test_info()->name());
    config.database_path = db_path_;
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
    channel_ = grpc::CreateChannel(server_->listen_address(), grpc::InsecureChannelCredentials());
    // Two sensor sets with a closed session each, made while everyone is admin.
    for (const char* set : {"rig", "other"}) {
      const auto id = OpenAndCloseSession(set, "");
      ASSERT_FALSE(id.empty()) << set;
      session_of_[set] = id;
    }
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(500));
  }

  // Opens a session on `set` (created when missing) and closes it; its id, or "".
  std::string OpenAndCloseSession(const std::string& set, const std::string& token,
                                  grpc::Status* status = nullptr) {
    grpc::ClientContext context;
    Prepare(&context, token);
    auto stream = v1::PositioningService::NewStub(channel_)->Stream(&context);
    v1::GatewayMessage open;
    open.mutable_open()->set_sensor_set(set);
    open.mutable_open()->set_units(v1::UNITS_SI);
    open.mutable_open()->set_nominal_rate_hz(100.0);
    open.mutable_open()->set_create_sensor_set(true);
    stream->Write(open);
    v1::ServerMessage m;
    std::string id;
    if (stream->Read(&m) && m.has_opened()) {
      id = m.opened().session_id();
      v1::GatewayMessage close;
      close.mutable_close();
      stream->Write(close);
      while (stream->Read(&m) && !m.has_closed()) {
      }
    }
    stream->WritesDone();
    const grpc::Status st = stream->Finish();
    if (status) *status = st;
    return id;
  }

  // A token minted through the admin rpc (with `admin_token`, "" while none exist).
  std::string CreateToken(const std::string& scope, const std::string& admin_token,
                          const std::string& description = "", v1::TokenInfo* info = nullptr) {
    grpc::ClientContext context;
    Prepare(&context, admin_token);
    v1::CreateTokenRequest request;
    request.set_scope(scope);
    request.set_description(description);
    v1::CreateTokenResponse response;
    const grpc::Status st =
        v1::AdminService::NewStub(channel_)->CreateToken(&context, request, &response);
    EXPECT_TRUE(st.ok()) << st.error_message();
    if (info) *info = response.token();
    return response.secret();
  }

  // Calls `rpc` with minimal arguments about sensor set `set`: the status tells whether the
  // call got past authorisation (any code but UNAUTHENTICATED / PERMISSION_DENIED).
  grpc::Status Call(Rpc rpc, const std::string& token, const std::string& set) {
    grpc::ClientContext context;
    Prepare(&context, token);
    auto positioning = v1::PositioningService::NewStub(channel_);
    auto calibration = v1::CalibrationService::NewStub(channel_);
    auto sensor_sets = v1::SensorSetService::NewStub(channel_);
    auto admin = v1::AdminService::NewStub(channel_);
    const std::string session = session_of_.count(set) ? session_of_[set] : "s-unknown";
    switch (rpc) {
      case Rpc::kStream: {
        grpc::Status st;
        OpenAndCloseSession(set, token, &st);
        return st;
      }
      case Rpc::kUpload: {
        v1::UploadResult result;
        auto writer = positioning->Upload(&context, &result);
        v1::UploadChunk start;
        start.mutable_start()->set_sensor_set(set);
        writer->Write(start);
        writer->WritesDone();
        return writer->Finish();  // allowed: INVALID_ARGUMENT (no CSV)
      }
      case Rpc::kWatch: {
        v1::WatchRequest request;
        request.set_sensor_set(set);
        auto reader = positioning->Watch(&context, request);
        v1::ServerMessage m;
        while (reader->Read(&m)) {
        }
        return reader->Finish();  // allowed: NOT_FOUND (no live session)
      }
      case Rpc::kGetSession: {
        v1::GetSessionRequest r;
        r.set_session_id(session);
        v1::SessionInfo out;
        return positioning->GetSession(&context, r, &out);
      }
      case Rpc::kListSessions: {
        v1::ListSessionsRequest r;
        r.set_sensor_set(set);
        v1::ListSessionsResponse out;
        return positioning->ListSessions(&context, r, &out);
      }
      case Rpc::kCloseSession: {
        v1::CloseSessionRequest r;
        r.set_session_id(session);
        v1::SessionClosed out;
        return positioning->CloseSession(&context, r, &out);  // allowed: closed already
      }
      case Rpc::kGetResults: {
        v1::GetResultsRequest r;
        r.set_sensor_set(set);
        v1::GetResultsResponse out;
        return positioning->GetResults(&context, r, &out);
      }
      case Rpc::kCalibrationGet: {
        v1::GetCalibrationRequest r;
        r.set_sensor_set(set);
        v1::GetCalibrationResponse out;
        return calibration->Get(&context, r, &out);
      }
      case Rpc::kCalibrationList: {
        v1::ListCalibrationsRequest r;
        r.set_sensor_set(set);
        v1::ListCalibrationsResponse out;
        return calibration->List(&context, r, &out);
      }
      case Rpc::kCalibrationHistory: {
        v1::CalibrationHistoryRequest r;
        r.set_sensor_set(set);
        v1::CalibrationHistoryResponse out;
        return calibration->History(&context, r, &out);
      }
      case Rpc::kCalibrationPut: {
        v1::PutCalibrationRequest r;
        r.set_sensor_set(set);
        r.mutable_component()->set_component("gyro.offset");
        r.mutable_component()->set_value_json(R"({"offset": 0.001, "offset_drift_per_s": 0})");
        v1::PutCalibrationResponse out;
        return calibration->Put(&context, r, &out);
      }
      case Rpc::kCalibrationCompute: {
        v1::ComputeCalibrationResponse out;
        auto writer = calibration->Compute(&context, &out);
        v1::ComputeCalibrationMessage start;
        start.mutable_start()->set_sensor_set(set);
        start.mutable_start()->set_kind("gyro-offset");
        start.mutable_start()->set_units(v1::UNITS_SI);
        writer->Write(start);
        writer->WritesDone();
        return writer->Finish();  // allowed: INVALID_ARGUMENT (no CSV)
      }
      case Rpc::kCalibrationAccept: {
        v1::AcceptCalibrationRequest r;
        r.set_sensor_set(set);
        r.set_component("gyro.offset");
        r.set_version(99);
        v1::AcceptCalibrationResponse out;
        return calibration->Accept(&context, r, &out);  // allowed: NOT_FOUND
      }
      case Rpc::kCalibrationPin: {
        v1::PinCalibrationRequest r;
        r.set_sensor_set(set);
        r.set_component("gyro.offset");
        r.set_version(99);
        v1::PinCalibrationResponse out;
        return calibration->Pin(&context, r, &out);  // allowed: NOT_FOUND
      }
      case Rpc::kSensorSetCreate: {
        v1::CreateSensorSetRequest r;
        r.mutable_sensor_set()->set_id(set);
        r.mutable_sensor_set()->set_units(v1::UNITS_SI);
        v1::SensorSetResponse out;
        return sensor_sets->Create(&context, r, &out);  // allowed: ALREADY_EXISTS
      }
      case Rpc::kSensorSetGet: {
        v1::GetSensorSetRequest r;
        r.set_id(set);
        v1::SensorSetResponse out;
        return sensor_sets->Get(&context, r, &out);
      }
      case Rpc::kSensorSetList: {
        v1::ListSensorSetsRequest r;
        v1::ListSensorSetsResponse out;
        return sensor_sets->List(&context, r, &out);
      }
      case Rpc::kSensorSetUpdate: {
        v1::UpdateSensorSetRequest r;
        r.mutable_sensor_set()->set_id(set);
        r.mutable_sensor_set()->set_units(v1::UNITS_SI);
        v1::SensorSetResponse out;
        return sensor_sets->Update(&context, r, &out);
      }
      case Rpc::kGetServerStatus: {
        v1::GetServerStatusRequest r;
        v1::GetServerStatusResponse out;
        return admin->GetServerStatus(&context, r, &out);
      }
      case Rpc::kCreateToken: {
        v1::CreateTokenRequest r;
        r.set_scope("reader");
        v1::CreateTokenResponse out;
        return admin->CreateToken(&context, r, &out);
      }
      case Rpc::kListTokens: {
        v1::ListTokensRequest r;
        v1::ListTokensResponse out;
        return admin->ListTokens(&context, r, &out);
      }
      case Rpc::kRevokeToken: {
        v1::RevokeTokenRequest r;
        r.set_id("tk-unknown");
        v1::RevokeTokenResponse out;
        return admin->RevokeToken(&context, r, &out);  // allowed: NOT_FOUND
      }
      case Rpc::kBackup: {
        v1::BackupRequest r;
        r.set_path(db_path_ + ".backup-" + std::to_string(backups_++));
        v1::BackupResponse out;
        return admin->Backup(&context, r, &out);
      }
    }
    return {grpc::StatusCode::INTERNAL, "unknown rpc"};
  }

  std::string db_path_;
  std::unique_ptr<AccelposServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::map<std::string, std::string> session_of_;  // sensor set -> a closed session of it
  int backups_ = 0;
};

TEST_F(AuthServerTest, WithoutTokensEveryCallerIsAdmin) {
  // CreateToken last: the first token turns authentication on.
  for (const RpcRule& rule : RpcRules()) {
    if (rule.rpc == Rpc::kCreateToken) continue;
    const grpc::Status st = Call(rule.rpc, "", "rig");
    EXPECT_FALSE(IsAuthCode(st)) << rule.method << ": " << st.error_message();
  }
  // A token sent to a server without tokens is ignored, not refused.
  EXPECT_FALSE(IsAuthCode(Call(Rpc::kSensorSetList, "apt_not-a-token", "")));
  {
    grpc::ClientContext context;
    Prepare(&context, "");
    v1::GetServerStatusResponse status;
    ASSERT_TRUE(v1::AdminService::NewStub(channel_)->GetServerStatus(&context, {}, &status).ok());
    EXPECT_FALSE(status.tokens_required());
    EXPECT_EQ(status.scope(), "admin");
    EXPECT_THAT(status.principal(), HasSubstr("anonymous"));
  }
  EXPECT_TRUE(Call(Rpc::kCreateToken, "", "").ok());
  EXPECT_EQ(Call(Rpc::kSensorSetList, "", "").error_code(), grpc::StatusCode::UNAUTHENTICATED);
}

TEST_F(AuthServerTest, OnceATokenExistsEveryRpcRefusesMissingOrUnknownTokens) {
  const std::string admin = CreateToken("admin", "");
  ASSERT_FALSE(admin.empty());
  for (const RpcRule& rule : RpcRules()) {
    SCOPED_TRACE(rule.method);
    EXPECT_EQ(Call(rule.rpc, "", "rig").error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(Call(rule.rpc, "apt_0000", "rig").error_code(), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_FALSE(IsAuthCode(Call(rule.rpc, admin, "rig")));
  }
  // Health stays open (container health checks carry no token).
  grpc::ClientContext context;
  Prepare(&context, "");
  grpc::health::v1::HealthCheckResponse health;
  EXPECT_TRUE(grpc::health::v1::Health::NewStub(channel_)->Check(&context, {}, &health).ok());
  // A header that is not a bearer token is refused too.
  grpc::ClientContext basic;
  basic.set_deadline(std::chrono::system_clock::now() + kCallDeadline);
  basic.AddMetadata("authorization", "Basic " + admin);
  v1::ListSensorSetsResponse sets;
  const grpc::Status st = v1::SensorSetService::NewStub(channel_)->List(&basic, {}, &sets);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(st.error_message(), HasSubstr("Bearer"));
}

TEST_F(AuthServerTest, EachScopeGetsExactlyTheCallsServiceMdGivesIt) {
  const std::string admin = CreateToken("admin", "");
  const std::string reader = CreateToken("reader", admin);
  const std::string gateway = CreateToken("gateway:rig", admin);
  // service.md "Auth", spelled out independently of the server's table.
  const std::set<Rpc> reads = {
      Rpc::kWatch,          Rpc::kGetSession,      Rpc::kListSessions,       Rpc::kGetResults,
      Rpc::kCalibrationGet, Rpc::kCalibrationList, Rpc::kCalibrationHistory, Rpc::kSensorSetGet,
      Rpc::kSensorSetList,  Rpc::kGetServerStatus};
  const std::set<Rpc> gateway_own = {Rpc::kStream,          Rpc::kUpload,
                                     Rpc::kCloseSession,    Rpc::kWatch,
                                     Rpc::kGetSession,      Rpc::kListSessions,
                                     Rpc::kGetResults,      Rpc::kCalibrationGet,
                                     Rpc::kCalibrationList, Rpc::kCalibrationHistory,
                                     Rpc::kSensorSetGet,    Rpc::kGetServerStatus};
  const std::set<Rpc> gateway_other = {Rpc::kGetServerStatus};
  struct Case {
    const char* who;
    const std::string& token;
    const char* set;
    std::set<Rpc> allowed;
  };
  std::set<Rpc> all;
  for (const RpcRule& r : RpcRules()) all.insert(r.rpc);
  const std::vector<Case> cases = {{"reader", reader, "rig", reads},
                                   {"gateway:rig on rig", gateway, "rig", gateway_own},
                                   {"gateway:rig on other", gateway, "other", gateway_other},
                                   {"admin", admin, "other", all}};
  for (const Case& c : cases) {
    for (const RpcRule& rule : RpcRules()) {
      SCOPED_TRACE(std::string(c.who) + " " + rule.method);
      const grpc::Status st = Call(rule.rpc, c.token, c.set);
      if (c.allowed.count(rule.rpc)) {
        EXPECT_FALSE(IsAuthCode(st)) << st.error_message();
      } else {
        EXPECT_EQ(st.error_code(), grpc::StatusCode::PERMISSION_DENIED) << st.error_message();
      }
    }
  }
}

TEST_F(AuthServerTest, GatewayMayResumeOnlyItsOwnSetsSessions) {
  const std::string admin = CreateToken("admin", "");
  const std::string rig_gateway = CreateToken("gateway:rig", admin);
  const std::string other_gateway = CreateToken("gateway:other", admin);
  // A live session of rig, left open (its stream ends without close).
  std::string session;
  {
    grpc::ClientContext context;
    Prepare(&context, rig_gateway);
    auto stream = v1::PositioningService::NewStub(channel_)->Stream(&context);
    v1::GatewayMessage open;
    open.mutable_open()->set_sensor_set("rig");
    open.mutable_open()->set_units(v1::UNITS_SI);
    open.mutable_open()->set_nominal_rate_hz(100.0);
    ASSERT_TRUE(stream->Write(open));
    v1::ServerMessage m;
    ASSERT_TRUE(stream->Read(&m));
    ASSERT_TRUE(m.has_opened());
    session = m.opened().session_id();
    stream->WritesDone();
    stream->Finish();
  }
  auto resume = [&](const std::string& token) {
    grpc::ClientContext context;
    Prepare(&context, token);
    auto stream = v1::PositioningService::NewStub(channel_)->Stream(&context);
    v1::GatewayMessage r;
    r.mutable_resume()->set_session_id(session);
    stream->Write(r);
    v1::ServerMessage m;
    const bool opened = stream->Read(&m) && m.has_opened() && m.opened().resumed();
    stream->WritesDone();
    const grpc::Status st = stream->Finish();
    return opened ? grpc::Status::OK : st;
  };
  const grpc::Status denied = resume(other_gateway);
  EXPECT_EQ(denied.error_code(), grpc::StatusCode::PERMISSION_DENIED) << denied.error_message();
  EXPECT_THAT(denied.error_message(), HasSubstr("gateway:rig"));
  // The refused resume did not take the session: its own gateway resumes it.
  const grpc::Status ok = resume(rig_gateway);
  EXPECT_TRUE(ok.ok()) << ok.error_message();
}

TEST_F(AuthServerTest, RevokedTokenIsRefusedAtItsNextCall) {
  const std::string admin = CreateToken("admin", "");
  v1::TokenInfo info;
  const std::string reader = CreateToken("reader", admin, "dashboard", &info);
  EXPECT_TRUE(Call(Rpc::kSensorSetList, reader, "").ok());
  grpc::ClientContext context;
  Prepare(&context, admin);
  v1::RevokeTokenRequest request;
  request.set_id(info.id());
  v1::RevokeTokenResponse response;
  ASSERT_TRUE(v1::AdminService::NewStub(channel_)->RevokeToken(&context, request, &response).ok());
  EXPECT_TRUE(response.token().revoked());
  EXPECT_FALSE(response.token().revoked_at().empty());
  const grpc::Status st = Call(Rpc::kSensorSetList, reader, "");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(st.error_message(), HasSubstr("revoked"));
  EXPECT_TRUE(Call(Rpc::kSensorSetList, admin, "").ok());
}

TEST_F(AuthServerTest, SecretsAreStoredHashedAndNeverListed) {
  v1::TokenInfo info;
  const std::string admin = CreateToken("admin", "", "ops laptop", &info);
  const std::string gateway = CreateToken("gateway:rig", admin);
  ASSERT_EQ(admin.rfind("apt_", 0), 0u);
  {
    grpc::ClientContext context;
    Prepare(&context, admin);
    v1::ListTokensResponse list;
    ASSERT_TRUE(v1::AdminService::NewStub(channel_)->ListTokens(&context, {}, &list).ok());
    ASSERT_EQ(list.tokens_size(), 2);
    EXPECT_EQ(list.tokens(0).id(), info.id());
    EXPECT_EQ(list.tokens(0).description(), "ops laptop");
    EXPECT_THAT(list.tokens(1).created_by(), HasSubstr(info.id()));
    const std::string wire = list.SerializeAsString();
    EXPECT_EQ(wire.find(admin.substr(4)), std::string::npos);
    EXPECT_EQ(wire.find(gateway.substr(4)), std::string::npos);
  }
  // The file (and its WAL, where recent pages live) holds the hashes, never the secrets.
  server_->Shutdown(std::chrono::milliseconds(500));
  server_.reset();
  const std::string bytes = ReadBytes(db_path_) + ReadBytes(db_path_ + "-wal");
  for (const std::string& secret : {admin, gateway}) {
    EXPECT_EQ(bytes.find(secret.substr(4)), std::string::npos);
    EXPECT_NE(bytes.find(HashTokenSecret(secret)), std::string::npos);
  }
}

TEST_F(AuthServerTest, CalibrationProvenanceNamesTheAuthenticatedPrincipal) {
  v1::TokenInfo info;
  const std::string admin = CreateToken("admin", "", "calibration bench", &info);
  grpc::ClientContext context;
  Prepare(&context, admin);
  v1::PutCalibrationRequest r;
  r.set_sensor_set("rig");
  r.mutable_component()->set_component("gyro.offset");
  r.mutable_component()->set_value_json(R"({"offset": 0.001, "offset_drift_per_s": 0})");
  v1::PutCalibrationResponse out;
  const grpc::Status st = v1::CalibrationService::NewStub(channel_)->Put(&context, r, &out);
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_EQ(out.versions_size(), 1);
  EXPECT_THAT(out.versions(0).created_by(), HasSubstr(info.id()));
  EXPECT_THAT(out.versions(0).created_by(), HasSubstr("calibration bench"));
  EXPECT_EQ(out.versions(0).accepted_by(), out.versions(0).created_by());
}

TEST_F(AuthServerTest, AdminBackupIsAnIntactCopyAndRefusesToOverwrite) {
  const std::string admin = CreateToken("admin", "");
  const std::string path = db_path_ + ".backup";
  std::filesystem::remove(path);
  v1::BackupRequest request;
  request.set_path(path);
  v1::BackupResponse response;
  {
    grpc::ClientContext context;
    Prepare(&context, admin);
    const grpc::Status st =
        v1::AdminService::NewStub(channel_)->Backup(&context, request, &response);
    ASSERT_TRUE(st.ok()) << st.error_message();
  }
  EXPECT_EQ(response.path(), path);
  EXPECT_EQ(response.bytes(), static_cast<std::int64_t>(std::filesystem::file_size(path)));
  {
    grpc::ClientContext context;
    Prepare(&context, admin);
    EXPECT_EQ(
        v1::AdminService::NewStub(channel_)->Backup(&context, request, &response).error_code(),
        grpc::StatusCode::ALREADY_EXISTS);
  }
  storage::StoreOptions options;
  options.full_integrity_check = true;  // PRAGMA integrity_check at open
  auto copy = storage::SqliteStore::Open(path, options);
  ASSERT_TRUE(copy.ok()) << copy.status().ToString();
  EXPECT_TRUE((*copy)->GetSensorSet("rig").ok());
  EXPECT_TRUE((*copy)->GetSession(session_of_["rig"]).ok());
  EXPECT_TRUE(*(*copy)->AnyTokenExists());
}

// ---- Exposure rule and TLS

TEST(AuthExposure, NonLoopbackListenerNeedsTlsAndTokens) {
  const auto& certs = tls_testing::Certificates();
  ASSERT_TRUE(certs.error.empty()) << certs.error;
  ServerConfig config;
  config.listen_address = "0.0.0.0:0";
  config.database_path = TempDbPath("auth-exposure");
  auto refused = AccelposServer::Start(config);
  EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(refused.status().message(), HasSubstr("without TLS"));

  config.tls_cert_path = certs.Path("server.pem");
  config.tls_key_path = certs.Path("server.key");
  auto no_tokens = AccelposServer::Start(config);
  EXPECT_EQ(no_tokens.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(no_tokens.status().message(), HasSubstr("no tokens"));
  {
    auto store = OpenStore(config.database_path);
    ASSERT_TRUE(store.ok());
    auto minted = MintToken("admin", "bootstrap", "");
    ASSERT_TRUE(minted.ok());
    ASSERT_TRUE((*store)->CreateToken(minted->record).ok());
  }
  auto started = AccelposServer::Start(config);
  ASSERT_TRUE(started.ok()) << started.status().ToString();
  (*started)->Shutdown(std::chrono::milliseconds(200));

  config.tls_key_path.clear();
  EXPECT_EQ(config.Validate().code(), StatusCode::kInvalidArgument);
}

class TlsServerTest : public ::testing::Test {
 protected:
  void Start(bool mutual) {
    const auto& certs = tls_testing::Certificates();
    ASSERT_TRUE(certs.error.empty()) << certs.error;
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = TempDbPath(mutual ? "auth-mtls" : "auth-tls");
    config.tls_cert_path = certs.Path("server.pem");
    config.tls_key_path = certs.Path("server.key");
    if (mutual) config.tls_client_ca_path = certs.Path("ca.pem");
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(200));
  }

  // GetServerStatus over a channel with these credentials.
  grpc::Status StatusCall(const std::shared_ptr<grpc::ChannelCredentials>& credentials,
                          const std::string& token = "",
                          v1::GetServerStatusResponse* out = nullptr) {
    auto channel = grpc::CreateChannel(server_->listen_address(), credentials);
    grpc::ClientContext context;
    // A refused handshake shows as UNAVAILABLE once the deadline or retries run out.
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    v1::GetServerStatusResponse response;
    const grpc::Status st =
        v1::AdminService::NewStub(channel)->GetServerStatus(&context, {}, &response);
    if (out) *out = response;
    return st;
  }

  static std::shared_ptr<grpc::ChannelCredentials> Tls(const std::string& ca,
                                                       const std::string& client = "") {
    const auto& certs = tls_testing::Certificates();
    grpc::SslCredentialsOptions o;
    o.pem_root_certs = certs.Read(ca);
    if (!client.empty()) {
      o.pem_cert_chain = certs.Read(client + ".pem");
      o.pem_private_key = certs.Read(client + ".key");
    }
    return grpc::SslCredentials(o);
  }

  std::unique_ptr<AccelposServer> server_;
};

TEST_F(TlsServerTest, HandshakeSucceedsWithTheRightCaAndFailsOtherwise) {
  Start(/*mutual=*/false);
  v1::GetServerStatusResponse status;
  const grpc::Status ok = StatusCall(Tls("ca.pem"), "", &status);
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  EXPECT_TRUE(status.tls());
  EXPECT_FALSE(status.mutual_tls());
  EXPECT_EQ(StatusCall(grpc::InsecureChannelCredentials()).error_code(),
            grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(StatusCall(Tls("rogue-ca.pem")).error_code(), grpc::StatusCode::UNAVAILABLE);
}

TEST_F(TlsServerTest, MutualTlsRequiresAClientCertificateFromTheClientCa) {
  Start(/*mutual=*/true);
  v1::GetServerStatusResponse status;
  const grpc::Status ok = StatusCall(Tls("ca.pem", "client"), "", &status);
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  EXPECT_TRUE(status.mutual_tls());
  EXPECT_EQ(StatusCall(Tls("ca.pem")).error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_EQ(StatusCall(Tls("ca.pem", "rogue-client")).error_code(), grpc::StatusCode::UNAVAILABLE);
}

// Under mutual TLS the principal names the verified certificate as well as the token; the
// certificate grants nothing by itself (tokens are still required once one exists).
TEST_F(TlsServerTest, MutualTlsPrincipalNamesTheClientCertificate) {
  Start(/*mutual=*/true);
  const auto creds = Tls("ca.pem", "client");
  v1::GetServerStatusResponse status;
  ASSERT_TRUE(StatusCall(creds, "", &status).ok());
  EXPECT_EQ(status.client_certificate(), "gateway test client");  // make_test_certs.sh's CN
  EXPECT_EQ(status.principal(),
            "anonymous (no tokens configured), client certificate \"gateway test client\"");
  std::string reader;
  {
    auto channel = grpc::CreateChannel(server_->listen_address(), creds);
    grpc::ClientContext context;
    Prepare(&context, "");
    v1::CreateTokenRequest r;
    r.set_scope("reader");
    r.set_description("lab");
    v1::CreateTokenResponse out;
    ASSERT_TRUE(v1::AdminService::NewStub(channel)->CreateToken(&context, r, &out).ok());
    reader = out.secret();
    // The token's provenance records the certificate of its creator too.
    EXPECT_THAT(out.token().created_by(), HasSubstr("client certificate \"gateway test client\""));
  }
  EXPECT_EQ(StatusCall(creds).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  ASSERT_TRUE(StatusCall(creds, reader, &status).ok());
  EXPECT_THAT(status.principal(), HasSubstr("(lab), client certificate \"gateway test client\""));
  EXPECT_EQ(status.scope(), "reader");
}

TEST_F(TlsServerTest, WithoutMutualTlsThereIsNoClientCertificate) {
  Start(/*mutual=*/false);
  v1::GetServerStatusResponse status;
  // A client certificate the server did not ask for is not verified, so it names nothing.
  ASSERT_TRUE(StatusCall(Tls("ca.pem", "client"), "", &status).ok());
  EXPECT_EQ(status.client_certificate(), "");
  EXPECT_EQ(status.principal(), "anonymous (no tokens configured)");
}

TEST_F(TlsServerTest, TokensAreCheckedTheSameWayOverTls) {
  Start(/*mutual=*/false);
  const auto creds = Tls("ca.pem");
  auto channel = grpc::CreateChannel(server_->listen_address(), creds);
  std::string reader;
  {
    grpc::ClientContext context;
    Prepare(&context, "");
    v1::CreateTokenRequest r;
    r.set_scope("reader");
    v1::CreateTokenResponse out;
    ASSERT_TRUE(v1::AdminService::NewStub(channel)->CreateToken(&context, r, &out).ok());
    reader = out.secret();
  }
  EXPECT_EQ(StatusCall(creds).error_code(), grpc::StatusCode::UNAUTHENTICATED);
  v1::GetServerStatusResponse status;
  ASSERT_TRUE(StatusCall(creds, reader, &status).ok());
  EXPECT_EQ(status.scope(), "reader");
  EXPECT_TRUE(status.tokens_required());
  // Call credentials (what grpcurl-style clients use over TLS) carry the same header.
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + kCallDeadline);
  context.set_credentials(grpc::AccessTokenCredentials(reader));
  v1::CreateTokenRequest r;
  r.set_scope("admin");
  v1::CreateTokenResponse out;
  EXPECT_EQ(v1::AdminService::NewStub(channel)->CreateToken(&context, r, &out).error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
}

}  // namespace
}  // namespace accelpos::server
