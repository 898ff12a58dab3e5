#include "tests/bench/stream_api_servers.h"

#include <deque>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "server/sample_batch.h"
#include "server/session_messages.h"
#include "server/worker_pool.h"

namespace accelpos::bench {
namespace {

constexpr std::size_t kMaxBatchSamples = 100000;  // the real server's default limit

// One stream's work, on whichever single thread owns the stream at the time: the replies to
// each message are appended to `out` (the caller's, reused).
class StreamWork final : public session::SessionSink {
 public:
  StreamWork(const PipelineFactory* factory, std::atomic<std::uint64_t>* samples)
      : factory_(factory), samples_(samples) {}

  // False: end the call with `*status` (a first message that is not an open, a pipeline that
  // cannot be made). A bad batch is rejected in the stream, as the real server does.
  bool Handle(const v1::GatewayMessage& m, std::vector<v1::ServerMessage>* out,
              grpc::Status* status) {
    out_ = out;
    if (!pipeline_) {
      if (!m.has_open()) {
        *status = {grpc::StatusCode::INVALID_ARGUMENT, "the first message must be an open"};
        return false;
      }
      auto p = (*factory_)(m.open());
      if (!p.ok()) {
        *status = {grpc::StatusCode::INVALID_ARGUMENT, p.status().message()};
        return false;
      }
      pipeline_ = std::move(p).value();
      out->emplace_back().mutable_opened()->set_session_id("bench");
      return true;
    }
    if (!m.has_batch()) return true;  // a close: the caller finishes
    const v1::SampleBatch& b = m.batch();
    Status st = server::SamplesFromBatch(b, kMaxBatchSamples, &rows_);
    if (st.ok()) st = pipeline_->Push(rows_.data(), rows_.size(), this);
    if (!st.ok()) {
      v1::BatchRejected* r = out->emplace_back().mutable_rejected();
      r->set_seq(b.seq());
      r->set_code("INVALID_ARGUMENT");
      r->set_message(st.message());
      return true;
    }
    samples_->fetch_add(rows_.size(), std::memory_order_relaxed);
    out->emplace_back().mutable_ack()->set_applied_seq(b.seq());
    return true;
  }

  void OnEstimate(const session::EstimateEvent& e) override {
    server::EstimateToProto(e, out_->emplace_back().mutable_estimate());
  }
  void OnConvergence(const session::ConvergenceEvent& e) override {
    server::ConvergenceToProto(e, out_->emplace_back().mutable_convergence());
  }

 private:
  const PipelineFactory* factory_;
  std::atomic<std::uint64_t>* samples_;
  std::unique_ptr<session::SessionPipeline> pipeline_;
  std::vector<Sample> rows_;
  std::vector<v1::ServerMessage>* out_ = nullptr;
};

// ---- callback API ------------------------------------------------------------------------

// The reactor deletes itself once gRPC has called OnDone and no worker task refers to it
// (`tasks_`), so a task never touches a deleted reactor.
class CallbackStream final : public grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage> {
 public:
  CallbackStream(server::WorkerPool* pool, int worker, const PipelineFactory* factory,
                 std::atomic<std::uint64_t>* samples)
      : pool_(pool), worker_(worker), work_(factory, samples) {
    reading_ = true;
    StartRead(&in_);
  }

  void OnReadDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    reading_ = false;
    if (!ok) {
      input_ended_ = true;
      MaybeFinishLocked();
      return;
    }
    if (!opened_) {  // the open, on this thread, before anything else is read (as the server)
      grpc::Status st;
      if (!work_.Handle(in_, &replies_, &st)) {
        finished_ = true;
        Finish(st);
        return;
      }
      opened_ = true;
      MoveRepliesLocked();
      StartReadLocked();
      return;
    }
    auto m = std::make_shared<v1::GatewayMessage>(std::move(in_));
    if (m->has_close()) closing_ = true;
    ++queued_;
    ++tasks_;
    // Queued before the next read starts: batches reach the worker in the order read.
    pool_->Submit(worker_, [this, m] { Process(*m); });
    if (closing_) return;
    if (queued_ < kMaxQueued) {
      StartReadLocked();
    } else {
      paused_ = true;
    }
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    writing_ = false;
    if (ok) {
      outbox_.pop_front();
    } else {
      outbox_.clear();
    }
    WriteNextLocked();
    MaybeFinishLocked();
  }

  void OnDone() override {
    std::unique_lock<std::mutex> lock(mu_);
    done_ = true;
    const bool last = tasks_ == 0;
    lock.unlock();
    if (last) delete this;
  }

 private:
  static constexpr int kMaxQueued = 8;  // the real server's default max_queued_batches

  // The stream's worker.
  void Process(const v1::GatewayMessage& m) {
    worker_replies_.clear();
    grpc::Status st;
    const bool go_on = work_.Handle(m, &worker_replies_, &st);
    std::unique_lock<std::mutex> lock(mu_);
    --queued_;
    if (m.has_close()) close_processed_ = true;
    if (!done_) {
      for (auto& r : worker_replies_) outbox_.push_back(std::move(r));
      WriteNextLocked();
      if (!go_on && !finished_) {
        finished_ = true;
        Finish(st);
      }
      if (paused_ && queued_ <= kMaxQueued / 2 && !closing_) {
        paused_ = false;
        StartReadLocked();
      }
      MaybeFinishLocked();
    }
    const bool last = --tasks_ == 0 && done_;
    lock.unlock();
    if (last) delete this;
  }

  void MoveRepliesLocked() {
    for (auto& r : replies_) outbox_.push_back(std::move(r));
    replies_.clear();
    WriteNextLocked();
  }
  void StartReadLocked() {
    if (done_ || finished_ || reading_) return;
    reading_ = true;
    StartRead(&in_);
  }
  void WriteNextLocked() {
    if (writing_ || done_ || finished_ || outbox_.empty()) return;
    writing_ = true;
    StartWrite(&outbox_.front());
  }
  void MaybeFinishLocked() {
    const bool input_over = close_processed_ || (input_ended_ && queued_ == 0);
    if (!input_over || writing_ || !outbox_.empty() || finished_ || done_) return;
    finished_ = true;
    Finish(grpc::Status::OK);
  }

  server::WorkerPool* pool_;
  const int worker_;
  StreamWork work_;  // the open on a gRPC thread, then only on the worker
  std::mutex mu_;
  v1::GatewayMessage in_;
  std::vector<v1::ServerMessage> replies_, worker_replies_;
  std::deque<v1::ServerMessage> outbox_;  // front() is in flight while writing_
  int queued_ = 0, tasks_ = 0;
  bool opened_ = false, reading_ = false, paused_ = false, writing_ = false;
  bool closing_ = false, close_processed_ = false, input_ended_ = false;
  bool finished_ = false, done_ = false;
};

class CallbackServer final : public StreamApiServer,
                             public v1::PositioningService::CallbackService {
 public:
  CallbackServer(int workers, PipelineFactory factory)
      : pool_(workers), factory_(std::move(factory)) {}
  ~CallbackServer() override { Shutdown(); }

  Status Start() {
    int port = 0;
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(this);
    server_ = builder.BuildAndStart();
    if (!server_ || port == 0) return Unavailable("the callback server did not start");
    address_ = "127.0.0.1:" + std::to_string(port);
    return Status::Ok();
  }

  grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage>* Stream(
      grpc::CallbackServerContext* /*context*/) override {
    // Round robin stands for the real server's hash of the session id.
    const int worker = static_cast<int>(next_worker_++ % static_cast<unsigned>(pool_.size()));
    return new CallbackStream(&pool_, worker, &factory_, &samples_);
  }

  const std::string& address() const override { return address_; }
  std::uint64_t samples() const override { return samples_.load(); }
  void Shutdown() override {
    if (!server_) return;
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    pool_.Drain();
    server_.reset();
  }

 private:
  server::WorkerPool pool_;
  PipelineFactory factory_;
  std::atomic<std::uint64_t> samples_{0};
  std::atomic<unsigned> next_worker_{0};
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
};

// ---- async (completion-queue) API ----------------------------------------------------------

class AsyncCall;

// What every call of an AsyncServer shares.
struct AsyncShared {
  v1::PositioningService::AsyncService service;
  const PipelineFactory* factory = nullptr;
  std::atomic<std::uint64_t> samples{0};
  std::atomic<int> live_calls{0};  // accepted and not deleted yet
};

// A tag: which operation of which call completed.
struct AsyncOp {
  AsyncCall* call;
  void (AsyncCall::*done)(bool ok);
};

// Lives on one completion queue, polled by one thread only: no lock. `pending_` counts the
// operations started and not completed; the call deletes itself when it reaches 0 after the
// end (finished, or the accept failed at shutdown).
class AsyncCall {
 public:
  AsyncCall(AsyncShared* shared, grpc::ServerCompletionQueue* cq)
      : shared_(shared), cq_(cq), work_(shared->factory, &shared->samples) {
    ++pending_;
    shared_->service.RequestStream(&context_, &stream_, cq_, cq_, &accept_);
  }
  ~AsyncCall() {
    if (accepted_) --shared_->live_calls;
  }
  AsyncCall(const AsyncCall&) = delete;
  AsyncCall& operator=(const AsyncCall&) = delete;

  static void Dispatch(void* tag, bool ok) {
    auto* op = static_cast<AsyncOp*>(tag);
    AsyncCall* call = op->call;
    --call->pending_;
    (call->*(op->done))(ok);
    if (call->pending_ == 0 && call->over_) delete call;
  }

 private:
  void Accepted(bool ok) {
    if (!ok) {  // the queue is shutting down
      over_ = true;
      return;
    }
    accepted_ = true;
    ++shared_->live_calls;
    new AsyncCall(shared_, cq_);  // the next call on this queue
    StartRead();
  }
  void ReadDone(bool ok) {
    if (!ok) {
      input_ended_ = true;
      MaybeFinish();
      return;
    }
    replies_.clear();
    grpc::Status st;
    if (!work_.Handle(in_, &replies_, &st)) {
      outbox_.clear();
      StartFinish(st);
      return;
    }
    for (auto& r : replies_) outbox_.push_back(std::move(r));
    if (in_.has_close()) {
      input_ended_ = true;
    } else {
      StartRead();
    }
    WriteNext();
    MaybeFinish();
  }
  void WriteDone(bool ok) {
    writing_ = false;
    if (ok) {
      outbox_.pop_front();
    } else {
      outbox_.clear();
    }
    WriteNext();
    MaybeFinish();
  }
  void FinishDone(bool /*ok*/) { over_ = true; }

  void StartRead() {
    ++pending_;
    stream_.Read(&in_, &read_);
  }
  void WriteNext() {
    if (writing_ || finishing_ || outbox_.empty()) return;
    writing_ = true;
    ++pending_;
    stream_.Write(outbox_.front(), &write_);
  }
  // After the input ended (half-close, close message, broken call): once everything is written.
  void MaybeFinish() {
    if (input_ended_ && !writing_ && outbox_.empty() && !finishing_) StartFinish(grpc::Status::OK);
  }
  void StartFinish(const grpc::Status& st) {
    if (finishing_) return;
    finishing_ = true;
    ++pending_;
    stream_.Finish(st, &finish_);
  }

  AsyncShared* shared_;
  grpc::ServerCompletionQueue* cq_;
  StreamWork work_;
  grpc::ServerContext context_;
  grpc::ServerAsyncReaderWriter<v1::ServerMessage, v1::GatewayMessage> stream_{&context_};
  AsyncOp accept_{this, &AsyncCall::Accepted}, read_{this, &AsyncCall::ReadDone},
      write_{this, &AsyncCall::WriteDone}, finish_{this, &AsyncCall::FinishDone};
  v1::GatewayMessage in_;
  std::vector<v1::ServerMessage> replies_;
  std::deque<v1::ServerMessage> outbox_;  // front() is in flight while writing_
  int pending_ = 0;
  bool accepted_ = false, writing_ = false, input_ended_ = false, finishing_ = false;
  bool over_ = false;
};

class AsyncServer final : public StreamApiServer {
 public:
  AsyncServer(int workers, PipelineFactory factory)
      : workers_(workers), factory_(std::move(factory)) {
    shared_.factory = &factory_;
  }
  ~AsyncServer() override { Shutdown(); }

  Status Start() {
    int port = 0;
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&shared_.service);
    for (int i = 0; i < workers_; ++i) queues_.push_back(builder.AddCompletionQueue());
    server_ = builder.BuildAndStart();
    if (!server_ || port == 0) return Unavailable("the async server did not start");
    address_ = "127.0.0.1:" + std::to_string(port);
    for (auto& q : queues_) {
      // A few accepting calls per queue, so new streams do not wait for one to be re-armed.
      for (int k = 0; k < 4; ++k) new AsyncCall(&shared_, q.get());
      grpc::ServerCompletionQueue* cq = q.get();
      threads_.emplace_back([cq] {
        void* tag = nullptr;
        bool ok = false;
        while (cq->Next(&tag, &ok)) AsyncCall::Dispatch(tag, ok);
      });
    }
    return Status::Ok();
  }

  const std::string& address() const override { return address_; }
  std::uint64_t samples() const override { return shared_.samples.load(); }
  void Shutdown() override {
    if (!server_) return;
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    // The cancelled calls still start their Finish on their queue: a queue is shut down only
    // once no accepted call is left (bounded wait), then the accepting calls complete (not ok)
    // and delete themselves as the queue drains.
    for (int i = 0; i < 2000 && shared_.live_calls.load() > 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    for (auto& q : queues_) q->Shutdown();
    for (auto& t : threads_) t.join();
    threads_.clear();
    server_.reset();
    queues_.clear();
  }

 private:
  const int workers_;
  PipelineFactory factory_;
  AsyncShared shared_;
  std::vector<std::unique_ptr<grpc::ServerCompletionQueue>> queues_;
  std::vector<std::thread> threads_;
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
};

}  // namespace

Result<std::unique_ptr<StreamApiServer>> StartStreamApiServer(StreamApi api, int workers,
                                                              PipelineFactory factory) {
  if (api == StreamApi::kCallback) {
    auto s = std::make_unique<CallbackServer>(workers, std::move(factory));
    if (Status st = s->Start(); !st.ok()) return st;
    return std::unique_ptr<StreamApiServer>(std::move(s));
  }
  auto s = std::make_unique<AsyncServer>(workers, std::move(factory));
  if (Status st = s->Start(); !st.ok()) return st;
  return std::unique_ptr<StreamApiServer>(std::move(s));
}

}  // namespace accelpos::bench
