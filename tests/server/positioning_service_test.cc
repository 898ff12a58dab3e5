// PositioningService.Stream against the real server on an ephemeral loopback port with a real
// SQLite file, through the generated client: the happy path, every validation error, and the
// resume-after-disconnect equivalence.
#include "server/positioning_service.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/io/calibration_json.h"
#include "core/io/result_json.h"
#include "core/sim/simulator.h"
#include "server/server.h"
#include "tests/server/server_testing.h"

namespace accelpos::server {
namespace {

using server_testing::TempDbPath;

namespace v1 = accelpos::v1;

const sim::SimulationOutput& Thesis() { return server_testing::CachedThesis(2, 40.0); }

v1::GatewayMessage OpenMessage(const std::string& sensor_set, bool inline_calibration = true) {
  return server_testing::GatewayOpen(sensor_set,
                                     inline_calibration ? &Thesis().true_calibration : nullptr);
}

v1::GatewayMessage BatchMessage(std::uint64_t seq, size_t begin, size_t n) {
  return server_testing::GatewayBatch(Thesis().recording.samples, seq, begin, n);
}

using server_testing::GatewayClose;

class PositioningServiceTest : public ::testing::Test {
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

  // One client stream: writes everything, half-closes, reads every message to the end.
  struct Exchange {
    std::vector<v1::ServerMessage> messages;
    grpc::Status status;
    const v1::SessionClosed* closed() const {
      for (const auto& m : messages) {
        if (m.has_closed()) return &m.closed();
      }
      return nullptr;
    }
    int Count(v1::ServerMessage::KindCase k) const {
      int n = 0;
      for (const auto& m : messages) n += m.kind_case() == k;
      return n;
    }
    // The reasons of the in-stream batch rejections, in order.
    std::vector<std::string> RejectionReasons() const {
      std::vector<std::string> reasons;
      for (const auto& m : messages) {
        if (m.has_rejected()) reasons.push_back(m.rejected().message());
      }
      return reasons;
    }
  };
  Exchange Run(const std::vector<v1::GatewayMessage>& in, const std::string& routed = "") {
    grpc::ClientContext context;
    if (!routed.empty()) context.AddMetadata("x-accelpos-sensor-set", routed);
    auto stream = stub_->Stream(&context);
    for (const auto& m : in) {
      if (!stream->Write(m)) break;
    }
    stream->WritesDone();
    Exchange ex;
    v1::ServerMessage m;
    while (stream->Read(&m)) ex.messages.push_back(m);
    ex.status = stream->Finish();
    return ex;
  }

  std::unique_ptr<AccelposServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PositioningService::Stub> stub_;
};

std::vector<v1::GatewayMessage> WholeRecording(const std::string& sensor_set, size_t batch) {
  std::vector<v1::GatewayMessage> in = {OpenMessage(sensor_set)};
  const size_t n = Thesis().recording.samples.size();
  std::uint64_t seq = 0;
  for (size_t i = 0; i < n; i += batch) in.push_back(BatchMessage(++seq, i, batch));
  in.push_back(GatewayClose());
  return in;
}

// open → stream the thesis → estimates → close → final result returned and stored.
TEST_F(PositioningServiceTest, HappyPathStoresTheFinalResult) {
  const Exchange ex = Run(WholeRecording("bench-1", 50), "bench-1");
  ASSERT_TRUE(ex.status.ok()) << ex.status.error_message();
  ASSERT_TRUE(ex.messages.front().has_opened());
  EXPECT_EQ(ex.Count(v1::ServerMessage::kRejected), 0);
  EXPECT_GT(ex.Count(v1::ServerMessage::kEstimate), 10);
  EXPECT_GT(ex.Count(v1::ServerMessage::kConvergence), 0);
  const v1::SessionClosed* closed = ex.closed();
  ASSERT_NE(closed, nullptr);
  ASSERT_EQ(closed->results_size(), 1);
  ASSERT_TRUE(closed->results(0).error().empty()) << closed->results(0).error();
  auto result = ParsePositioningResultJson(closed->results(0).result_json());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  // rls with the true calibration: 0.5 % (rls_engine_test.cc says why) on 40 s of data.
  constexpr double kTolerance = 0.005;
  const double truth = Thesis().truth.at("distance_a1_a2_m").get<double>();
  EXPECT_NEAR(result->distance_a1_a2_m, truth, kTolerance * truth);
  auto stored = server_->store().ResultsForSession(closed->session_id());
  ASSERT_TRUE(stored.ok());
  // The final result, after the periodic ones (one per 10 s of the 40 s, queued before it).
  ASSERT_GE(stored->size(), 1u);
  EXPECT_EQ(stored->back().kind, storage::ResultKind::kFinal);
  EXPECT_EQ(stored->back().result.method, "rls");
  EXPECT_EQ(PositioningResultToJsonLine(stored->back().result), closed->results(0).result_json());
  for (std::size_t i = 0; i + 1 < stored->size(); ++i) {
    EXPECT_EQ((*stored)[i].kind, storage::ResultKind::kPeriodic);
  }
  auto session = server_->store().GetSession(closed->session_id());
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(session->state, storage::SessionState::kClosed);
}

// The in-session refinement's updates travel in the stream (issue 7: "online calibration
// updates"): 60 s of the thesis with the perturbed calibration reach the third static hold
// (≈ 38–40 s), where the first refined calibration goes into force; the message carries what
// moved and the calibration now in force, which differs from the stored one; at close the last
// one is filed as proposed calibration versions.
TEST_F(PositioningServiceTest, CalibrationUpdatesAreStreamed) {
  const auto& sim = server_testing::CachedThesis(2, 60.0);
  std::vector<v1::GatewayMessage> in = {
      server_testing::GatewayOpen("refined-1", &sim.perturbed_calibration)};
  const auto& samples = sim.recording.samples;
  std::uint64_t seq = 0;
  for (size_t i = 0; i < samples.size(); i += 50) {
    in.push_back(server_testing::GatewayBatch(samples, ++seq, i, 50));
  }
  in.push_back(GatewayClose());
  const Exchange ex = Run(in, "refined-1");
  ASSERT_TRUE(ex.status.ok()) << ex.status.error_message();
  ASSERT_GE(ex.Count(v1::ServerMessage::kCalibrationUpdate), 1);
  const v1::CalibrationUpdate* first = nullptr;
  for (const auto& m : ex.messages) {
    if (m.has_calibration_update()) {
      first = &m.calibration_update();
      break;
    }
  }
  ASSERT_NE(first, nullptr);
  EXPECT_EQ(first->update(), 1);
  EXPECT_GE(first->holds(), 3);
  EXPECT_GT(first->t_s(), 30.0);
  EXPECT_GT(first->parameters_size(), 10);  // 5 per accelerometer, delta, 3 for the gyro
  auto in_force = ParseCalibrationJson(first->calibration_json());
  ASSERT_TRUE(in_force.ok()) << in_force.status().ToString();
  EXPECT_NE(in_force->gyro->sensitivity_per_rad_s,
            sim.perturbed_calibration.gyro->sensitivity_per_rad_s);
  const v1::SessionClosed* closed = ex.closed();
  ASSERT_NE(closed, nullptr);
  auto result = ParsePositioningResultJson(closed->results(0).result_json());
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->extra.at("calibration_updates").get<int>(),
            ex.Count(v1::ServerMessage::kCalibrationUpdate));
  // The last refined calibration is filed as proposed versions of the sensor set (not in force
  // until accepted): biases and sensitivities of both accelerometers, a2's alignment, the
  // gyro's offset and sensitivity.
  ASSERT_GE(closed->proposed_calibration_versions_size(), 7);
  auto history = server_->store().CalibrationHistory("refined-1", "");
  ASSERT_TRUE(history.ok()) << history.status().ToString();
  int proposed = 0;
  for (const storage::CalibrationVersion& v : *history) {
    if (v.status != storage::CalibrationStatus::kProposed) continue;
    ++proposed;
    EXPECT_EQ(v.session_id, closed->session_id());
    ASSERT_TRUE(v.provenance.has_value());
    EXPECT_EQ(v.provenance->method, "session-refinement");
  }
  EXPECT_EQ(proposed, closed->proposed_calibration_versions_size());
}

TEST_F(PositioningServiceTest, FirstMessageMustOpenOrResume) {
  const Exchange ex = Run({BatchMessage(1, 0, 10)});
  EXPECT_EQ(ex.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(ex.status.error_message().find("first message"), std::string::npos);
}

TEST_F(PositioningServiceTest, OpenErrorsNameTheField) {
  v1::GatewayMessage unknown = OpenMessage("nobody");
  unknown.mutable_open()->set_create_sensor_set(false);
  EXPECT_EQ(Run({unknown}).status.error_code(), grpc::StatusCode::NOT_FOUND);

  v1::GatewayMessage no_cal = OpenMessage("no-cal", /*inline_calibration=*/false);
  const Exchange ex = Run({no_cal});
  EXPECT_EQ(ex.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(ex.status.error_message().find("volts"), std::string::npos);

  v1::GatewayMessage no_units = OpenMessage("units");
  no_units.mutable_open()->set_units(v1::UNITS_UNSPECIFIED);
  EXPECT_EQ(Run({no_units}).status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  v1::GatewayMessage bad_engine = OpenMessage("engine");
  bad_engine.mutable_open()->add_engines("kalman");
  const Exchange e2 = Run({bad_engine});
  EXPECT_EQ(e2.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(e2.status.error_message().find("open.engines"), std::string::npos);

  EXPECT_EQ(Run({OpenMessage("a")}, "b").status.error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);  // routing metadata mismatch
}

// A gateway that lost 60 ms of samples (a dropped packet upstream): the session bridges the
// time gap (SessionOptions::max_bridged_gap_s); one that lost 0.5 s goes on too (the engines
// wait for the next static hold to re-anchor the gravity angle); a jump of the clock beyond
// SessionOptions::max_gap_s is refused with its length, and the session keeps what it had.
TEST_F(PositioningServiceTest, TimeGapsAreBridgedOrReanchoredAClockJumpRefusedNamingIt) {
  v1::GatewayMessage clock_jump = BatchMessage(5, 760, 50);
  for (double& t : *clock_jump.mutable_batch()->mutable_t_s()) t += 4000.0;  // refused
  std::vector<v1::GatewayMessage> in = {OpenMessage("gaps"),
                                        BatchMessage(1, 0, 50),
                                        BatchMessage(2, 50, 50),
                                        BatchMessage(3, 160, 50),  // 60 samples missing
                                        BatchMessage(4, 710, 50),  // 500 missing
                                        clock_jump};
  in.push_back(GatewayClose());
  const Exchange ex = Run(in);
  ASSERT_TRUE(ex.status.ok()) << ex.status.error_message();
  const std::vector<std::string> reasons = ex.RejectionReasons();
  ASSERT_EQ(reasons.size(), 1u);
  EXPECT_NE(reasons[0].find("a gap of 4000"), std::string::npos) << reasons[0];
  ASSERT_NE(ex.closed(), nullptr);
  EXPECT_EQ(ex.closed()->applied_seq(), 4u);
}

// Bad batches are rejected inside the stream with their seq; the session goes on, and what was
// accepted before is kept.
TEST_F(PositioningServiceTest, BadBatchesAreRejectedInTheStream) {
  std::vector<v1::GatewayMessage> in = {OpenMessage("rejects"), BatchMessage(1, 0, 50)};
  v1::GatewayMessage unequal = BatchMessage(2, 50, 50);
  unequal.mutable_batch()->mutable_a2y()->RemoveLast();
  in.push_back(unequal);
  in.push_back(BatchMessage(3, 50, 50));  // gap: 2 was never applied
  v1::GatewayMessage nan = BatchMessage(2, 50, 50);
  nan.mutable_batch()->set_gyro(7, std::nan(""));
  in.push_back(nan);
  v1::GatewayMessage empty;
  empty.mutable_batch()->set_seq(2);
  in.push_back(empty);
  in.push_back(BatchMessage(2, 50, 50));  // now fine
  in.push_back(BatchMessage(2, 50, 50));  // duplicate: acknowledged, not applied twice
  in.push_back(GatewayClose());
  const Exchange ex = Run(in);
  ASSERT_TRUE(ex.status.ok()) << ex.status.error_message();
  const std::vector<std::string> reasons = ex.RejectionReasons();
  ASSERT_EQ(reasons.size(), 4u);
  EXPECT_NE(reasons[0].find("a2y"), std::string::npos) << reasons[0];
  EXPECT_NE(reasons[1].find("gap"), std::string::npos) << reasons[1];
  EXPECT_NE(reasons[2].find("sample 7"), std::string::npos) << reasons[2];
  EXPECT_NE(reasons[3].find("empty"), std::string::npos) << reasons[3];
  ASSERT_NE(ex.closed(), nullptr);
  EXPECT_EQ(ex.closed()->applied_seq(), 2u);
}

TEST_F(PositioningServiceTest, SecondLiveWriterForASensorSetIsRefused) {
  grpc::ClientContext first;
  auto s1 = stub_->Stream(&first);
  ASSERT_TRUE(s1->Write(OpenMessage("shared")));
  v1::ServerMessage m;
  ASSERT_TRUE(s1->Read(&m));
  ASSERT_TRUE(m.has_opened());
  const Exchange second = Run({OpenMessage("shared")});
  EXPECT_EQ(second.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  s1->Write(GatewayClose());
  s1->WritesDone();
  while (s1->Read(&m)) {
  }
  EXPECT_TRUE(s1->Finish().ok());
}

// A gateway that loses its connection resumes and resends what was not yet durable: the
// final result is bit-identical to an uninterrupted run (duplicates dropped by seq).
TEST_F(PositioningServiceTest, ResumeAfterDisconnectGivesTheSameResult) {
  const Exchange whole = Run(WholeRecording("uninterrupted", 50));
  ASSERT_NE(whole.closed(), nullptr);

  const size_t n = Thesis().recording.samples.size();
  const size_t batches = (n + 49) / 50;
  std::string session_id;
  std::uint64_t sent = 0;
  {
    grpc::ClientContext context;
    auto stream = stub_->Stream(&context);
    ASSERT_TRUE(stream->Write(OpenMessage("interrupted")));
    v1::ServerMessage m;
    ASSERT_TRUE(stream->Read(&m));
    session_id = m.opened().session_id();
    for (; sent < batches / 3; ++sent) {
      ASSERT_TRUE(stream->Write(BatchMessage(sent + 1, sent * 50, 50)));
    }
    context.TryCancel();  // the connection drops
    while (stream->Read(&m)) {
    }
    stream->Finish();
  }
  // Resume until it attaches (the server notices the drop asynchronously).
  for (int attempt = 0; attempt < 50; ++attempt) {
    v1::GatewayMessage resume;
    resume.mutable_resume()->set_session_id(session_id);
    std::vector<v1::GatewayMessage> in = {resume};
    // durable_seq is 0 (no checkpoints yet): resend from the start; applied ones are dropped.
    for (std::uint64_t b = 0; b < batches; ++b) in.push_back(BatchMessage(b + 1, b * 50, 50));
    in.push_back(GatewayClose());
    const Exchange ex = Run(in);
    if (ex.status.error_code() == grpc::StatusCode::FAILED_PRECONDITION) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      continue;
    }
    ASSERT_TRUE(ex.status.ok()) << ex.status.error_message();
    ASSERT_NE(ex.closed(), nullptr);
    ASSERT_EQ(ex.closed()->results_size(), whole.closed()->results_size());
    EXPECT_EQ(ex.closed()->results(0).result_json(), whole.closed()->results(0).result_json());
    return;
  }
  FAIL() << "the dropped stream never detached from its session";
}

}  // namespace
}  // namespace accelpos::server

namespace accelpos::server {
namespace {

// Checkpoints advance durable_seq; after a server restart the gateway resumes from the
// durable batch and the final result is bit-identical to an uninterrupted run.
TEST(PositioningServiceRestart, ResumeAfterRestartGivesTheSameResult) {
  const size_t n = Thesis().recording.samples.size();
  const size_t batches = (n + 49) / 50;
  auto start = [](const std::string& db) {
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = db;
    config.checkpoint_every_s = 1.0;
    auto server = AccelposServer::Start(config);
    EXPECT_TRUE(server.ok()) << server.status().ToString();
    return std::move(server).value();
  };
  auto run_all = [&](v1::PositioningService::Stub* stub,
                     const std::vector<v1::GatewayMessage>& in) {
    grpc::ClientContext context;
    auto stream = stub->Stream(&context);
    for (const auto& m : in) stream->Write(m);
    stream->WritesDone();
    std::vector<v1::ServerMessage> out;
    v1::ServerMessage m;
    while (stream->Read(&m)) out.push_back(m);
    EXPECT_TRUE(stream->Finish().ok());
    return out;
  };
  // The reference: one uninterrupted session.
  std::string reference;
  {
    auto server = start(TempDbPath("restart_reference"));
    auto stub = v1::PositioningService::NewStub(
        grpc::CreateChannel(server->listen_address(), grpc::InsecureChannelCredentials()));
    for (const auto& m : run_all(stub.get(), WholeRecording("ref", 50))) {
      if (m.has_closed()) reference = m.closed().results(0).result_json();
    }
    server->Shutdown(std::chrono::milliseconds(200));
  }
  ASSERT_FALSE(reference.empty());

  const std::string db = TempDbPath("restart");
  std::string session_id;
  std::uint64_t durable = 0;
  {
    auto server = start(db);
    auto stub = v1::PositioningService::NewStub(
        grpc::CreateChannel(server->listen_address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    auto stream = stub->Stream(&context);
    ASSERT_TRUE(stream->Write(OpenMessage("restarted")));
    v1::ServerMessage m;
    ASSERT_TRUE(stream->Read(&m));
    session_id = m.opened().session_id();
    // Two thirds of the recording; durable_seq must advance (a checkpoint per second of data).
    for (std::uint64_t b = 0; b < 2 * batches / 3; ++b) {
      ASSERT_TRUE(stream->Write(BatchMessage(b + 1, b * 50, 50)));
      ASSERT_TRUE(stream->Read(&m));  // one ack per batch (estimates may come in between)
      while (!m.has_ack() && stream->Read(&m)) {
      }
      durable = m.ack().durable_seq();
    }
    // Commits take an fsync each (synchronous=FULL): a duplicate batch is acknowledged again
    // with the current durable_seq, so poll with one until a checkpoint has committed.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (durable == 0 && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      ASSERT_TRUE(stream->Write(BatchMessage(1, 0, 50)));
      while (stream->Read(&m) && !m.has_ack()) {
      }
      durable = m.ack().durable_seq();
    }
    EXPECT_GT(durable, 0u);
    EXPECT_LE(durable, 2 * batches / 3);
    server->Shutdown(std::chrono::milliseconds(200));  // checkpoints every session, then stops
    stream->Finish();
  }
  auto server = start(db);  // a new process would do the same: state from SQLite only
  auto stub = v1::PositioningService::NewStub(
      grpc::CreateChannel(server->listen_address(), grpc::InsecureChannelCredentials()));
  v1::GatewayMessage resume;
  resume.mutable_resume()->set_session_id(session_id);
  std::vector<v1::GatewayMessage> in = {resume};
  // Resend from the start: the server drops what its checkpoint already covers.
  for (std::uint64_t b = 0; b < batches; ++b) in.push_back(BatchMessage(b + 1, b * 50, 50));
  in.push_back(GatewayClose());
  const auto out = run_all(stub.get(), in);
  ASSERT_FALSE(out.empty());
  ASSERT_TRUE(out.front().has_opened());
  EXPECT_TRUE(out.front().opened().resumed());
  // The shutdown checkpoint covers everything that was applied.
  EXPECT_EQ(out.front().opened().applied_seq(), 2 * batches / 3);
  std::string result;
  for (const auto& m : out) {
    if (m.has_closed()) result = m.closed().results(0).result_json();
  }
  EXPECT_EQ(result, reference);
  server->Shutdown(std::chrono::milliseconds(200));
}

}  // namespace
}  // namespace accelpos::server

namespace accelpos::server {
namespace {

// GetSession / ListSessions / GetResults after a streamed session, and CloseSession of a
// session whose gateway went away (its results are computed and stored by the close).
TEST_F(PositioningServiceTest, QueriesAndCloseOfAnAbandonedSession) {
  const Exchange done = Run(WholeRecording("queries", 50));
  ASSERT_NE(done.closed(), nullptr);
  const std::string closed_id = done.closed()->session_id();

  // A second session of the same sensor set whose gateway disappears mid-way.
  std::string abandoned;
  {
    grpc::ClientContext context;
    auto stream = stub_->Stream(&context);
    ASSERT_TRUE(stream->Write(OpenMessage("queries")));
    v1::ServerMessage m;
    ASSERT_TRUE(stream->Read(&m));
    abandoned = m.opened().session_id();
    for (std::uint64_t b = 0; b < 400; ++b) {
      ASSERT_TRUE(stream->Write(BatchMessage(b + 1, b * 50, 50)));
    }
    stream->WritesDone();
    while (stream->Read(&m)) {
    }
    stream->Finish();
  }
  auto list = [&](const std::string& state) {
    grpc::ClientContext c;
    v1::ListSessionsRequest req;
    req.set_sensor_set("queries");
    req.set_state(state);
    v1::ListSessionsResponse resp;
    EXPECT_TRUE(stub_->ListSessions(&c, req, &resp).ok());
    return resp;
  };
  EXPECT_EQ(list("").sessions_size(), 2);
  ASSERT_EQ(list("open").sessions_size(), 1);
  EXPECT_EQ(list("open").sessions(0).session_id(), abandoned);

  // Its stream has ended, so nothing is attached any more (the server may take a moment to
  // notice the half-close: FAILED_PRECONDITION until then).
  v1::SessionClosed closed;
  grpc::Status st;
  for (int attempt = 0; attempt < 50; ++attempt) {
    grpc::ClientContext c;
    v1::CloseSessionRequest req;
    req.set_session_id(abandoned);
    closed.Clear();
    st = stub_->CloseSession(&c, req, &closed);
    if (st.error_code() != grpc::StatusCode::FAILED_PRECONDITION) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(st.ok()) << st.error_message();
  EXPECT_EQ(closed.applied_seq(), 400u);
  ASSERT_EQ(closed.results_size(), 1);

  grpc::ClientContext gc;
  v1::GetSessionRequest greq;
  greq.set_session_id(abandoned);
  v1::SessionInfo info;
  ASSERT_TRUE(stub_->GetSession(&gc, greq, &info).ok());
  EXPECT_EQ(info.state(), "closed");
  EXPECT_NE(info.config_json().find("nominal_rate_hz"), std::string::npos);

  grpc::ClientContext rc;
  v1::GetResultsRequest rreq;
  rreq.set_sensor_set("queries");
  rreq.set_final_only(true);
  v1::GetResultsResponse results;
  ASSERT_TRUE(stub_->GetResults(&rc, rreq, &results).ok());
  ASSERT_EQ(results.results_size(), 2);  // one final result per closed session (rls only)
  EXPECT_EQ(results.results(0).session_id(), closed_id);
  // One session's results; a session of another sensor set yields nothing.
  grpc::ClientContext one;
  rreq.set_session_id(abandoned);
  ASSERT_TRUE(stub_->GetResults(&one, rreq, &results).ok());
  ASSERT_EQ(results.results_size(), 1);
  EXPECT_EQ(results.results(0).session_id(), abandoned);
  grpc::ClientContext other_set;
  rreq.set_sensor_set("not-queries");
  ASSERT_TRUE(stub_->GetResults(&other_set, rreq, &results).ok());
  EXPECT_EQ(results.results_size(), 0);
  rreq.set_sensor_set("queries");
  rreq.clear_session_id();

  grpc::ClientContext bad;
  greq.set_session_id("nope");
  EXPECT_EQ(stub_->GetSession(&bad, greq, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  grpc::ClientContext bad_time;
  rreq.set_since("yesterday");
  const grpc::Status bt = stub_->GetResults(&bad_time, rreq, &results);
  EXPECT_EQ(bt.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(bt.error_message().find("since"), std::string::npos);
}

}  // namespace
}  // namespace accelpos::server
