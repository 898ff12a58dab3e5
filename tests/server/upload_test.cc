// PositioningService.Upload against the real server on an ephemeral loopback port with a real
// SQLite file: a simulated thesis recording gives the same batch-ls result as core does
// in-process (bit-identical JSON), the result is stored under a closed session, and every
// refusal (no start, bad CSV line, unknown sensor set, unknown method, oversized) is mapped.
#include "server/positioning_upload.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"
#include "core/io/result_json.h"
#include "core/io/sha256.h"
#include "core/positioning/refined_solve.h"
#include "core/session/solve_methods.h"
#include "core/sim/simulator.h"
#include "server/server.h"
#include "storage/calibration_components.h"
#include "tests/server/server_testing.h"

namespace accelpos::server {
namespace {

using server_testing::TempDbPath;

namespace v1 = accelpos::v1;

// The CLI's chunk size: several messages for the 30 s recording (about 1.5 MB).
constexpr std::size_t kChunkBytes = std::size_t{1} << 20;

const sim::SimulationOutput& Thesis() { return server_testing::CachedThesis(3, 30.0); }

const std::string& ThesisCsv() {
  static const std::string* csv = new std::string(RecordingToCsv(Thesis().recording));
  return *csv;
}

v1::UploadChunk StartChunk(const std::string& sensor_set, std::vector<std::string> methods = {}) {
  v1::UploadChunk c;
  v1::UploadStart* s = c.mutable_start();
  s->set_sensor_set(sensor_set);
  s->set_create_sensor_set(true);
  s->set_calibration_json(CalibrationToJson(Thesis().perturbed_calibration));
  s->set_file_name("thesis.csv");
  for (auto& m : methods) s->add_methods(m);
  return c;
}

std::vector<v1::UploadChunk> CsvChunks(const std::string& csv) {
  std::vector<v1::UploadChunk> out;
  for (std::size_t at = 0; at < csv.size(); at += kChunkBytes) {
    v1::UploadChunk c;
    c.set_csv(csv.substr(at, kChunkBytes));
    out.push_back(std::move(c));
  }
  return out;
}

class UploadTest : public ::testing::Test {
 protected:
  void SetUp() override { StartServer(ServerConfig{}.max_upload_bytes); }
  // (Re)starts the server with this upload byte limit (--max-upload-bytes).
  void StartServer(std::int64_t max_upload_bytes) {
    if (server_) server_->Shutdown(std::chrono::milliseconds(2000));
    server_.reset();
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path =
        TempDbPath(::testing::UnitTest::GetInstance()->current_test_info()->name());
    config.max_upload_bytes = max_upload_bytes;
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
    channel_ = grpc::CreateChannel(server_->listen_address(), grpc::InsecureChannelCredentials());
    stub_ = v1::PositioningService::NewStub(channel_);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(2000));
  }

  struct Outcome {
    grpc::Status status;
    v1::UploadResult result;
  };
  Outcome Upload(const std::vector<v1::UploadChunk>& chunks) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
    Outcome out;
    auto writer = stub_->Upload(&context, &out.result);
    for (const auto& c : chunks) {
      if (!writer->Write(c)) break;  // the server finished the call early
    }
    writer->WritesDone();
    out.status = writer->Finish();
    return out;
  }
  Outcome UploadCsv(v1::UploadChunk start, const std::string& csv) {
    std::vector<v1::UploadChunk> chunks = {std::move(start)};
    for (auto& c : CsvChunks(csv)) chunks.push_back(std::move(c));
    return Upload(chunks);
  }

  std::unique_ptr<AccelposServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::PositioningService::Stub> stub_;
};

TEST_F(UploadTest, BatchLsResultIsBitIdenticalToInProcessAndStored) {
  const Outcome out = UploadCsv(StartChunk("up-1"), ThesisCsv());
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();

  // In process, on the recording as the server parses it, with the same calibration.
  auto recording = ParseRecordingCsv(ThesisCsv());
  ASSERT_TRUE(recording.ok()) << recording.status().ToString();
  auto expected = positioning::SolveBatchLsRefined(*recording, Thesis().perturbed_calibration);
  ASSERT_TRUE(expected.ok()) << expected.status().ToString();

  EXPECT_EQ(out.result.samples(), Thesis().recording.samples.size());
  EXPECT_EQ(out.result.recording_sha256(), Sha256Hex(ThesisCsv()));
  ASSERT_EQ(out.result.results_size(), 1);
  EXPECT_EQ(out.result.results(0).engine(), "batch-ls");
  EXPECT_EQ(out.result.results(0).error(), "");
  EXPECT_EQ(out.result.results(0).result_json(),
            PositioningResultToJsonLine(expected->solve.result));
  ASSERT_TRUE(expected->refinement.has_value());
  EXPECT_EQ(out.result.refinement_json(), expected->refinement->refinement.ReportJson().dump());

  storage::Store& store = server_->store();
  auto session = store.GetSession(out.result.session_id());
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  EXPECT_EQ(session->state, storage::SessionState::kClosed);
  EXPECT_EQ(session->sensor_set, "up-1");
  auto stored = store.ResultsForSession(out.result.session_id());
  ASSERT_TRUE(stored.ok()) << stored.status().ToString();
  ASSERT_EQ(stored->size(), 1u);
  EXPECT_EQ((*stored)[0].kind, storage::ResultKind::kFinal);
  EXPECT_EQ(PositioningResultToJsonLine((*stored)[0].result), out.result.results(0).result_json());

  // service.md: a version computed inside a session is proposed. The refined components are
  // filed as proposed versions of the sensor set, by this upload's session, with the refined
  // values; nothing is put in force by it.
  ASSERT_TRUE(expected->refined());
  const std::vector<storage::ComponentValue> refined_components =
      storage::SplitIntoComponents(expected->refinement->refinement.calibration);
  std::set<std::string> changed;
  for (const auto& c : refined_components) {
    if (c.provenance && c.provenance->method == "session-refinement") changed.insert(c.component);
  }
  ASSERT_FALSE(changed.empty());
  ASSERT_EQ(out.result.proposed_calibration_versions_size(), static_cast<int>(changed.size()));
  for (const v1::CalibrationVersionRef& ref : out.result.proposed_calibration_versions()) {
    EXPECT_EQ(changed.count(ref.component()), 1u) << ref.component();
    auto v = store.GetCalibrationVersion("up-1", ref.component(), ref.version());
    ASSERT_TRUE(v.ok()) << v.status().ToString();
    EXPECT_EQ(v->status, storage::CalibrationStatus::kProposed);
    EXPECT_EQ(v->session_id, out.result.session_id());
    ASSERT_TRUE(v->provenance.has_value());
    EXPECT_EQ(v->provenance->method, "session-refinement");
    for (const auto& c : refined_components) {
      if (c.component == ref.component()) {
        EXPECT_EQ(v->value, c.value) << ref.component();
      }
    }
  }
  auto in_force = store.VersionsInForce("up-1", storage::kEndOfTime);
  ASSERT_TRUE(in_force.ok());
  EXPECT_TRUE(in_force->empty());  // the inline calibration was never stored; nothing accepted

  // no_refine: nothing refined, nothing reported, nothing proposed.
  v1::UploadChunk plain = StartChunk("up-1");
  plain.mutable_start()->set_no_refine(true);
  const Outcome bare = UploadCsv(plain, ThesisCsv());
  ASSERT_TRUE(bare.status.ok()) << bare.status.error_message();
  EXPECT_EQ(bare.result.refinement_json(), "");
  EXPECT_EQ(bare.result.proposed_calibration_versions_size(), 0);
}

TEST_F(UploadTest, EveryRequestedMethodAnswersInOrder) {
  const Outcome out = UploadCsv(StartChunk("up-2", {"norm", "rls"}), ThesisCsv());
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.result.results_size(), 2);
  EXPECT_EQ(out.result.results(0).engine(), "norm");
  EXPECT_EQ(out.result.results(1).engine(), "rls");
  for (const auto& r : out.result.results()) EXPECT_EQ(r.error(), "") << r.engine();
  // The first engine, norm, refined the calibration from the recording's holds before its
  // solve: its report is the upload's, as in process.
  auto recording = ParseRecordingCsv(ThesisCsv());
  ASSERT_TRUE(recording.ok());
  session::SolveMethodOptions so;
  so.history_every_s = 1.0;
  auto norm = session::SolveWithMethod(*recording, Thesis().perturbed_calibration, "norm", so);
  ASSERT_TRUE(norm.ok()) << norm.status().ToString();
  ASSERT_TRUE(norm->refinement_attempted);
  ASSERT_TRUE(norm->refinement.has_value());
  EXPECT_EQ(out.result.refinement_json(), norm->refinement->refinement.ReportJson().dump());
  EXPECT_GT(out.result.proposed_calibration_versions_size(), 0);
  // rls, a streaming engine, also returns and stores its convergence history (default one
  // estimate per second of data): the same as in process, and its last estimate the final.
  auto rls = session::SolveWithMethod(*recording, Thesis().perturbed_calibration, "rls", so);
  ASSERT_TRUE(rls.ok()) << rls.status().ToString();
  ASSERT_EQ(out.result.history_size(), static_cast<int>(rls->history.size()));
  ASSERT_GT(out.result.history_size(), 0);
  ASSERT_EQ(out.result.convergence_size(), static_cast<int>(rls->convergence.size()));
  for (int i = 0; i < out.result.history_size(); ++i) {
    const auto& expected = rls->history[static_cast<std::size_t>(i)];
    EXPECT_EQ(out.result.history(i).engine(), "rls");
    EXPECT_EQ(out.result.history(i).t_s(), expected.t_s);
    EXPECT_EQ(out.result.history(i).sample_count(),
              static_cast<std::uint64_t>(expected.sample_count));
    EXPECT_EQ(out.result.history(i).distance_a1_a2_m(), expected.distances.a1_a2);
  }
  // State changes and calibration updates carry the sample count that orders them among the
  // estimates (a change's t_s is its raw sample's, an estimate's its delay-aligned one's).
  for (int i = 0; i < out.result.convergence_size(); ++i) {
    const auto& expected = rls->convergence[static_cast<std::size_t>(i)];
    EXPECT_EQ(out.result.convergence(i).sample_count(),
              static_cast<std::uint64_t>(expected.sample_count));
    EXPECT_EQ(out.result.convergence(i).t_s(), expected.t_s);
  }
  ASSERT_EQ(out.result.calibration_updates_size(),
            static_cast<int>(rls->calibration_update_history.size()));
  auto stored = server_->store().ResultsForSession(out.result.session_id());
  ASSERT_TRUE(stored.ok());
  int finals = 0, periodic = 0;
  for (const auto& r : *stored) {
    if (r.kind == storage::ResultKind::kFinal) {
      ++finals;
    } else {
      ++periodic;
      EXPECT_EQ(r.result.method, "rls");
    }
  }
  EXPECT_EQ(finals, 2);
  EXPECT_EQ(periodic, out.result.history_size());

  // history_every_s < 0: none returned, none stored.
  v1::UploadChunk start = StartChunk("up-2", {"rls"});
  start.mutable_start()->set_history_every_s(-1.0);
  const Outcome bare = UploadCsv(start, ThesisCsv());
  ASSERT_TRUE(bare.status.ok()) << bare.status.error_message();
  EXPECT_EQ(bare.result.history_size(), 0);
  EXPECT_EQ(server_->store().ResultsForSession(bare.result.session_id())->size(), 1u);
}

// A streaming engine alone: the calibration updates its in-session refinement put in force (a
// 60 s recording: 30 s has too few holds for one) come back as the live stream sends them, with
// the sample counts that order them, and the refinement in force at the end is reported and
// proposed.
TEST_F(UploadTest, StreamingRefinementUpdatesAreReturnedAndTheLastIsProposed) {
  const sim::SimulationOutput& sim = server_testing::CachedThesis(7, 60.0);
  const std::string csv = RecordingToCsv(sim.recording);
  v1::UploadChunk start = StartChunk("up-3", {"rls"});
  start.mutable_start()->set_calibration_json(CalibrationToJson(sim.perturbed_calibration));
  const Outcome out = UploadCsv(start, csv);
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  auto recording = ParseRecordingCsv(csv);
  ASSERT_TRUE(recording.ok());
  session::SolveMethodOptions so;
  so.history_every_s = 1.0;
  auto rls = session::SolveWithMethod(*recording, sim.perturbed_calibration, "rls", so);
  ASSERT_TRUE(rls.ok()) << rls.status().ToString();
  ASSERT_GT(rls->calibration_update_history.size(), 0u);
  ASSERT_EQ(out.result.calibration_updates_size(),
            static_cast<int>(rls->calibration_update_history.size()));
  for (int i = 0; i < out.result.calibration_updates_size(); ++i) {
    const auto& expected = rls->calibration_update_history[static_cast<std::size_t>(i)];
    const v1::CalibrationUpdate& u = out.result.calibration_updates(i);
    EXPECT_EQ(u.update(), expected.update);
    EXPECT_EQ(u.t_s(), expected.t_s);
    EXPECT_EQ(u.sample_count(), static_cast<std::uint64_t>(expected.sample_count));
    EXPECT_EQ(u.holds(), expected.holds);
    EXPECT_EQ(u.parameters_size(), static_cast<int>(expected.parameters.size()));
    EXPECT_EQ(u.message(), expected.message);
    EXPECT_TRUE(u.calibration_json().empty());
  }
  ASSERT_TRUE(rls->streaming_refinement.has_value());
  EXPECT_EQ(out.result.refinement_json(), rls->streaming_refinement->ReportJson().dump());
  EXPECT_GT(out.result.proposed_calibration_versions_size(), 0);
  for (const v1::CalibrationVersionRef& ref : out.result.proposed_calibration_versions()) {
    auto v = server_->store().GetCalibrationVersion("up-3", ref.component(), ref.version());
    ASSERT_TRUE(v.ok()) << v.status().ToString();
    EXPECT_EQ(v->status, storage::CalibrationStatus::kProposed);
    EXPECT_EQ(v->session_id, out.result.session_id());
  }
}

TEST_F(UploadTest, ConcurrentUploadsWithinTheLimitGiveTheSameResult) {
  std::vector<Outcome> outs(kMaxConcurrentUploads);
  std::vector<std::thread> threads;
  for (int i = 0; i < kMaxConcurrentUploads; ++i) {
    threads.emplace_back(
        [&, i] { outs[i] = UploadCsv(StartChunk("up-c" + std::to_string(i)), ThesisCsv()); });
  }
  for (auto& t : threads) t.join();
  std::set<std::string> sessions;
  for (const auto& out : outs) {
    ASSERT_TRUE(out.status.ok()) << out.status.error_message();
    ASSERT_EQ(out.result.results_size(), 1);
    EXPECT_EQ(out.result.results(0).result_json(), outs[0].result.results(0).result_json());
    sessions.insert(out.result.session_id());
  }
  EXPECT_EQ(sessions.size(), static_cast<std::size_t>(kMaxConcurrentUploads));
}

TEST_F(UploadTest, CsvBeforeStartIsInvalidArgument) {
  const Outcome out = Upload(CsvChunks(ThesisCsv()));
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(out.status.error_message().find("start"), std::string::npos)
      << out.status.error_message();
}

TEST_F(UploadTest, EmptyStreamIsInvalidArgument) {
  const Outcome out = Upload({});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(UploadTest, BadCsvLineIsInvalidArgumentNamingTheLine) {
  std::string csv = ThesisCsv();
  // Corrupt the first data row: line number = comment/header lines before it + 1.
  std::size_t line = 1;
  std::size_t at = 0;
  while (csv[at] == '#') {
    at = csv.find('\n', at) + 1;
    ++line;
  }
  at = csv.find('\n', at) + 1;  // past the column header
  ++line;
  csv.replace(at, csv.find(',', at) - at, "not-a-number");
  const Outcome out = UploadCsv(StartChunk("up-3"), csv);
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(out.status.error_message().find("line " + std::to_string(line)), std::string::npos)
      << out.status.error_message();
  // Nothing stored: the sensor set was not even created.
  EXPECT_FALSE(server_->store().GetSensorSet("up-3").ok());
}

TEST_F(UploadTest, UnknownSensorSetIsNotFound) {
  v1::UploadChunk start = StartChunk("nobody");
  start.mutable_start()->set_create_sensor_set(false);
  const Outcome out = UploadCsv(start, ThesisCsv());
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(out.status.error_message().find("nobody"), std::string::npos);
}

TEST_F(UploadTest, UnknownMethodIsInvalidArgument) {
  const Outcome out = UploadCsv(StartChunk("up-4", {"batch-ls", "magic"}), ThesisCsv());
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(out.status.error_message().find("magic"), std::string::npos);
}

TEST_F(UploadTest, VoltsWithoutAnyCalibrationIsFailedPrecondition) {
  v1::UploadChunk start = StartChunk("up-5");
  start.mutable_start()->clear_calibration_json();
  const Outcome out = UploadCsv(start, ThesisCsv());
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(out.status.error_message().find("up-5"), std::string::npos);
}

TEST_F(UploadTest, OversizedRecordingIsResourceExhaustedAndNothingStored) {
  // A limit below the recording's size stands in for 512 MiB of CSV.
  StartServer(static_cast<std::int64_t>(ThesisCsv().size() / 2));
  const Outcome out = UploadCsv(StartChunk("up-6"), ThesisCsv());
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_FALSE(server_->store().GetSensorSet("up-6").ok());
  EXPECT_EQ(server_->metrics().upload_failures(), 1u);
  EXPECT_EQ(server_->metrics().uploads(), 0u);
}

}  // namespace
}  // namespace accelpos::server
