// `accelpos watch` (the real binary, a subprocess) against a scripted PositioningService in this
// process: the retry rules of client/net_watch.cc, deterministically. The real server's
// restart (tests/client/cli_watch_test.cc) hits the same paths only when its timing falls so.
#include <gtest/gtest.h>

#include <atomic>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "tests/client/cli_testing.h"

namespace {

namespace v1 = accelpos::v1;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

constexpr const char* kResultJson = R"({"method":"rls","converged":true})";

// Watch call 1: the session's "opened", then UNAVAILABLE (a server shutting down); call 2:
// CANCELLED (what a draining server answers a call that reached it late); call 3: the
// session's close with one result. Everything else: UNIMPLEMENTED (GetSession included, so the
// watch's stored-results path finds nothing and it re-watches).
class ScriptedWatch final : public v1::PositioningService::Service {
 public:
  grpc::Status Watch(grpc::ServerContext*, const v1::WatchRequest*,
                     grpc::ServerWriter<v1::ServerMessage>* writer) override {
    const int call = ++calls_;
    v1::ServerMessage m;
    if (call == 1) {
      m.mutable_opened()->set_session_id("s-scripted");
      writer->Write(m);
      return {grpc::StatusCode::UNAVAILABLE, "the server is shutting down"};
    }
    if (call == 2) return {grpc::StatusCode::CANCELLED, "Cancelled"};
    v1::SessionClosed* closed = m.mutable_closed();
    closed->set_session_id("s-scripted");
    v1::EngineResult* r = closed->add_results();
    r->set_engine("rls");
    r->set_result_json(kResultJson);
    writer->Write(m);
    return grpc::Status::OK;
  }
  int calls() const { return calls_.load(); }

 private:
  std::atomic<int> calls_{0};
};

TEST(CliWatchRetry, ACancelledReWatchIsRetriedLikeALostServer) {
  ScriptedWatch service;
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_TRUE(server != nullptr);
  ASSERT_GT(port, 0);
  const CliRun run = RunCli("watch s-scripted --json --server 127.0.0.1:" + std::to_string(port));
  server->Shutdown();
  // Before CANCELLED was retried, the second call ended the watch with exit code 4.
  EXPECT_EQ(run.exit_code, 0) << run.out;
  EXPECT_EQ(service.calls(), 3) << run.out;
  EXPECT_NE(run.out.find("watching s-scripted again"), std::string::npos) << run.out;
  EXPECT_EQ(LastLine(run.out), kResultJson);
}

}  // namespace
