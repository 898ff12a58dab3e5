// The processing model of PositioningService.Stream (issue #7 "Backpressure"): batches run
// on a pool of session workers, each session pinned to one of them; a stream keeps a bounded
// number of batches queued for its worker and stops reading beyond (a slow worker); a reader
// that stops reading gets its estimates and acks coalesced and never holds processing back;
// an idle session is checkpointed and expired, and resumes from that checkpoint.
#include "server/positioning_service.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "server/live_session.h"
#include "server/server.h"
#include "server/worker_pool.h"
#include "tests/server/server_testing.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;
using server_testing::TempDbPath;

constexpr size_t kBatch = 50;  // samples per batch, as gateways send them at 1 kHz

const sim::SimulationOutput& Thesis() { return server_testing::CachedThesis(2, 40.0); }
size_t Batches() { return Thesis().recording.samples.size() / kBatch; }

v1::GatewayMessage OpenMessage(const std::string& sensor_set, int estimate_every = 0) {
  return server_testing::GatewayOpen(sensor_set, &Thesis().true_calibration,
                                     static_cast<std::uint32_t>(estimate_every));
}

v1::GatewayMessage ResumeMessage(const std::string& id) {
  v1::GatewayMessage m;
  m.mutable_resume()->set_session_id(id);
  return m;
}

// Batch `seq` (1-based) of the recording.
v1::GatewayMessage BatchMessage(std::uint64_t seq) {
  return server_testing::GatewayBatch(Thesis().recording.samples, seq, (seq - 1) * kBatch, kBatch);
}

using server_testing::GatewayClose;

// The positioning service alone on a loopback port, so that a test reaches its registry and
// its workers.
class StreamWorkersTest : public ::testing::Test {
 protected:
  void Start(PositioningLimits limits) {
    auto store =
        OpenStore(TempDbPath(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    store_ = std::move(store).value();
    service_ = std::make_unique<PositioningServiceImpl>(store_.get(), limits, &metrics_);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    ASSERT_TRUE(server_ && port > 0);
    stub_ = v1::PositioningService::NewStub(grpc::CreateChannel(
        "127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials()));
  }
  void TearDown() override {
    if (server_) {
      service_->BeginShutdown();
      server_->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(500));
      server_->Wait();
      service_->CheckpointAll();
    }
    server_.reset();
    service_.reset();
    store_.reset();
  }

  // Writes everything, half-closes, reads to the end; the messages and the status.
  std::pair<std::vector<v1::ServerMessage>, grpc::Status> Run(
      const std::vector<v1::GatewayMessage>& in) {
    grpc::ClientContext context;
    auto stream = stub_->Stream(&context);
    for (const auto& m : in) {
      if (!stream->Write(m)) break;
    }
    stream->WritesDone();
    std::vector<v1::ServerMessage> out;
    v1::ServerMessage m;
    while (stream->Read(&m)) out.push_back(m);
    return {out, stream->Finish()};
  }
  static std::string FinalResult(const std::vector<v1::ServerMessage>& out) {
    for (const auto& m : out) {
      if (m.has_closed() && m.closed().results_size() > 0) {
        return m.closed().results(0).result_json();
      }
    }
    return "";
  }
  std::uint64_t Applied(const std::string& id) {
    auto s = service_->FindSession(id);
    if (!s) return 0;
    std::lock_guard<std::mutex> lock(s->mu);
    return s->applied_seq;
  }

  Metrics metrics_;
  std::unique_ptr<storage::Store> store_;
  std::unique_ptr<PositioningServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<v1::PositioningService::Stub> stub_;
};

TEST(WorkerPool, TasksOfAWorkerRunInOrderOnOneThread) {
  constexpr int kWorkers = 3;
  constexpr int kTasks = 200;
  WorkerPool pool(kWorkers);
  ASSERT_EQ(pool.size(), kWorkers);
  std::vector<std::vector<int>> order(kWorkers);
  std::vector<std::set<std::thread::id>> threads(kWorkers);
  std::vector<std::set<int>> indices(kWorkers);
  for (int t = 0; t < kTasks; ++t) {
    const int w = t % kWorkers;
    pool.Submit(w, [&, w, t] {  // each worker's vectors are touched by that worker only
      order[static_cast<size_t>(w)].push_back(t);
      threads[static_cast<size_t>(w)].insert(std::this_thread::get_id());
      indices[static_cast<size_t>(w)].insert(WorkerPool::CurrentWorker());
    });
  }
  pool.Drain();
  for (int w = 0; w < kWorkers; ++w) {
    const auto& o = order[static_cast<size_t>(w)];
    ASSERT_EQ(o.size(), static_cast<size_t>((kTasks - w + kWorkers - 1) / kWorkers));
    for (size_t i = 1; i < o.size(); ++i) EXPECT_LT(o[i - 1], o[i]);
    EXPECT_EQ(threads[static_cast<size_t>(w)].size(), 1u);
    EXPECT_EQ(indices[static_cast<size_t>(w)], std::set<int>({w}));
  }
  EXPECT_EQ(WorkerPool::CurrentWorker(), -1);
}

TEST(WorkerPool, SessionIdsMapToAStableWorkerInRange) {
  WorkerPool a(4), b(4);
  std::set<int> used;
  for (int i = 0; i < 64; ++i) {
    const std::string id = "s-" + std::to_string(1000003 * i);
    const int w = a.WorkerFor(id);
    EXPECT_GE(w, 0);
    EXPECT_LT(w, 4);
    EXPECT_EQ(w, b.WorkerFor(id));  // another pool (a restarted server) agrees
    used.insert(w);
  }
  EXPECT_EQ(used.size(), 4u);  // 64 ids spread over every worker
}

// Every batch of a session runs on the worker its id hashes to, also after a resume on
// another stream.
TEST_F(StreamWorkersTest, SessionsArePinnedToTheirWorker) {
  PositioningLimits limits;
  limits.workers = 2;
  Start(limits);
  constexpr int kSessions = 6;
  for (int k = 0; k < kSessions; ++k) {
    std::vector<v1::GatewayMessage> in = {OpenMessage("pin-" + std::to_string(k))};
    for (std::uint64_t b = 1; b <= 20; ++b) in.push_back(BatchMessage(b));
    auto [out, st] = Run(in);
    ASSERT_TRUE(st.ok()) << st.error_message();
    ASSERT_TRUE(out.front().has_opened());
    const std::string id = out.front().opened().session_id();
    // Resumed on a new stream: the same worker goes on.
    std::vector<v1::GatewayMessage> more = {ResumeMessage(id)};
    for (std::uint64_t b = 21; b <= 40; ++b) more.push_back(BatchMessage(b));
    grpc::Status resumed;
    for (int attempt = 0; attempt < 50; ++attempt) {  // until the first stream has detached
      resumed = Run(more).second;
      if (resumed.error_code() != grpc::StatusCode::FAILED_PRECONDITION) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_TRUE(resumed.ok()) << resumed.error_message();
    auto s = service_->FindSession(id);
    ASSERT_NE(s, nullptr);
    std::lock_guard<std::mutex> lock(s->mu);
    EXPECT_EQ(s->applied_seq, 40u);
    EXPECT_EQ(s->worker, service_->workers().WorkerFor(id));
    EXPECT_FALSE(s->worker_changed);
  }
  // Not asserted here: that the sessions used both workers. Their ids are random, so six of
  // them all land on one of two workers with probability 1/32 — a flaky test; the spread of
  // the hash is checked on fixed ids (SessionIdsMapToAStableWorkerInRange).
}

// A slow worker: the stream reads at most max_queued_batches ahead of it and then stops
// reading (HTTP/2 flow control holds the gateway); once the worker is free, everything is
// processed exactly once and the result is that of an unhindered run.
TEST_F(StreamWorkersTest, ASlowWorkerBoundsTheQueueAndStopsReading) {
  PositioningLimits limits;
  limits.workers = 1;
  limits.max_queued_batches = 4;
  Start(limits);
  std::vector<v1::GatewayMessage> reference_in = {OpenMessage("unhindered")};
  for (std::uint64_t b = 1; b <= Batches(); ++b) reference_in.push_back(BatchMessage(b));
  reference_in.push_back(GatewayClose());
  const std::string reference = FinalResult(Run(reference_in).first);
  ASSERT_FALSE(reference.empty());

  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenMessage("slow")));
  v1::ServerMessage m;
  ASSERT_TRUE(stream->Read(&m));
  ASSERT_TRUE(m.has_opened());
  const std::string id = m.opened().session_id();

  // Block the only worker.
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  service_->workers().Submit(0, [released] { released.wait(); });
  std::atomic<size_t> written{0};
  std::thread writer([&] {
    for (std::uint64_t b = 1; b <= Batches(); ++b) {
      if (!stream->Write(BatchMessage(b))) return;
      ++written;
    }
    stream->Write(GatewayClose());
    stream->WritesDone();
  });
  // Let the writer run into the bound: the batches it wrote beyond the queue sit in the
  // transport's flow-control windows, not in the server's queue.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_LE(metrics_.stream_queue_high_water(), limits.max_queued_batches);
  EXPECT_EQ(Applied(id), 0u);
  EXPECT_LE(service_->workers().queued(0), limits.max_queued_batches + 1);  // + the blocker
  release.set_value();

  std::vector<v1::ServerMessage> out;
  while (stream->Read(&m)) out.push_back(m);
  writer.join();
  ASSERT_TRUE(stream->Finish().ok());
  EXPECT_EQ(written.load(), Batches());
  EXPECT_LE(metrics_.stream_queue_high_water(), limits.max_queued_batches);
  for (const auto& x : out) EXPECT_FALSE(x.has_rejected()) << x.rejected().message();
  EXPECT_EQ(FinalResult(out), reference);
}

// A reader that stops reading: processing goes on at full speed (every batch is applied
// while the gateway reads nothing), the stream's outbox stays bounded (acks and estimates
// coalesce), and the gateway finally gets the newest ack and the close.
TEST_F(StreamWorkersTest, APausedReaderNeitherGrowsTheOutboxNorStallsProcessing) {
  PositioningLimits limits;
  limits.workers = 1;
  Start(limits);
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  // An estimate every sample: megabytes of estimates, far beyond the transport's windows.
  ASSERT_TRUE(stream->Write(OpenMessage("paused", /*estimate_every=*/1)));
  v1::ServerMessage m;
  ASSERT_TRUE(stream->Read(&m));
  const std::string id = m.opened().session_id();
  for (std::uint64_t b = 1; b <= Batches(); ++b) ASSERT_TRUE(stream->Write(BatchMessage(b)));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (Applied(id) < Batches() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_EQ(Applied(id), Batches());
  // The coalescing threshold (32 queued) + the newest ack + an estimate + what is in flight,
  // with room for the few convergence changes of one engine.
  constexpr std::uint64_t kOutboxBound = 48;
  EXPECT_LE(metrics_.stream_outbox_high_water(), kOutboxBound);
  ASSERT_TRUE(stream->Write(GatewayClose()));
  stream->WritesDone();
  std::uint64_t last_ack = 0;
  bool closed = false;
  while (stream->Read(&m)) {
    if (m.has_ack()) last_ack = m.ack().applied_seq();
    closed |= m.has_closed();
  }
  EXPECT_TRUE(stream->Finish().ok());
  EXPECT_EQ(last_ack, Batches());
  EXPECT_TRUE(closed);
}

// --idle-timeout: a session without batches is checkpointed and expired (its stream ends
// with UNAVAILABLE naming the timeout; the store says expired), and a resume goes on from the
// checkpoint to the result of an uninterrupted run.
TEST_F(StreamWorkersTest, AnIdleSessionIsCheckpointedExpiredAndResumable) {
  PositioningLimits limits;
  // Long enough that a loaded machine never pauses the gateway's own writes that long (0.3 s
  // expired sessions mid-stream under a load average of 15); the sweeper looks every 0.5 s.
  limits.idle_timeout_s = 2.0;
  Start(limits);
  std::vector<v1::GatewayMessage> reference_in = {OpenMessage("steady")};
  for (std::uint64_t b = 1; b <= Batches(); ++b) reference_in.push_back(BatchMessage(b));
  reference_in.push_back(GatewayClose());
  const std::string reference = FinalResult(Run(reference_in).first);
  ASSERT_FALSE(reference.empty());

  const std::uint64_t half = Batches() / 2;
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenMessage("idle")));
  v1::ServerMessage m;
  ASSERT_TRUE(stream->Read(&m));
  const std::string id = m.opened().session_id();
  // A watcher of the session is ended with it (not left waiting for a close that never comes).
  grpc::ClientContext watch_context;
  v1::WatchRequest watch_request;
  watch_request.set_session_id(id);
  auto watch = stub_->Watch(&watch_context, watch_request);
  for (std::uint64_t b = 1; b <= half; ++b) ASSERT_TRUE(stream->Write(BatchMessage(b)));
  // Then silence: the server ends the stream (no write from the gateway needed).
  while (stream->Read(&m)) {
  }
  const grpc::Status st = stream->Finish();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(st.error_message().find("idle timeout"), std::string::npos) << st.error_message();
  while (watch->Read(&m)) {
  }
  const grpc::Status watch_st = watch->Finish();
  EXPECT_EQ(watch_st.error_code(), grpc::StatusCode::UNAVAILABLE) << watch_st.error_message();
  EXPECT_NE(watch_st.error_message().find("idle timeout"), std::string::npos)
      << watch_st.error_message();
  EXPECT_EQ(service_->FindSession(id), nullptr);
  auto record = store_->GetSession(id);
  ASSERT_TRUE(record.ok());
  EXPECT_EQ(record->state, storage::SessionState::kExpired);
  // The final checkpoint commits asynchronously (an fsync).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    auto c = store_->GetCheckpoint(id);
    if (c.ok() && c->seq == static_cast<std::int64_t>(half)) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  auto checkpoint = store_->GetCheckpoint(id);
  ASSERT_TRUE(checkpoint.ok());
  EXPECT_EQ(checkpoint->seq, static_cast<std::int64_t>(half));

  std::vector<v1::GatewayMessage> in = {ResumeMessage(id)};
  for (std::uint64_t b = 1; b <= Batches(); ++b) in.push_back(BatchMessage(b));  // resend all
  in.push_back(GatewayClose());
  auto [out, resumed] = Run(in);
  ASSERT_TRUE(resumed.ok()) << resumed.error_message();
  ASSERT_TRUE(out.front().has_opened());
  EXPECT_TRUE(out.front().opened().resumed());
  EXPECT_EQ(out.front().opened().applied_seq(), half);
  EXPECT_EQ(FinalResult(out), reference);
}

}  // namespace
}  // namespace accelpos::server

namespace accelpos::server {
namespace {

// A live session stores each engine's estimate every periodic_every_s of its data (queued to
// the store's writer) next to the final result: its convergence history, by data time.
TEST_F(StreamWorkersTest, ALiveSessionStoresItsConvergenceHistory) {
  PositioningLimits limits;
  limits.periodic_every_s = 4.0;
  Start(limits);
  std::vector<v1::GatewayMessage> in = {OpenMessage("history")};
  for (std::uint64_t b = 1; b <= Batches(); ++b) in.push_back(BatchMessage(b));
  in.push_back(GatewayClose());
  auto [out, st] = Run(in);
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_FALSE(FinalResult(out).empty());
  const std::string id = out.front().opened().session_id();
  // The periodic rows commit asynchronously, the final ones at the close (before the closed
  // message is sent) on the same writer thread after them: once a final row is there, so are
  // they.
  Result<std::vector<storage::StoredResult>> rows = std::vector<storage::StoredResult>{};
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    rows = store_->ResultsForSession(id);
    ASSERT_TRUE(rows.ok()) << rows.status().ToString();
    bool final_seen = false;
    for (const auto& r : *rows) final_seen |= r.kind == storage::ResultKind::kFinal;
    if (final_seen) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::map<std::string, std::vector<double>> periodic;
  int finals = 0;
  for (const auto& r : *rows) {
    if (r.kind == storage::ResultKind::kFinal) {
      ++finals;
    } else {
      periodic[r.result.method].push_back(*r.data_t_s);
    }
  }
  ASSERT_GE(finals, 1);
  ASSERT_EQ(periodic.size(), static_cast<std::size_t>(finals));  // every engine has a history
  // 40 s of data, one row per 4 s from the first estimate: 9–10 per engine, 4 s apart or more.
  for (const auto& [engine, t] : periodic) {
    EXPECT_GE(t.size(), 8u) << engine;
    EXPECT_LE(t.size(), 10u) << engine;
    for (std::size_t i = 1; i < t.size(); ++i) EXPECT_GE(t[i] - t[i - 1], 4.0) << engine;
  }
}

}  // namespace
}  // namespace accelpos::server
