// PositioningService.Watch against the real server on an ephemeral loopback port with a real
// SQLite file: a watcher attached after open follows the session to its close, a watcher that
// never reads does not hold up the gateway, CloseSession reaches watchers, unknown targets are
// NOT_FOUND.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/sim/simulator.h"
#include "server/server.h"
#include "tests/server/server_testing.h"

namespace accelpos::server {
namespace {

using server_testing::TempDbPath;

namespace v1 = accelpos::v1;

// Deadline of a gateway's whole exchange: far beyond the few seconds the 40 s thesis takes at
// full speed, so that a gateway held up by a watcher fails with DEADLINE_EXCEEDED instead of
// hanging the test.
constexpr auto kGatewayDeadline = std::chrono::seconds(120);

const sim::SimulationOutput& Thesis() { return server_testing::CachedThesis(2, 40.0); }

v1::GatewayMessage OpenMessage(const std::string& sensor_set, std::uint32_t estimate_every) {
  return server_testing::GatewayOpen(sensor_set, &Thesis().true_calibration, estimate_every);
}

// Batches 1.. of 50 samples covering [begin, end) of the thesis recording.
std::vector<v1::GatewayMessage> Batches(size_t begin, size_t end) {
  const auto& samples = Thesis().recording.samples;
  end = std::min(end, samples.size());
  std::vector<v1::GatewayMessage> out;
  constexpr size_t kBatch = 50;
  for (size_t i = begin; i < end; i += kBatch) {
    out.push_back(
        server_testing::GatewayBatch(samples, out.size() + 1, i, std::min(kBatch, end - i)));
  }
  return out;
}

using server_testing::GatewayClose;

struct Received {
  std::vector<v1::ServerMessage> messages;
  grpc::Status status;
  std::vector<const v1::ServerMessage*> Of(v1::ServerMessage::KindCase k) const {
    std::vector<const v1::ServerMessage*> out;
    for (const auto& m : messages) {
      if (m.kind_case() == k) out.push_back(&m);
    }
    return out;
  }
};

class WatchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path =
        TempDbPath(::testing::UnitTest::GetInstance()->current_test_info()->name());
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
    channel_ = grpc::CreateChannel(server_->listen_address(), grpc::InsecureChannelCredentials());
    stub_ = v1::PositioningService::NewStub(channel_);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(200));
  }

  // A gateway's stream, opened: `opened` has been read.
  struct Gateway {
    grpc::ClientContext context;
    std::unique_ptr<grpc::ClientReaderWriter<v1::GatewayMessage, v1::ServerMessage>> stream;
    std::string session_id;
  };
  void OpenGateway(Gateway* g, const std::string& sensor_set, std::uint32_t estimate_every) {
    g->context.set_deadline(std::chrono::system_clock::now() + kGatewayDeadline);
    g->stream = stub_->Stream(&g->context);
    ASSERT_TRUE(g->stream->Write(OpenMessage(sensor_set, estimate_every)));
    v1::ServerMessage m;
    ASSERT_TRUE(g->stream->Read(&m));
    ASSERT_TRUE(m.has_opened());
    g->session_id = m.opened().session_id();
  }
  // Writes `in`, half-closes and reads to the end.
  static Received Finish(Gateway* g, const std::vector<v1::GatewayMessage>& in) {
    for (const auto& m : in) {
      if (!g->stream->Write(m)) break;
    }
    g->stream->WritesDone();
    Received r;
    v1::ServerMessage m;
    while (g->stream->Read(&m)) r.messages.push_back(m);
    r.status = g->stream->Finish();
    return r;
  }

  std::unique_ptr<AccelposServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PositioningService::Stub> stub_;
};

TEST_F(WatchTest, WatcherAttachedAfterOpenFollowsTheSessionToItsClose) {
  Gateway gateway;
  OpenGateway(&gateway, "watched", 500);

  grpc::ClientContext watch_context;
  v1::WatchRequest request;
  request.set_session_id(gateway.session_id);
  auto watch = stub_->Watch(&watch_context, request);
  v1::ServerMessage first;
  ASSERT_TRUE(watch->Read(&first));  // attached once `opened` arrives
  ASSERT_TRUE(first.has_opened());
  EXPECT_EQ(first.opened().session_id(), gateway.session_id);
  Received watched;
  std::thread reader([&] {
    v1::ServerMessage m;
    while (watch->Read(&m)) watched.messages.push_back(m);
    watched.status = watch->Finish();
  });

  std::vector<v1::GatewayMessage> in = Batches(0, Thesis().recording.samples.size());
  in.push_back(GatewayClose());
  const Received fed = Finish(&gateway, in);
  reader.join();
  ASSERT_TRUE(fed.status.ok()) << fed.status.error_message();
  ASSERT_TRUE(watched.status.ok()) << watched.status.error_message();

  // Read-only: no acks or rejections, and `closed` is the last message, equal to the gateway's.
  EXPECT_TRUE(watched.Of(v1::ServerMessage::kAck).empty());
  EXPECT_TRUE(watched.Of(v1::ServerMessage::kOpened).empty());
  ASSERT_FALSE(watched.messages.empty());
  ASSERT_TRUE(watched.messages.back().has_closed());
  const auto fed_closed = fed.Of(v1::ServerMessage::kClosed);
  ASSERT_EQ(fed_closed.size(), 1u);
  EXPECT_EQ(watched.messages.back().SerializeAsString(), fed_closed[0]->SerializeAsString());

  // Convergence changes are never coalesced: the same ones, in order.
  const auto fed_changes = fed.Of(v1::ServerMessage::kConvergence);
  const auto watched_changes = watched.Of(v1::ServerMessage::kConvergence);
  ASSERT_FALSE(fed_changes.empty());
  ASSERT_EQ(watched_changes.size(), fed_changes.size());
  for (size_t i = 0; i < fed_changes.size(); ++i) {
    EXPECT_EQ(watched_changes[i]->SerializeAsString(), fed_changes[i]->SerializeAsString());
  }
  // Estimates may be coalesced (the watcher's outbox, and the gateway's own behind a slow
  // read), but latest wins: the newest estimate reaches both, and the watcher's arrive in order.
  const auto fed_estimates = fed.Of(v1::ServerMessage::kEstimate);
  const auto watched_estimates = watched.Of(v1::ServerMessage::kEstimate);
  ASSERT_FALSE(fed_estimates.empty());
  ASSERT_FALSE(watched_estimates.empty());
  EXPECT_EQ(watched_estimates.back()->SerializeAsString(),
            fed_estimates.back()->SerializeAsString());
  for (size_t i = 1; i < watched_estimates.size(); ++i) {
    EXPECT_GT(watched_estimates[i]->estimate().t_s(), watched_estimates[i - 1]->estimate().t_s());
  }
}

// A watcher that never reads: its writes stall on HTTP/2 flow control, its outbox coalesces,
// and the session and its gateway go on to the close. An estimate every 10 samples (4000 of
// them, some 600 kB) is far more than the 64 kB initial HTTP/2 stream window.
TEST_F(WatchTest, WatcherThatNeverReadsDoesNotBlockTheGateway) {
  Gateway gateway;
  OpenGateway(&gateway, "stalled", 10);
  grpc::ClientContext watch_context;
  v1::WatchRequest request;
  request.set_sensor_set("stalled");
  auto watch = stub_->Watch(&watch_context, request);
  // Make sure the watcher is attached before the batches flow: read its `opened` only.
  v1::ServerMessage first;
  ASSERT_TRUE(watch->Read(&first));
  ASSERT_TRUE(first.has_opened());

  std::vector<v1::GatewayMessage> in = Batches(0, Thesis().recording.samples.size());
  in.push_back(GatewayClose());
  const Received fed = Finish(&gateway, in);
  ASSERT_TRUE(fed.status.ok()) << fed.status.error_message();
  const auto closed = fed.Of(v1::ServerMessage::kClosed);
  ASSERT_EQ(closed.size(), 1u);
  EXPECT_EQ(closed[0]->closed().applied_seq(), in.size() - 1);  // every batch was processed

  // Cancelled by its client; OK only if the transport happened to buffer everything up to
  // `closed` for it.
  watch_context.TryCancel();
  v1::ServerMessage m;
  while (watch->Read(&m)) {
  }
  const grpc::StatusCode code = watch->Finish().error_code();
  EXPECT_TRUE(code == grpc::StatusCode::CANCELLED || code == grpc::StatusCode::OK) << code;
}

// A session whose gateway went away, closed by CloseSession: its watcher gets `closed` too.
TEST_F(WatchTest, CloseSessionReachesTheWatchers) {
  Gateway gateway;
  OpenGateway(&gateway, "orphan", 500);
  const Received fed = Finish(&gateway, Batches(0, 5000));  // then the gateway disappears
  ASSERT_TRUE(fed.status.ok()) << fed.status.error_message();

  grpc::ClientContext watch_context;
  v1::WatchRequest request;
  request.set_sensor_set("orphan");
  auto watch = stub_->Watch(&watch_context, request);
  v1::ServerMessage first;
  ASSERT_TRUE(watch->Read(&first));
  ASSERT_TRUE(first.has_opened());
  EXPECT_EQ(first.opened().session_id(), gateway.session_id);
  EXPECT_EQ(first.opened().applied_seq(), 100u);  // 5000 samples in batches of 50

  grpc::ClientContext close_context;
  v1::CloseSessionRequest close;
  close.set_session_id(gateway.session_id);
  v1::SessionClosed closed;
  ASSERT_TRUE(stub_->CloseSession(&close_context, close, &closed).ok());

  Received watched;
  v1::ServerMessage m;
  while (watch->Read(&m)) watched.messages.push_back(m);
  ASSERT_TRUE(watch->Finish().ok());
  ASSERT_EQ(watched.messages.size(), 1u);  // nothing was streamed meanwhile
  ASSERT_TRUE(watched.messages[0].has_closed());
  EXPECT_EQ(watched.messages[0].closed().SerializeAsString(), closed.SerializeAsString());

  // Closed: no longer live, so no longer watchable.
  grpc::ClientContext late_context;
  auto late = stub_->Watch(&late_context, request);
  while (late->Read(&m)) {
  }
  EXPECT_EQ(late->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(WatchTest, UnknownTargetsAreNotFoundAndAnEmptyRequestIsInvalid) {
  auto status_of = [&](const v1::WatchRequest& request) {
    grpc::ClientContext context;
    auto watch = stub_->Watch(&context, request);
    v1::ServerMessage m;
    EXPECT_FALSE(watch->Read(&m));
    return watch->Finish();
  };
  v1::WatchRequest by_id;
  by_id.set_session_id("s-0000000000000000");
  const grpc::Status st = status_of(by_id);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(st.error_message().find("s-0000000000000000"), std::string::npos);
  v1::WatchRequest by_set;
  by_set.set_sensor_set("nobody");
  EXPECT_EQ(status_of(by_set).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(status_of(v1::WatchRequest{}).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

}  // namespace
}  // namespace accelpos::server
