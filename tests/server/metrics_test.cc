// The Prometheus endpoint: the real server with `/metrics` on an ephemeral loopback port, a
// gateway streaming a few good and bad batches, and the counters read back over HTTP with
// httplib's client; plus the text rendering of the registry itself.
#include "server/metrics.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/sim/simulator.h"
#include "server/server.h"
#include "tests/server/server_testing.h"

// Last: it pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;

// Samples per good batch, and good batches sent (3 s of data at 1 kHz: past the 1 s initial
// static period, so that the engine estimates).
constexpr size_t kBatch = 50;
constexpr int kGoodBatches = 60;
// An estimate every this many samples (the default 500 would give only a few).
constexpr int kEstimateEvery = 50;

// Metric line name (with labels) → value, from the text format.
std::map<std::string, double> ParseMetrics(const std::string& text) {
  std::map<std::string, double> out;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') continue;
    const auto space = line.rfind(' ');
    out[line.substr(0, space)] = std::stod(line.substr(space + 1));
  }
  return out;
}

TEST(MetricsRegistry, RendersCountersLabelsAndACumulativeHistogram) {
  Metrics m;
  m.SetSessionsOpen(3);
  m.AddSamples(120);
  m.BatchRejected(StatusCode::kInvalidArgument);
  m.BatchRejected(StatusCode::kInvalidArgument);
  m.BatchRejected(StatusCode::kResourceExhausted);
  m.CheckpointCommitted(std::chrono::microseconds(700));  // in (0.5 ms, 1 ms]
  m.CheckpointCommitted(std::chrono::seconds(10));        // beyond the last bound: +Inf only
  m.DatabaseError();
  m.EstimateWritten(0.004);   // in (3 ms, 5 ms]
  m.EstimateWritten(-0.010);  // before the half window: the first bucket
  m.UploadStored(1000, 20);
  m.UploadFailed();
  const auto v = ParseMetrics(m.Render());
  EXPECT_EQ(v.at("accelpos_sessions_open"), 3);
  EXPECT_EQ(v.at("accelpos_samples_processed_total"), 120);
  EXPECT_EQ(v.at("accelpos_batches_rejected_total{reason=\"INVALID_ARGUMENT\"}"), 2);
  EXPECT_EQ(v.at("accelpos_batches_rejected_total{reason=\"RESOURCE_EXHAUSTED\"}"), 1);
  EXPECT_EQ(v.count("accelpos_batches_rejected_total{reason=\"NOT_FOUND\"}"), 0u);
  EXPECT_EQ(v.at("accelpos_checkpoint_commit_seconds_bucket{le=\"0.0005\"}"), 0);
  EXPECT_EQ(v.at("accelpos_checkpoint_commit_seconds_bucket{le=\"0.001\"}"), 1);
  EXPECT_EQ(v.at("accelpos_checkpoint_commit_seconds_bucket{le=\"2.5\"}"), 1);
  EXPECT_EQ(v.at("accelpos_checkpoint_commit_seconds_bucket{le=\"+Inf\"}"), 2);
  EXPECT_EQ(v.at("accelpos_checkpoint_commit_seconds_count"), 2);
  // 10.0007 s, printed by fmt's shortest round-trip format: exact to a nanosecond.
  constexpr double kSumToleranceS = 1e-9;
  EXPECT_NEAR(v.at("accelpos_checkpoint_commit_seconds_sum"), 10.0007, kSumToleranceS);
  EXPECT_EQ(v.at("accelpos_database_errors_total"), 1);
  EXPECT_EQ(v.at("accelpos_estimate_latency_seconds_bucket{le=\"0.00025\"}"), 1);
  EXPECT_EQ(v.at("accelpos_estimate_latency_seconds_bucket{le=\"0.003\"}"), 1);
  EXPECT_EQ(v.at("accelpos_estimate_latency_seconds_bucket{le=\"0.005\"}"), 2);
  EXPECT_EQ(v.at("accelpos_estimate_latency_seconds_count"), 2);
  EXPECT_NEAR(v.at("accelpos_estimate_latency_seconds_sum"), -0.006, kSumToleranceS);
  EXPECT_NEAR(m.estimate_latency_max_s(), 0.004, kSumToleranceS);
  // Both observations' ranks: the median lies in the first bucket, the maximum caps the top.
  EXPECT_LE(m.EstimateLatencyQuantile(0.5), 0.00025);
  EXPECT_NEAR(m.EstimateLatencyQuantile(1.0), 0.004, kSumToleranceS);
  EXPECT_EQ(v.at("accelpos_uploads_total"), 1);
  EXPECT_EQ(v.at("accelpos_upload_bytes_total"), 1000);
  EXPECT_EQ(v.at("accelpos_upload_samples_total"), 20);
  EXPECT_EQ(v.at("accelpos_upload_failures_total"), 1);
  // Samples added this second show in the gauge only once the second is over.
  EXPECT_LE(v.at("accelpos_samples_per_second"), 120);
}

class MetricsEndpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto dir = std::filesystem::temp_directory_path() /
                     ("accelpos_metrics_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    db_ = (dir / "metrics.sqlite").string();
    std::filesystem::remove(db_);
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.metrics_address = "127.0.0.1:0";
    config.database_path = db_;
    config.checkpoint_every_s = 0.2;  // several checkpoints within the 1 s streamed
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(200));
    std::filesystem::remove_all(std::filesystem::path(db_).parent_path());
  }
  std::map<std::string, double> Scrape() {
    const std::string& address = server_->metrics_address();
    const auto colon = address.rfind(':');
    httplib::Client client(address.substr(0, colon), std::stoi(address.substr(colon + 1)));
    auto res = client.Get("/metrics");
    EXPECT_TRUE(res) << "GET /metrics failed";
    if (!res) return {};
    EXPECT_EQ(res->status, 200);
    EXPECT_NE(res->get_header_value("Content-Type").find("text/plain"), std::string::npos);
    return ParseMetrics(res->body);
  }
  std::string db_;
  std::unique_ptr<AccelposServer> server_;
};

TEST_F(MetricsEndpointTest, CountersFollowAStreamedSession) {
  ASSERT_FALSE(server_->metrics_address().empty());
  const auto before = Scrape();
  EXPECT_EQ(before.at("accelpos_sessions_open"), 0);
  EXPECT_EQ(before.at("accelpos_samples_processed_total"), 0);

  sim::ScenarioOptions options;
  options.name = "thesis";
  options.seed = 2;
  options.duration_s = 10.0;  // the simulator's minimum for positioning scenarios
  auto sim = sim::Simulate(options);
  ASSERT_TRUE(sim.ok()) << sim.status().ToString();
  const auto& samples = sim->recording.samples;

  auto channel = grpc::CreateChannel(server_->listen_address(), grpc::InsecureChannelCredentials());
  auto stub = v1::PositioningService::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  auto stream = stub->Stream(&context);
  const v1::GatewayMessage open =
      server_testing::GatewayOpen("metered", &sim->true_calibration, kEstimateEvery);
  ASSERT_TRUE(stream->Write(open));
  v1::ServerMessage reply;
  ASSERT_TRUE(stream->Read(&reply));
  ASSERT_TRUE(reply.has_opened());

  auto batch = [&](std::uint64_t seq, size_t begin) {
    return server_testing::GatewayBatch(samples, seq, begin, kBatch);
  };
  // Sends one batch and reads up to its ack or rejection (estimates are skipped).
  auto exchange = [&](const v1::GatewayMessage& m) {
    ASSERT_TRUE(stream->Write(m));
    while (stream->Read(&reply)) {
      if (reply.has_ack() || reply.has_rejected()) return;
    }
    FAIL() << "the stream ended";
  };
  for (int i = 0; i < kGoodBatches; ++i) {
    exchange(batch(static_cast<std::uint64_t>(i + 1), static_cast<size_t>(i) * kBatch));
  }
  exchange(batch(kGoodBatches + 5, kGoodBatches * kBatch));  // a gap: INVALID_ARGUMENT
  ASSERT_TRUE(reply.has_rejected());
  v1::GatewayMessage unequal = batch(kGoodBatches + 1, kGoodBatches * kBatch);
  unequal.mutable_batch()->mutable_a1x()->RemoveLast();  // INVALID_ARGUMENT
  exchange(unequal);
  ASSERT_TRUE(reply.has_rejected());

  const auto during = Scrape();
  EXPECT_EQ(during.at("accelpos_sessions_open"), 1);
  EXPECT_EQ(during.at("accelpos_samples_processed_total"), kGoodBatches * kBatch);
  EXPECT_EQ(during.at("accelpos_batches_rejected_total{reason=\"INVALID_ARGUMENT\"}"), 2);
  EXPECT_EQ(during.at("accelpos_database_errors_total"), 0);
  // Estimates were written, each timed (service.md "Measures") into the latency histogram.
  EXPECT_GT(during.at("accelpos_estimate_latency_seconds_count"), 0);
  EXPECT_EQ(during.at("accelpos_estimate_latency_seconds_bucket{le=\"+Inf\"}"),
            during.at("accelpos_estimate_latency_seconds_count"));
  EXPECT_LE(during.at("accelpos_samples_per_second"), kGoodBatches * kBatch);
  // One batch at a time (each exchange waits for its ack), but the ack is written before
  // the worker counts its batch done, so the next batch may be read first: at most two.
  EXPECT_GE(during.at("accelpos_stream_queue_high_water_batches"), 1);
  EXPECT_LE(during.at("accelpos_stream_queue_high_water_batches"), 2);
  EXPECT_GE(during.at("accelpos_stream_outbox_high_water_messages"), 1);
  EXPECT_EQ(during.at("accelpos_uploads_total"), 0);
  EXPECT_EQ(during.at("accelpos_upload_bytes_total"), 0);
  EXPECT_EQ(during.at("accelpos_upload_samples_total"), 0);
  EXPECT_EQ(during.at("accelpos_upload_failures_total"), 0);

  v1::GatewayMessage close;
  close.mutable_close();
  ASSERT_TRUE(stream->Write(close));
  stream->WritesDone();
  while (stream->Read(&reply)) {
  }
  ASSERT_TRUE(stream->Finish().ok());
  auto after = Scrape();
  EXPECT_EQ(after.at("accelpos_sessions_open"), 0);
  // 1 s of data, a checkpoint every 0.2 s of it: commits are timed when the store's writer
  // thread commits them, asynchronously, so allow it a bounded number of 20 ms waits.
  constexpr int kAttempts = 100;
  for (int i = 0; i < kAttempts && after.at("accelpos_checkpoint_commit_seconds_count") < 1; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    after = Scrape();
  }
  EXPECT_GE(after.at("accelpos_checkpoint_commit_seconds_count"), 1);
  EXPECT_EQ(after.at("accelpos_checkpoint_commit_seconds_bucket{le=\"+Inf\"}"),
            after.at("accelpos_checkpoint_commit_seconds_count"));
}

// A metrics port already taken refuses start-up (rather than serving without metrics), and a
// malformed address is a configuration error naming the flag.
TEST_F(MetricsEndpointTest, BusyOrMalformedMetricsAddressRefusesStartUp) {
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db_ + ".second";
  config.metrics_address = server_->metrics_address();  // bound by the fixture's server
  auto busy = AccelposServer::Start(config);
  ASSERT_FALSE(busy.ok());
  EXPECT_EQ(busy.status().code(), StatusCode::kUnavailable) << busy.status().ToString();
  EXPECT_NE(busy.status().message().find("--metrics"), std::string::npos);
  config.metrics_address = "9461";
  auto malformed = AccelposServer::Start(config);
  ASSERT_FALSE(malformed.ok());
  EXPECT_EQ(malformed.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(malformed.status().message().find("--metrics"), std::string::npos);
}

}  // namespace
}  // namespace accelpos::server
