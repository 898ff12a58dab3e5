#include "server/server.h"

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/admin.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "tests/server/server_testing.h"

namespace accelpos::server {
namespace {

using server_testing::TempDbPath;

std::string BinaryDir() {
  const char* dir = std::getenv("ACCELPOS_BINARY_DIR");
  return dir ? dir : "build";
}

TEST(ServerConfig, RefusesNonLoopbackWithoutInsecure) {
  ServerConfig config;
  config.listen_address = "0.0.0.0:50061";
  const Status s = config.Validate();
  EXPECT_EQ(s.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(s.message().find("--insecure"), std::string::npos) << s.message();
  config.insecure = true;
  EXPECT_TRUE(config.Validate().ok());
  EXPECT_TRUE(IsLoopbackHost("127.0.0.1:1"));
  EXPECT_TRUE(IsLoopbackHost("[::1]:1"));
  EXPECT_TRUE(IsLoopbackHost("localhost:1"));
  EXPECT_FALSE(IsLoopbackHost("10.0.0.1:1"));
  config.listen_address = "no-port";
  EXPECT_EQ(config.Validate().code(), StatusCode::kInvalidArgument);
}

TEST(AccelposServer, ServesHealthAndStatusOnAnEphemeralPort) {
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = TempDbPath("health");
  auto server = AccelposServer::Start(config);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  ASSERT_GT((*server)->port(), 0);
  auto channel =
      grpc::CreateChannel((*server)->listen_address(), grpc::InsecureChannelCredentials());

  grpc::ClientContext health_context;
  grpc::health::v1::HealthCheckRequest health_request;
  grpc::health::v1::HealthCheckResponse health_response;
  ASSERT_TRUE(grpc::health::v1::Health::NewStub(channel)
                  ->Check(&health_context, health_request, &health_response)
                  .ok());
  EXPECT_EQ(health_response.status(), grpc::health::v1::HealthCheckResponse::SERVING);

  grpc::ClientContext context;
  accelpos::v1::GetServerStatusRequest request;
  accelpos::v1::GetServerStatusResponse response;
  ASSERT_TRUE(accelpos::v1::AdminService::NewStub(channel)
                  ->GetServerStatus(&context, request, &response)
                  .ok());
  EXPECT_EQ(response.listen_address(), (*server)->listen_address());
  EXPECT_EQ(response.database_path(), config.database_path);
  EXPECT_GE(response.uptime_s(), 0.0);
  (*server)->Shutdown(std::chrono::milliseconds(100));
}

// The real binaries as subprocesses: the server prints its bound port first, the CLI's
// health command reaches it, SIGTERM stops it with exit code 0.
TEST(AccelposServerBinary, PrintsListeningLineAndAnswersCliHealth) {
  const std::string server_bin = BinaryDir() + "/server/accelpos-server";
  const std::string cli_bin = BinaryDir() + "/client/accelpos";
  const std::string db = TempDbPath("binary");
  int out_pipe[2];
  ASSERT_EQ(pipe(out_pipe), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    dup2(out_pipe[1], STDOUT_FILENO);
    close(out_pipe[0]);
    execl(server_bin.c_str(), server_bin.c_str(), "--listen", "127.0.0.1:0", "--db", db.c_str(),
          nullptr);
    _exit(127);
  }
  close(out_pipe[1]);
  FILE* out = fdopen(out_pipe[0], "r");
  std::array<char, 256> line{};
  ASSERT_NE(fgets(line.data(), line.size(), out), nullptr);
  const std::string first(line.data());
  ASSERT_EQ(first.rfind("listening on 127.0.0.1:", 0), 0u) << first;
  const std::string address = first.substr(13, first.find('\n') - 13);
  const std::string cmd = cli_bin + " health --server " + address + " > /dev/null";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  kill(pid, SIGTERM);
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  EXPECT_TRUE(WIFEXITED(wstatus));
  EXPECT_EQ(WEXITSTATUS(wstatus), 0);
  fclose(out);
  // Nothing listens any more: the CLI reports the server unreachable (exit code 3).
  const int rc = std::system(
      (cli_bin + " health --timeout 1 --server " + address + " > /dev/null 2>&1").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 3);
}

TEST(AccelposServer, RefusesToStartOnACorruptDatabase) {
  const std::string db = TempDbPath("corrupt");
  std::ofstream(db) << std::string(8192, 'x');  // not an SQLite file
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db;
  auto server = AccelposServer::Start(config);
  ASSERT_FALSE(server.ok());
  EXPECT_NE(server.status().message().find("not modified"), std::string::npos)
      << server.status().message();
}

TEST(AccelposServerBinary, BackupCopiesTheDatabase) {
  const std::string db = TempDbPath("to_backup");
  const std::string copy = TempDbPath("backup_copy");
  ASSERT_TRUE(OpenStore(db).ok());  // creates and migrates it
  const std::string cmd =
      BinaryDir() + "/server/accelpos-server --db " + db + " --backup " + copy + " > /dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  auto reopened = OpenStore(copy);
  ASSERT_TRUE(reopened.ok()) << reopened.status().ToString();
}

// --config FILE (TOML): its keys are the flags; the command line wins over it; a misspelt key
// is refused (nothing runs) rather than ignored.
TEST(AccelposServerBinary, ConfigFileSetsFlagsTheCommandLineWinsAndTyposAreRefused) {
  const std::string server = BinaryDir() + "/server/accelpos-server";
  const std::string db = TempDbPath("config_db");
  const std::string other_db = TempDbPath("config_other_db");
  const std::string copy = TempDbPath("config_copy");
  const std::string other_copy = TempDbPath("config_other_copy");
  ASSERT_TRUE(OpenStore(db).ok());
  ASSERT_TRUE(OpenStore(other_db).ok());
  const std::string config = TempDbPath("config") + ".toml";
  std::ofstream(config) << "# accelpos-server flags\ndb = \"" << db << "\"\nbackup = \"" << copy
                        << "\"\nidle-timeout = 600\n";
  ASSERT_EQ(std::system((server + " --config " + config + " > /dev/null").c_str()), 0);
  EXPECT_TRUE(std::filesystem::exists(copy));
  // The command line's --db and --backup win over the file's.
  ASSERT_EQ(std::system((server + " --config " + config + " --db " + other_db + " --backup " +
                         other_copy + " > /dev/null")
                            .c_str()),
            0);
  EXPECT_TRUE(std::filesystem::exists(other_copy));
  const std::string typo = TempDbPath("config_typo") + ".toml";
  std::ofstream(typo) << "db = \"" << db << "\"\nidle-timout = 600\n";
  // timeout: a server that did start would never return.
  const int rc =
      std::system(("timeout 10 " + server + " --config " + typo + " > /dev/null 2>&1").c_str());
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) != 0) << "a misspelt key must not start a server";
}

// The keepalive enforcement policy is the server's configured one: a client pinging as fast
// as gRPC lets it (keepalive 200 ms; the client still spaces pings 1 s apart) on an idle call
// (health Watch: one message, then silence) keeps its connection when the server permits
// that, and gets GOAWAY (too many pings, UNAVAILABLE) after two strikes when it does not. The
// production values (the CLI's 20 s against the server's 10 s floor) are the same relation.
TEST(AccelposServer, KeepalivePolicyPermitsClientPingsDownToTheConfiguredInterval) {
  for (const bool permissive : {true, false}) {
    SCOPED_TRACE(permissive ? "server floor 50 ms" : "server floor 10 s");
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = TempDbPath(permissive ? "keepalive-ok" : "keepalive-strict");
    config.min_client_ping_interval_s = permissive ? 0.05 : 10.0;
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 200);
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 1000);
    args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    auto channel = grpc::CreateCustomChannel((*server)->listen_address(),
                                             grpc::InsecureChannelCredentials(), args);
    auto health = grpc::health::v1::Health::NewStub(channel);
    grpc::ClientContext context;
    // Permissive: 3 pings, all accepted. Strict: GOAWAY at the third strike, ~4 s in; 8 s
    // leaves a loaded machine room.
    const auto idle = std::chrono::milliseconds(permissive ? 3000 : 8000);
    context.set_deadline(std::chrono::system_clock::now() + idle);
    auto reader = health->Watch(&context, grpc::health::v1::HealthCheckRequest());
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(reader->Read(&response));
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
    while (reader->Read(&response)) {
    }
    const grpc::Status st = reader->Finish();
    if (permissive) {
      EXPECT_EQ(st.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << st.error_message();
    } else {
      EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAVAILABLE) << st.error_message();
    }
    (*server)->Shutdown(std::chrono::milliseconds(200));
  }
}

}  // namespace
}  // namespace accelpos::server
