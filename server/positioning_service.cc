#include "server/positioning_service.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <deque>
#include <functional>
#include <future>
#include <limits>
#include <random>

#include <nlohmann/json.hpp>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/io/calibration_json.h"
#include "core/io/result_json.h"
#include "core/session/session_pipeline.h"
#include "server/auth.h"
#include "server/grpc_status.h"
#include "server/live_session.h"
#include "server/log.h"
#include "server/sample_batch.h"
#include "server/session_messages.h"

namespace accelpos::server {

namespace v1 = accelpos::v1;
using positioning::EngineKindName;

namespace {

std::string NewSessionId() {
  static std::mutex mu;
  static std::mt19937_64 rng(std::random_device{}());
  std::lock_guard<std::mutex> lock(mu);
  return fmt::format("s-{:016x}", rng());
}

Result<RawUnits> UnitsFromProto(v1::Units u) {
  switch (u) {
    case v1::UNITS_VOLTS:
      return RawUnits::kVolts;
    case v1::UNITS_COUNTS:
      return RawUnits::kCounts;
    case v1::UNITS_SI:
      return RawUnits::kSi;
    default:
      return InvalidArgument("open.units: must be VOLTS, COUNTS or SI");
  }
}

// The pipeline a session configuration describes (Open() writes the configuration; a restart
// reads it back from the store).
Result<std::unique_ptr<session::SessionPipeline>> PipelineFromConfig(const nlohmann::json& c) {
  try {
    ACCELPOS_ASSIGN_OR_RETURN(Calibration calibration, CalibrationFromJson(c.at("calibration")));
    RawUnits units = RawUnits::kSi;
    const std::string u = c.at("units").get<std::string>();
    if (u == "volts") {
      units = RawUnits::kVolts;
    } else if (u == "counts") {
      units = RawUnits::kCounts;
    } else if (u != "si") {
      return InvalidArgument("session config: bad units '" + u + "'");
    }
    session::SessionOptions options;
    options.engines.clear();
    for (const auto& name : c.at("engines")) {
      ACCELPOS_ASSIGN_OR_RETURN(auto kind, positioning::ParseEngineKind(name.get<std::string>()));
      options.engines.push_back(kind);
    }
    options.estimate_every_samples = c.at("estimate_every_samples").get<int>();
    ChannelSet channels;
    channels.gyro = true;
    channels.accel[0] = channels.accel[1] = true;
    return session::SessionPipeline::Create(calibration, units, channels,
                                            c.at("nominal_rate_hz").get<double>(), options);
  } catch (const nlohmann::json::exception& e) {
    return DataLoss(std::string("session config: ") + e.what());
  }
}

// Hands the session's state to the store (asynchronously); durable_seq follows the commit.
// Caller holds s->mu.
void CheckpointLocked(storage::Store* store, const std::shared_ptr<LiveSession>& s,
                      const std::function<void(const Status&)>& done = nullptr) {
  if (s->applied_seq == 0 || s->applied_seq <= s->checkpointed_seq) {
    if (done) done(Status::Ok());
    return;
  }
  storage::Checkpoint c;
  c.session_id = s->id;
  c.seq = static_cast<std::int64_t>(s->applied_seq);
  c.state = s->pipeline->Checkpoint();
  s->checkpointed_seq = s->applied_seq;
  s->last_checkpoint_t_s = s->pipeline->last_t_s();
  const std::uint64_t seq = s->applied_seq;
  std::weak_ptr<LiveSession> weak = s;
  Metrics* metrics = s->metrics;
  const auto handed_off = std::chrono::steady_clock::now();
  store->WriteCheckpointAsync(
      std::move(c), [weak, id = s->id, seq, done, metrics, handed_off](const Status& st) {
        if (metrics) {
          if (st.ok()) {
            metrics->CheckpointCommitted(std::chrono::steady_clock::now() - handed_off);
          } else {
            metrics->DatabaseError();
          }
        }
        if (st.ok()) {
          if (auto live = weak.lock()) {
            std::uint64_t cur = live->durable_seq.load();
            while (cur < seq && !live->durable_seq.compare_exchange_weak(cur, seq)) {
            }
          }
        } else {
          LogError("checkpoint failed", {{"session", id}, {"seq", seq}, {"error", st.message()}});
        }
        if (done) done(st);
      });
}

}  // namespace

namespace {

// The session's refined calibration filed as proposed versions (session_messages.h); every
// engine of the session refines to the same calibration, so the first engine's. Synchronous on
// the session's worker: once per session, a few ms.
void ProposeSessionRefinement(storage::Store* store, const LiveSession& s,
                              const std::vector<session::EngineOutcome>& outcomes,
                              v1::SessionClosed* closed) {
  for (const auto& o : outcomes) {
    if (o.status.ok() && o.run.summary.refinement) {
      ProposeRefinedCalibration(store, s.sensor_set, s.id, o.run.summary.refinement->calibration,
                                s.metrics, closed->mutable_proposed_calibration_versions());
      return;
    }
  }
}

}  // namespace

void FinalizeSessionLocked(storage::Store* store, const std::shared_ptr<LiveSession>& s,
                           SessionClosedCallback stored) {
  auto message = std::make_shared<v1::ServerMessage>();
  v1::SessionClosed* closed = message->mutable_closed();
  closed->set_session_id(s->id);
  closed->set_applied_seq(s->applied_seq);
  std::vector<storage::StoredResult> finals;
  const std::vector<session::EngineOutcome> outcomes = s->pipeline->Results();
  for (const auto& outcome : outcomes) {
    v1::EngineResult* r = closed->add_results();
    r->set_engine(EngineKindName(outcome.engine));
    if (!outcome.status.ok()) {
      r->set_error(outcome.status.message());
      continue;
    }
    r->set_result_json(PositioningResultToJsonLine(outcome.run.result));
    finals.push_back(FinalResultOf(s->id, s->pipeline->last_t_s(), outcome.run.result));
  }
  ProposeSessionRefinement(store, *s, outcomes, closed);
  s->closed = true;
  store->CloseSessionAsync(s->id, std::move(finals),
                           [s, message, stored = std::move(stored)](const Status& st) {
                             if (!st.ok()) {
                               if (s->metrics) s->metrics->DatabaseError();
                               LogError("storing the final results failed",
                                        {{"session", s->id}, {"error", st.message()}});
                             }
                             s->observers.NotifyClosed(*message);
                             LogInfo("session closed", {{"session", s->id},
                                                        {"sensor_set", s->sensor_set},
                                                        {"seq", message->closed().applied_seq()},
                                                        {"stored", st.ok()}});
                             if (stored) stored(st, *message);
                           });
}

namespace {

class StreamReactor;

// What a stream's reactions (gRPC threads) and its worker tasks share. The reactor owns it
// through a shared_ptr and so does every task queued for it, so a task that runs after the
// call ended never touches a deleted reactor: `reactor_` is cleared under `mu_` in OnDone and
// every StartRead/StartWrite/Finish goes through it under `mu_`.
//
// Threads: open/resume (the first message) run on the gRPC thread that read it, before any
// other message is read; from then on every batch, close and the end of input run on the
// session's worker, in the order read. `session_` and the pipeline sink are worker-side.
class StreamState final : public session::SessionSink,
                          public SessionWriter,
                          public std::enable_shared_from_this<StreamState> {
 public:
  StreamState(PositioningServiceImpl* service, grpc::CallbackServerContext* context,
              grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage>* reactor)
      : service_(service), context_(context), reactor_(reactor) {}

  void Start() {
    std::lock_guard<std::mutex> lock(mu_);
    MaybeReadLocked();
  }

  // Invariant: `reading_` stays true until this message is queued for the worker, so the next
  // read (which the worker may start when it drains, on its own thread) can only complete
  // after this one is in the worker's FIFO: batches reach the worker in the order read. (A
  // read started by the worker before this Post made batch k+1 overtake batch k, which the
  // session rejected as a gap, under load.)
  void OnReadDone(bool ok) {
    std::shared_ptr<v1::GatewayMessage> m;
    {
      std::lock_guard<std::mutex> lock(mu_);
      m = std::move(in_);
      if (ended_) {  // finished already: what is still read is dropped (never acked)
        reading_ = false;
        return;
      }
    }
    if (!ok) {  // the gateway half-closed or the connection broke: the session stays
      if (worker_ < 0) {
        {
          std::lock_guard<std::mutex> lock(mu_);
          reading_ = false;
        }
        FinishWhenDrained(grpc::Status::OK);
        return;
      }
      {
        std::lock_guard<std::mutex> lock(mu_);
        input_ended_ = true;
        reading_ = false;
      }
      Post([](StreamState* self) { self->EndOfInput(); });
      return;
    }
    const auto received = std::chrono::steady_clock::now();
    if (worker_ < 0) {  // the first message: open or resume, here (it decides the worker)
      const grpc::Status st = First(*m);
      if (!st.ok()) {
        {
          std::lock_guard<std::mutex> lock(mu_);
          reading_ = false;
        }
        End(st);
        return;
      }
      worker_ = service_->workers().WorkerFor(session_->id);
      std::lock_guard<std::mutex> lock(mu_);
      reading_ = false;
      Recycle(std::move(m));
      MaybeReadLocked();
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++queued_;
      service_->metrics().StreamQueued(queued_);
      if (m->has_close()) closing_read_ = true;  // nothing is read after a close
    }
    Post([m, received](StreamState* self) { self->Process(m, received); });
    std::lock_guard<std::mutex> lock(mu_);
    reading_ = false;
    MaybeReadLocked();
  }

  void OnWriteDone(bool ok) {
    std::unique_lock<std::mutex> lock(mu_);
    writing_ = false;
    if (!ok) {
      outbox_.clear();
    } else {
      outbox_.pop_front();
    }
    WriteNextLocked(lock);
  }

  void OnDone() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      reactor_ = nullptr;
      ended_ = true;
    }
    // A call that ended without its input ending (cancelled while reads were paused): the
    // session detaches after what was queued, on its worker. Without a worker, on this thread.
    if (worker_ >= 0) {
      Post([](StreamState* self) { self->Detach(); });
    } else {
      Detach();
    }
  }

  // SessionSink: estimates and convergence changes from the pipeline (the session's worker).
  void OnEstimate(const session::EstimateEvent& e) override {
    StorePeriodicIfDue(e);
    v1::ServerMessage m;
    EstimateToProto(e, m.mutable_estimate());
    session_->observers.Notify(m, /*coalescable=*/true);
    Outgoing o{std::move(m)};
    o.timed = ReceiptOf(e.t_s, &o.received);
    Enqueue(std::move(o), /*coalescable=*/true);
  }
  // The session's convergence history in the store (LiveSession::last_periodic_t_s), queued:
  // the worker never waits for the commit. Runs on the worker with session_->mu held.
  void StorePeriodicIfDue(const session::EstimateEvent& e) {
    const double every_s = service_->limits().periodic_every_s;
    const auto k = static_cast<std::size_t>(e.engine);
    if (!(every_s > 0.0) || k >= session_->last_periodic_t_s.size() ||
        e.t_s < session_->last_periodic_t_s[k] + every_s) {
      return;
    }
    session_->last_periodic_t_s[k] = e.t_s;
    Metrics* metrics = &service_->metrics();
    const std::string id = session_->id;
    service_->store()->AddResultsAsync({PeriodicResultOf(id, e)}, [metrics, id](const Status& st) {
      if (st.ok()) return;
      metrics->DatabaseError();
      LogError("storing a periodic result failed", {{"session", id}, {"error", st.message()}});
    });
  }
  void OnConvergence(const session::ConvergenceEvent& e) override {
    v1::ServerMessage m;
    ConvergenceToProto(e, m.mutable_convergence());
    session_->observers.Notify(m, false);
    Enqueue(std::move(m), false);
  }
  void OnCalibrationUpdate(const session::CalibrationUpdateEvent& e) override {
    v1::ServerMessage m;
    CalibrationUpdateToProto(e, m.mutable_calibration_update());
    session_->observers.Notify(m, false);
    Enqueue(std::move(m), false);
  }

  // SessionWriter (the session's worker): the idle sweeper checkpointed and expired it.
  void SessionExpired(const std::string& why) override {
    if (session_) session_->attached = false;
    session_.reset();
    End({grpc::StatusCode::UNAVAILABLE, why});
  }

 private:
  // Queued messages beyond which a new estimate replaces a queued one of the same engine, and
  // a new ack the queued ack: what a reader that stopped reading can cost (an ack plus one
  // estimate per engine, and the few convergence changes and rejections).
  static constexpr size_t kCoalesceAbove = 32;
  // Applied batches per ack while more are queued (AckApplied): 8 × 50 samples = 0.4 s of
  // data at 1 kHz, as many batches as a stream may queue by default.
  static constexpr std::uint64_t kAckEvery = 8;
  // Batches whose receipt times are kept for the latency measure: the half SG window (150 ms
  // at 1 kHz) spans 3 batches of 50; 64 covers it for batches down to 3 samples.
  static constexpr size_t kReceipts = 64;

  struct Outgoing {
    v1::ServerMessage m;
    std::chrono::steady_clock::time_point received{};  // of the batch holding the sample
    bool timed = false;                                // an estimate with a known receipt
  };
  struct Receipt {
    double t_first_s = 0.0;
    double t_last_s = 0.0;
    std::chrono::steady_clock::time_point at{};
  };

  // Runs fn(this) on the session's worker (keeps this state alive until it has run).
  template <typename Fn>
  void Post(Fn fn) {
    service_->workers().Submit(
        worker_, [self = shared_from_this(), fn = std::move(fn)]() mutable { fn(self.get()); });
  }

  // Starts the next read unless one is outstanding, the call ended, the input ended or closed,
  // or max_queued_batches are waiting for the worker. A read paused on a full queue resumes
  // (`from_worker`) only once the worker has drained it to half: one StartRead from the worker
  // per max/2 batches instead of one per batch (each costs a poller wake-up on the worker's
  // thread: a fifth of the server's CPU at saturation with rls); the reads in between chain
  // from OnReadDone, and the half still queued keeps the worker busy meanwhile.
  void MaybeReadLocked(bool from_worker = false) {
    if (reading_ || ended_ || input_ended_ || closing_read_ || reactor_ == nullptr) return;
    const size_t max_queued = service_->limits().max_queued_batches;
    if (queued_ >= max_queued) return;
    if (from_worker && queued_ > max_queued / 2) return;
    if (free_.empty()) {
      in_ = std::make_shared<v1::GatewayMessage>();
    } else {
      in_ = std::move(free_.back());
      free_.pop_back();
    }
    reading_ = true;
    reactor_->StartRead(in_.get());
  }

  void Recycle(std::shared_ptr<v1::GatewayMessage> m) {
    if (m && free_.size() <= service_->limits().max_queued_batches) {
      m->Clear();
      free_.push_back(std::move(m));
    }
  }

  // The worker: one batch or close, in the order read.
  void Process(const std::shared_ptr<v1::GatewayMessage>& m,
               std::chrono::steady_clock::time_point received) {
    bool ended;
    {
      std::lock_guard<std::mutex> lock(mu_);
      ended = ended_;
    }
    if (!ended && session_) {
      if (service_->shutting_down()) {
        Detach();  // checkpoints the session
        End({grpc::StatusCode::UNAVAILABLE,
             "the server is shutting down: resume the session after it restarts"});
      } else {
        received_ = received;
        const grpc::Status st = Handle(*m);
        if (!st.ok()) {
          Detach();
          End(st);
        }
      }
    }
    std::lock_guard<std::mutex> lock(mu_);
    --queued_;
    Recycle(m);
    MaybeReadLocked(/*from_worker=*/true);
  }

  // The worker: the gateway half-closed after everything queued before it was processed.
  void EndOfInput() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (ended_) return;
    }
    Detach();
    End(grpc::Status::OK);
  }

  // Ends the call with `st` once the queued messages are written; nothing more is processed.
  void End(grpc::Status st) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (ended_) return;
      ended_ = true;
    }
    FinishWhenDrained(std::move(st));
  }

  // The receipt time of the batch that held sample time `t_s` (false when it is older than
  // the receipts kept).
  bool ReceiptOf(double t_s, std::chrono::steady_clock::time_point* at) const {
    const size_t n = std::min(receipts_n_, kReceipts);
    for (size_t k = 0; k < n; ++k) {  // newest first
      const Receipt& r = receipts_[(receipts_n_ - 1 - k) % kReceipts];
      if (r.t_last_s < t_s) return false;
      if (r.t_first_s <= t_s) {
        *at = r.at;
        return true;
      }
    }
    return false;
  }

  grpc::Status First(const v1::GatewayMessage& m) {
    // server/auth.h: gateway:<set> (or admin) on the set the open names or the resumed
    // session belongs to, checked before anything else is looked up or created.
    if (Status st = AuthorizeStreamOpen(service_->store(), *context_, m); !st.ok()) {
      return ToGrpcStatus(st);
    }
    if (m.has_open()) return Open(m.open());
    if (m.has_resume()) return Resume(m.resume());
    return {grpc::StatusCode::INVALID_ARGUMENT,
            "the first message of a stream must be `open` or `resume`"};
  }

  grpc::Status Handle(const v1::GatewayMessage& m) {
    if (m.has_batch()) {
      Batch(m.batch());
      return grpc::Status::OK;
    }
    if (m.has_close()) {
      Close();
      return grpc::Status::OK;
    }
    return {grpc::StatusCode::INVALID_ARGUMENT,
            "after open/resume only `batch` and `close` messages are allowed"};
  }

  grpc::Status Open(const v1::SessionOpen& o) {
    if (o.sensor_set().empty()) {
      return {grpc::StatusCode::INVALID_ARGUMENT, "open.sensor_set is required"};
    }
    const auto& md = context_->client_metadata();
    if (auto it = md.find("x-accelpos-sensor-set"); it != md.end()) {
      const std::string routed(it->second.data(), it->second.size());
      if (routed != o.sensor_set()) {
        return {grpc::StatusCode::INVALID_ARGUMENT,
                fmt::format("metadata x-accelpos-sensor-set '{}' differs from open.sensor_set "
                            "'{}'",
                            routed, o.sensor_set())};
      }
    }
    auto units = UnitsFromProto(o.units());
    if (!units.ok()) return ToGrpcStatus(units.status());
    storage::Store* store = service_->store();
    auto set = store->GetSensorSet(o.sensor_set());
    if (!set.ok()) {
      if (set.status().code() != StatusCode::kNotFound || !o.create_sensor_set()) {
        return ToGrpcStatus(set.status());
      }
      storage::SensorSet fresh;
      fresh.id = o.sensor_set();
      fresh.description = "created by a gateway's open (create_sensor_set)";
      fresh.raw_units = *units;
      if (Status st = store->CreateSensorSet(fresh); !st.ok()) return ToGrpcStatus(st);
    }
    Calibration calibration;
    std::vector<v1::CalibrationVersionRef> versions;
    if (!o.calibration_json().empty()) {
      auto parsed = ParseCalibrationJson(o.calibration_json());
      if (!parsed.ok()) {
        return {grpc::StatusCode::INVALID_ARGUMENT,
                "open.calibration_json: " + parsed.status().message()};
      }
      calibration = std::move(parsed).value();
    } else {
      auto current = store->CurrentCalibration(o.sensor_set());
      if (current.ok()) {
        calibration = std::move(current).value();
        auto in_force = store->VersionsInForce(o.sensor_set(), storage::kEndOfTime);
        if (in_force.ok()) {
          for (const auto& v : *in_force) {
            v1::CalibrationVersionRef ref;
            ref.set_component(v.component);
            ref.set_version(v.version);
            versions.push_back(ref);
          }
        }
      } else if (*units == RawUnits::kSi) {
        calibration =
            Calibration::IdentitySi(2, set.ok() ? set->gravity_mps2 : kStandardGravityMps2);
      } else {
        return {grpc::StatusCode::FAILED_PRECONDITION,
                fmt::format("sensor set '{}' has no calibration in force, which {} input needs",
                            o.sensor_set(), o.units() == v1::UNITS_VOLTS ? "volts" : "counts")};
      }
    }
    nlohmann::json engines = nlohmann::json::array();
    for (const auto& name : o.engines()) {
      auto kind = positioning::ParseEngineKind(name);
      if (!kind.ok()) {
        return {grpc::StatusCode::INVALID_ARGUMENT, "open.engines: " + kind.status().message()};
      }
      engines.push_back(name);
    }
    if (engines.empty()) {
      for (auto kind : session::SessionOptions{}.engines) {
        engines.push_back(positioning::EngineKindName(kind));
      }
    }
    const nlohmann::json config = {
        {"units", RawUnitsName(*units)},
        {"nominal_rate_hz", o.nominal_rate_hz()},
        {"engines", engines},
        {"estimate_every_samples", o.estimate_every_samples() > 0
                                       ? static_cast<int>(o.estimate_every_samples())
                                       : session::SessionOptions{}.estimate_every_samples},
        {"inline_calibration", !o.calibration_json().empty()},
        {"calibration", nlohmann::json::parse(CalibrationToJson(calibration))}};
    auto pipeline = PipelineFromConfig(config);
    if (!pipeline.ok()) {
      return {static_cast<grpc::StatusCode>(pipeline.status().code()),
              "open: " + pipeline.status().message()};
    }
    auto s = std::make_shared<LiveSession>();
    s->id = NewSessionId();
    s->sensor_set = o.sensor_set();
    s->pipeline = std::move(pipeline).value();
    s->versions = versions;
    s->config = config;
    storage::SessionRecord record;
    record.id = s->id;
    record.sensor_set = s->sensor_set;
    record.config = config;
    for (const auto& v : versions) {
      record.calibration_versions.push_back({v.component(), v.version()});
    }
    if (Status st = service_->Register(s); !st.ok()) return ToGrpcStatus(st);
    if (Status st = store->CreateSession(record); !st.ok()) {
      service_->metrics().DatabaseError();
      service_->Forget(s->id);
      return ToGrpcStatus(st);
    }
    {
      std::lock_guard<std::mutex> lock(s->mu);
      LinkLocked(s);
    }
    session_ = s;
    LogInfo("session opened", {{"session", s->id}, {"sensor_set", s->sensor_set}});
    SendOpened(false);
    return grpc::Status::OK;
  }

  grpc::Status Resume(const v1::SessionResume& r) {
    auto s = service_->FindSession(r.session_id());
    if (!s) {
      auto restored = service_->RestoreSession(r.session_id());
      if (!restored.ok()) {
        return {static_cast<grpc::StatusCode>(restored.status().code()),
                "resume: " + restored.status().message()};
      }
      s = std::move(restored).value();
    }
    bool expected = false;
    if (!s->attached.compare_exchange_strong(expected, true)) {
      return {grpc::StatusCode::FAILED_PRECONDITION,
              fmt::format("resume: session '{}' already has a live stream", r.session_id())};
    }
    {
      std::lock_guard<std::mutex> lock(s->mu);
      if (s->expired) {  // the idle sweeper got there first: its checkpoint is being stored
        s->attached = false;
        return {grpc::StatusCode::UNAVAILABLE,
                fmt::format("resume: session '{}' is being expired (idle); resume it again",
                            r.session_id())};
      }
      LinkLocked(s);
    }
    session_ = s;
    SendOpened(true);
    return grpc::Status::OK;
  }

  void SendOpened(bool resumed) {
    v1::ServerMessage m;
    v1::SessionOpened* o = m.mutable_opened();
    o->set_session_id(session_->id);
    for (const auto& v : session_->versions) *o->add_calibration_versions() = v;
    o->set_resumed(resumed);
    {
      std::lock_guard<std::mutex> lock(session_->mu);
      o->set_applied_seq(session_->applied_seq);
    }
    o->set_durable_seq(session_->durable_seq.load());
    Enqueue(std::move(m), false);
  }

  void Reject(std::uint64_t seq, const Status& st) {
    v1::ServerMessage m;
    v1::BatchRejected* r = m.mutable_rejected();
    r->set_seq(seq);
    r->set_code(StatusCodeName(st.code()));
    r->set_message(st.message());
    service_->metrics().BatchRejected(st.code());
    Enqueue(std::move(m), false);
  }

  void SendAck() {
    v1::ServerMessage m;
    acked_durable_seq_ = session_->durable_seq.load();
    m.mutable_ack()->set_applied_seq(session_->applied_seq);
    m.mutable_ack()->set_durable_seq(acked_durable_seq_);
    Enqueue(std::move(m), false);
  }

  // After an applied batch: an ack when the gateway has nothing more queued here (a gateway
  // that waits for its ack gets it at once), when durable_seq moved (only then may it free
  // buffers, service.md), and every kAckEvery batches otherwise. A gateway streaming ahead
  // thus sees applied_seq at most kAckEvery − 1 batches late, for kAckEvery times fewer acks
  // (one ack per batch was a third of the messages the server wrote with one engine).
  void AckApplied(std::uint64_t seq) {
    bool more_queued = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      more_queued = queued_ > 1;  // this batch is still counted
    }
    if (!more_queued || seq % kAckEvery == 0 ||
        session_->durable_seq.load() != acked_durable_seq_) {
      SendAck();
    }
  }

  void Batch(const v1::SampleBatch& b) {
    std::lock_guard<std::mutex> lock(session_->mu);
    session_->Touch();
    const int worker = WorkerPool::CurrentWorker();
    session_->worker_changed |= session_->worker >= 0 && session_->worker != worker;
    session_->worker = worker;
    if (b.seq() <= session_->applied_seq) {  // a resent batch: exactly once
      SendAck();
      return;
    }
    if (b.seq() != session_->applied_seq + 1) {
      Reject(b.seq(), InvalidArgument(fmt::format("batch seq {} leaves a gap (applied_seq {})",
                                                  b.seq(), session_->applied_seq)));
      return;
    }
    if (Status st = SamplesFromBatch(b, service_->limits().max_batch_samples, &samples_);
        !st.ok()) {
      Reject(b.seq(), st);
      return;
    }
    // Before the push: the estimates this batch produces look their sample's batch up.
    receipts_[receipts_n_ % kReceipts] = {samples_.front().t_s, samples_.back().t_s, received_};
    ++receipts_n_;
    if (Status st = session_->pipeline->Push(samples_.data(), samples_.size(), this); !st.ok()) {
      --receipts_n_;
      Reject(b.seq(), st);
      return;
    }
    session_->applied_seq = b.seq();
    service_->metrics().AddSamples(samples_.size());
    if (session_->pipeline->last_t_s() - session_->last_checkpoint_t_s >=
        service_->limits().checkpoint_every_s) {
      CheckpointLocked(service_->store(), session_);
    }
    AckApplied(b.seq());
  }

  // The closed message goes out, and the call ends, once the results are stored: a gateway
  // that saw `closed` finds them in GetResults. Nothing else is read after a close, so the
  // stream only waits for that commit (on the storage writer thread, not this worker).
  void Close() {
    {
      std::lock_guard<std::mutex> lock(session_->mu);
      FinalizeSessionLocked(
          service_->store(), session_,
          [self = shared_from_this()](const Status&, const v1::ServerMessage& closed) {
            self->Enqueue(closed, false);
            self->End(grpc::Status::OK);
          });
      session_->writer.reset();
    }
    service_->Forget(session_->id);
  }

  // The stream holds `session_` from now on: the idle sweeper may tell it the session expired,
  // and the latency measure subtracts the pipeline's half window. Caller holds s->mu.
  void LinkLocked(const std::shared_ptr<LiveSession>& s) {
    s->writer = weak_from_this();
    s->Touch();
    const double rate_hz = s->config.value("nominal_rate_hz", 0.0);
    // The smoother's output lags its newest input by (window - 1) / 2 samples.
    half_window_s_ = rate_hz > 0.0
                         ? 0.5 * (s->pipeline->options().engine.sg_window_s - 1.0 / rate_hz)
                         : 0.5 * s->pipeline->options().engine.sg_window_s;
  }

  void Detach() {
    std::shared_ptr<LiveSession> s = std::move(session_);
    if (!s) return;
    {
      // A dropped stream: make what was applied durable so that a restart loses nothing.
      std::lock_guard<std::mutex> lock(s->mu);
      if (!s->closed && !s->expired) CheckpointLocked(service_->store(), s);
      s->writer.reset();
    }
    s->attached = false;
  }

  void Enqueue(v1::ServerMessage m, bool coalescable) {
    Enqueue(Outgoing{std::move(m)}, coalescable);
  }

  void Enqueue(Outgoing o, bool coalescable) {
    std::unique_lock<std::mutex> lock(mu_);
    if (finished_ || reactor_ == nullptr) return;  // nobody will read it
    const bool ack = o.m.has_ack();
    if ((coalescable || ack) && outbox_.size() > kCoalesceAbove) {
      // Latest wins: drop a queued estimate of the same engine, or the queued ack (never the
      // one in flight), and queue the new one last, after what came before it.
      for (size_t i = outbox_.size(); i-- > 1;) {
        const v1::ServerMessage& q = outbox_[i].m;
        if (ack ? q.has_ack()
                : (q.has_estimate() && q.estimate().engine() == o.m.estimate().engine())) {
          outbox_.erase(outbox_.begin() + static_cast<std::ptrdiff_t>(i));
          break;
        }
      }
    }
    outbox_.push_back(std::move(o));
    service_->metrics().StreamOutbox(outbox_.size());
    WriteNextLocked(lock);
  }

  void WriteNextLocked(std::unique_lock<std::mutex>& lock) {
    if (writing_ || finished_ || reactor_ == nullptr) return;
    if (outbox_.empty()) {
      if (finish_pending_) {
        finished_ = true;
        const grpc::Status st = finish_status_;
        auto* reactor = reactor_;
        // OnDone (which clears reactor_ under mu_) cannot run before Finish is called.
        lock.unlock();
        reactor->Finish(st);
      }
      return;
    }
    writing_ = true;
    Outgoing& next = outbox_.front();
    if (next.timed) {
      // service.md "Measures": receipt of the batch holding the estimate's sample to the
      // estimate's write to the stream, minus the pipeline's inherent delay.
      service_->metrics().EstimateWritten(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - next.received).count() -
          half_window_s_);
    }
    reactor_->StartWrite(&next.m);
  }

  void FinishWhenDrained(grpc::Status st) {
    std::unique_lock<std::mutex> lock(mu_);
    if (finish_pending_) return;
    finish_pending_ = true;
    finish_status_ = std::move(st);
    WriteNextLocked(lock);
  }

  PositioningServiceImpl* service_;
  grpc::CallbackServerContext* context_;
  int worker_ = -1;  // set once the first message opened or resumed a session

  // Worker-side (and the first message's gRPC thread, before any other message is read).
  std::shared_ptr<LiveSession> session_;
  std::vector<Sample> samples_;  // reused batch buffer
  std::chrono::steady_clock::time_point received_{};
  std::array<Receipt, kReceipts> receipts_{};
  size_t receipts_n_ = 0;
  std::uint64_t acked_durable_seq_ = 0;  // in the last ack sent

  std::mutex mu_;  // guards everything below (reactions and tasks run on different threads)
  grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage>* reactor_;  // null after OnDone
  std::shared_ptr<v1::GatewayMessage> in_;                 // the outstanding read's buffer
  std::vector<std::shared_ptr<v1::GatewayMessage>> free_;  // read buffers for reuse
  bool reading_ = false;
  size_t queued_ = 0;            // batches read and not yet processed by the worker
  bool input_ended_ = false;     // the last read failed (half-close or broken call)
  bool closing_read_ = false;    // a close was read: nothing more is
  bool ended_ = false;           // End() was called or the call is done: nothing more runs
  std::deque<Outgoing> outbox_;  // front() is in flight while writing_
  bool writing_ = false;
  bool finish_pending_ = false;
  bool finished_ = false;
  grpc::Status finish_status_;
  double half_window_s_ = 0.0;
};

class StreamReactor final : public grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage> {
 public:
  StreamReactor(PositioningServiceImpl* service, grpc::CallbackServerContext* context)
      : state_(std::make_shared<StreamState>(service, context, this)) {
    state_->Start();
  }
  void OnReadDone(bool ok) override { state_->OnReadDone(ok); }
  void OnWriteDone(bool ok) override { state_->OnWriteDone(ok); }
  void OnDone() override {
    state_->OnDone();
    delete this;
  }
  void OnCancel() override {}

 private:
  std::shared_ptr<StreamState> state_;
};

}  // namespace

PositioningServiceImpl::PositioningServiceImpl(storage::Store* store, PositioningLimits limits,
                                               Metrics* metrics)
    : store_(store),
      limits_(limits),
      metrics_(metrics ? metrics : &own_metrics_),
      workers_(std::make_unique<WorkerPool>(limits.workers)) {
  if (limits_.idle_timeout_s > 0.0) {
    // A quarter of the timeout between sweeps (at most 1 s): a session expires within
    // 1.25 × the timeout of its last batch.
    const auto period = std::chrono::duration<double>(std::min(1.0, limits_.idle_timeout_s / 4));
    sweeper_ = std::thread([this, period] {
      std::unique_lock<std::mutex> lock(sweeper_mu_);
      while (!sweeper_cv_.wait_for(lock, period, [this] { return sweeper_stop_; })) {
        lock.unlock();
        ExpireIdleSessions();
        lock.lock();
      }
    });
  }
  LogInfo("positioning service ready",
          {{"workers", workers_->size()}, {"idle_timeout_s", limits_.idle_timeout_s}});
}

PositioningServiceImpl::~PositioningServiceImpl() {
  {
    std::lock_guard<std::mutex> lock(sweeper_mu_);
    sweeper_stop_ = true;
  }
  sweeper_cv_.notify_all();
  if (sweeper_.joinable()) sweeper_.join();
  workers_.reset();  // runs what is queued (the tasks reach into the registry and the store)
}

int PositioningServiceImpl::ExpireIdleSessions() {
  if (!(limits_.idle_timeout_s > 0.0) || shutting_down_) return 0;
  const auto timeout_ns = static_cast<std::int64_t>(limits_.idle_timeout_s * 1e9);
  auto now_ns = [] {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
  };
  std::vector<std::shared_ptr<LiveSession>> idle;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, s] : sessions_) {
      if (now_ns() - s->last_activity_ns.load(std::memory_order_relaxed) > timeout_ns) {
        idle.push_back(s);
      }
    }
  }
  for (const auto& s : idle) {
    // On the session's worker: after the batches already queued for it (which may find it
    // busy again), and never while one of them is being processed.
    workers_->Submit(workers_->WorkerFor(s->id), [this, s, timeout_ns, now_ns] {
      std::shared_ptr<SessionWriter> writer;
      std::uint64_t seq = 0;
      {
        std::lock_guard<std::mutex> lock(s->mu);
        if (s->closed || s->expired ||
            now_ns() - s->last_activity_ns.load(std::memory_order_relaxed) <= timeout_ns) {
          return;
        }
        s->expired = true;
        CheckpointLocked(store_, s);  // the final one (service.md: at idle timeout)
        seq = s->applied_seq;
        writer = s->writer.lock();
        s->writer.reset();
      }
      if (Status st = store_->SetSessionState(s->id, storage::SessionState::kExpired); !st.ok()) {
        metrics_->DatabaseError();
        LogError("marking a session expired failed", {{"session", s->id}, {"error", st.message()}});
      }
      Forget(s->id);
      LogInfo("session expired idle", {{"session", s->id},
                                       {"sensor_set", s->sensor_set},
                                       {"idle_timeout_s", limits_.idle_timeout_s},
                                       {"checkpoint_seq", seq}});
      const std::string why = fmt::format(
          "session '{}' had no batch for {} s (idle timeout): it was checkpointed at seq {} "
          "and expired; resume it to go on",
          s->id, limits_.idle_timeout_s, seq);
      if (writer) writer->SessionExpired(why);
      // Its watchers too: nothing more will come until a gateway resumes it (and then it is
      // a new live session to watch).
      s->observers.EndAll(why);
    });
  }
  return static_cast<int>(idle.size());
}

grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage>* PositioningServiceImpl::Stream(
    grpc::CallbackServerContext* context) {
  return new StreamReactor(this, context);
}

std::shared_ptr<LiveSession> PositioningServiceImpl::FindSession(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(id);
  return it == sessions_.end() ? nullptr : it->second;
}

Status PositioningServiceImpl::Register(const std::shared_ptr<LiveSession>& s) {
  std::lock_guard<std::mutex> lock(mu_);
  if (sessions_.size() >= limits_.max_sessions) {
    return ResourceExhausted(
        fmt::format("the server already holds {} sessions (limit)", limits_.max_sessions));
  }
  for (const auto& [id, other] : sessions_) {
    if (other->sensor_set == s->sensor_set && !other->closed) {
      return AlreadyExists(fmt::format(
          "sensor set '{}' already has a live session '{}' (resume it, or close it first)",
          s->sensor_set, id));
    }
  }
  s->attached = true;
  s->metrics = metrics_;
  s->Touch();
  sessions_[s->id] = s;
  metrics_->SetSessionsOpen(static_cast<std::int64_t>(sessions_.size()));
  return Status::Ok();
}

void PositioningServiceImpl::BeginShutdown() {
  shutting_down_ = true;
  std::vector<std::shared_ptr<LiveSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, s] : sessions_) all.push_back(s);
  }
  for (const auto& s : all) {
    s->observers.EndAll("the server is shutting down: watch again after it restarts");
  }
}

void PositioningServiceImpl::CheckpointAll() {
  workers_->Drain();  // the streams' last batches and detaches, before the final checkpoints
  std::vector<std::shared_ptr<LiveSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, s] : sessions_) all.push_back(s);
  }
  std::vector<std::future<Status>> pending;
  for (const auto& s : all) {
    auto promise = std::make_shared<std::promise<Status>>();
    pending.push_back(promise->get_future());
    std::lock_guard<std::mutex> lock(s->mu);
    if (s->closed) {
      promise->set_value(Status::Ok());
      continue;
    }
    CheckpointLocked(store_, s, [promise](const Status& st) { promise->set_value(st); });
  }
  for (auto& f : pending) {
    if (Status st = f.get(); !st.ok()) {
      LogError("shutdown checkpoint failed", {{"error", st.message()}});
    }
  }
}

Result<std::shared_ptr<LiveSession>> PositioningServiceImpl::RestoreSession(const std::string& id) {
  auto record = store_->GetSession(id);
  if (!record.ok()) {
    return NotFound(fmt::format("no session '{}' (open a new one)", id));
  }
  if (record->state == storage::SessionState::kClosed) {
    return FailedPrecondition(
        fmt::format("session '{}' is {}", id, storage::SessionStateName(record->state)));
  }
  const bool was_expired = record->state == storage::SessionState::kExpired;
  auto s = std::make_shared<LiveSession>();
  s->id = id;
  s->sensor_set = record->sensor_set;
  s->config = record->config;
  for (const auto& v : record->calibration_versions) {
    v1::CalibrationVersionRef ref;
    ref.set_component(v.component);
    ref.set_version(v.version);
    s->versions.push_back(ref);
  }
  ACCELPOS_ASSIGN_OR_RETURN(s->pipeline, PipelineFromConfig(record->config));
  auto checkpoint = store_->GetCheckpoint(id);
  if (checkpoint.ok()) {
    ACCELPOS_RETURN_IF_ERROR(s->pipeline->Restore(checkpoint->state));
    s->applied_seq = s->checkpointed_seq = static_cast<std::uint64_t>(checkpoint->seq);
    s->durable_seq = s->applied_seq;
    s->last_checkpoint_t_s = s->pipeline->last_t_s();
  } else if (checkpoint.status().code() != StatusCode::kNotFound) {
    return checkpoint.status();
  }
  ACCELPOS_RETURN_IF_ERROR(Register(s));
  if (was_expired) {  // an idle-expired session goes on from its final checkpoint
    if (Status st = store_->SetSessionState(id, storage::SessionState::kOpen); !st.ok()) {
      Forget(id);
      return st;
    }
  }
  s->attached = false;  // the resuming stream attaches itself
  LogInfo("session restored",
          {{"session", id}, {"seq", s->applied_seq}, {"had_expired_idle", was_expired}});
  return s;
}

std::shared_ptr<LiveSession> PositioningServiceImpl::FindLiveSessionOfSensorSet(
    const std::string& sensor_set) {
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& [id, s] : sessions_) {
    if (s->sensor_set == sensor_set && !s->closed) return s;
  }
  return nullptr;
}

void PositioningServiceImpl::Forget(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  sessions_.erase(id);
  metrics_->SetSessionsOpen(static_cast<std::int64_t>(sessions_.size()));
}

}  // namespace accelpos::server
