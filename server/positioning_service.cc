#include "server/positioning_service.h"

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
#include "server/grpc_status.h"
#include "server/live_session.h"

namespace accelpos::server {

namespace v1 = accelpos::v1;
using positioning::ConvergenceStateName;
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

// Columns → samples, checking lengths first (the pipeline checks values and times).
Status SamplesFromBatch(const v1::SampleBatch& b, size_t max_samples, std::vector<Sample>* out) {
  const size_t n = static_cast<size_t>(b.t_s_size());
  if (n == 0) return InvalidArgument("batch: t_s is empty");
  if (n > max_samples) {
    return ResourceExhausted(
        fmt::format("batch: {} samples exceed the limit of {}", n, max_samples));
  }
  auto check = [&](int size, const char* name, bool optional) -> Status {
    if (optional && size == 0) return Status::Ok();
    if (static_cast<size_t>(size) != n) {
      return InvalidArgument(
          fmt::format("batch: column {} has {} values, t_s has {}", name, size, n));
    }
    return Status::Ok();
  };
  ACCELPOS_RETURN_IF_ERROR(check(b.gyro_size(), "gyro", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a1x_size(), "a1x", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a1y_size(), "a1y", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a2x_size(), "a2x", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a2y_size(), "a2y", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.encoder_rad_size(), "encoder_rad", true));
  out->resize(n);
  for (size_t i = 0; i < n; ++i) {
    Sample& s = (*out)[i];
    const int k = static_cast<int>(i);
    s.t_s = b.t_s(k);
    s.gyro = b.gyro(k);
    s.accel[0] = Vec2(b.a1x(k), b.a1y(k));
    s.accel[1] = Vec2(b.a2x(k), b.a2y(k));
    if (b.encoder_rad_size() > 0) s.encoder_rad = b.encoder_rad(k);
  }
  return Status::Ok();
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
                      std::function<void(const Status&)> done = nullptr) {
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
      std::move(c), [weak, seq, done, metrics, handed_off](const Status& st) {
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
          spdlog::error("checkpoint at seq {} failed: {}", seq, st.message());
        }
        if (done) done(st);
      });
}

}  // namespace

void FinalizeSessionLocked(storage::Store* store, LiveSession* s, v1::SessionClosed* out) {
  out->set_session_id(s->id);
  out->set_applied_seq(s->applied_seq);
  for (const auto& outcome : s->pipeline->Results()) {
    v1::EngineResult* r = out->add_results();
    r->set_engine(EngineKindName(outcome.engine));
    if (!outcome.status.ok()) {
      r->set_error(outcome.status.message());
      continue;
    }
    r->set_result_json(PositioningResultToJsonLine(outcome.run.result));
    storage::StoredResult stored;
    stored.session_id = s->id;
    stored.data_t_s = s->pipeline->last_t_s();
    stored.kind = storage::ResultKind::kFinal;
    stored.convergence = outcome.run.result.converged ? storage::ConvergenceState::kConverged
                                                      : storage::ConvergenceState::kNotConverged;
    stored.result = outcome.run.result;
    if (auto added = store->AddResult(stored); !added.ok()) {
      if (s->metrics) s->metrics->DatabaseError();
      spdlog::error("session {}: storing the {} result failed: {}", s->id, r->engine(),
                    added.status().message());
    }
  }
  if (Status st = store->SetSessionState(s->id, storage::SessionState::kClosed); !st.ok()) {
    if (s->metrics) s->metrics->DatabaseError();
    spdlog::error("session {}: closing in the store failed: {}", s->id, st.message());
  }
  s->closed = true;
  v1::ServerMessage closed;
  *closed.mutable_closed() = *out;
  s->observers.NotifyClosed(closed);
  spdlog::info("session {} closed after seq {}", s->id, s->applied_seq);
}

namespace {

class StreamReactor final : public grpc::ServerBidiReactor<v1::GatewayMessage, v1::ServerMessage>,
                            public session::SessionSink {
 public:
  StreamReactor(PositioningServiceImpl* service, grpc::CallbackServerContext* context)
      : service_(service), context_(context) {
    StartRead(&in_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the gateway half-closed or the connection broke: the session stays
      Detach();
      FinishWhenDrained(grpc::Status::OK);
      return;
    }
    if (service_->shutting_down() && session_) {
      Detach();  // checkpoints the session
      FinishWhenDrained({grpc::StatusCode::UNAVAILABLE,
                         "the server is shutting down: resume the session after it restarts"});
      return;
    }
    const grpc::Status st = Handle(in_);
    if (!st.ok()) {
      Detach();
      FinishWhenDrained(st);
      return;
    }
    if (closing_) {
      FinishWhenDrained(grpc::Status::OK);
      return;
    }
    StartRead(&in_);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    writing_ = false;
    if (!ok) {
      outbox_.clear();
    } else {
      outbox_.pop_front();
    }
    WriteNextLocked(lock);
  }

  void OnDone() override {
    Detach();
    delete this;
  }

  void OnCancel() override {}

  // SessionSink: estimates and convergence changes from the pipeline (read thread).
  void OnEstimate(const session::EstimateEvent& e) override {
    v1::ServerMessage m;
    v1::Estimate* out = m.mutable_estimate();
    out->set_engine(EngineKindName(e.engine));
    out->set_t_s(e.t_s);
    out->set_sample_count(static_cast<std::uint64_t>(e.sample_count));
    out->set_omega_rad_s(e.omega_rad_s);
    out->set_alpha_rad_s2(e.alpha_rad_s2);
    auto vec = [](v1::Vec2* v, const Vec2& x) {
      v->set_x(x.x());
      v->set_y(x.y());
    };
    vec(out->mutable_l_in_a1(), e.estimate.l_in_a1);
    vec(out->mutable_r_in_a1(), e.estimate.r_in_a1);
    vec(out->mutable_joint_in_a1(), 0.5 * e.estimate.l_in_a1 - e.estimate.r_in_a1);
    out->set_distance_a1_a2_m(e.distances.a1_a2);
    out->set_distance_joint_a1_m(e.distances.joint_a1);
    out->set_distance_joint_a2_m(e.distances.joint_a2);
    out->set_sigma_distance_a1_a2_m(e.distances.sigma_a1_a2);
    out->set_sigma_distance_joint_a1_m(e.distances.sigma_joint_a1);
    out->set_sigma_distance_joint_a2_m(e.distances.sigma_joint_a2);
    out->set_state(ConvergenceStateName(e.state));
    session_->observers.Notify(m, /*coalescable=*/true);
    Enqueue(std::move(m), /*coalescable=*/true);
  }
  void OnConvergence(const session::ConvergenceEvent& e) override {
    v1::ServerMessage m;
    v1::ConvergenceChange* c = m.mutable_convergence();
    c->set_engine(EngineKindName(e.engine));
    c->set_t_s(e.t_s);
    c->set_from_state(ConvergenceStateName(e.from));
    c->set_to_state(ConvergenceStateName(e.to));
    session_->observers.Notify(m, false);
    Enqueue(std::move(m), false);
  }

 private:
  // Queued messages beyond which a new estimate replaces a queued one of the same engine.
  static constexpr size_t kCoalesceAbove = 32;

  grpc::Status Handle(const v1::GatewayMessage& m) {
    if (!session_) {
      if (m.has_open()) return Open(m.open());
      if (m.has_resume()) return Resume(m.resume());
      return {grpc::StatusCode::INVALID_ARGUMENT,
              "the first message of a stream must be `open` or `resume`"};
    }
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
    for (const auto& v : versions)
      record.calibration_versions.push_back({v.component(), v.version()});
    if (Status st = service_->Register(s); !st.ok()) return ToGrpcStatus(st);
    if (Status st = store->CreateSession(record); !st.ok()) {
      service_->metrics().DatabaseError();
      service_->Forget(s->id);
      return ToGrpcStatus(st);
    }
    session_ = s;
    spdlog::info("session {} opened for sensor set {}", s->id, s->sensor_set);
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
    m.mutable_ack()->set_applied_seq(session_->applied_seq);
    m.mutable_ack()->set_durable_seq(session_->durable_seq.load());
    Enqueue(std::move(m), false);
  }

  void Batch(const v1::SampleBatch& b) {
    std::lock_guard<std::mutex> lock(session_->mu);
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
    if (Status st = session_->pipeline->Push(samples_.data(), samples_.size(), this); !st.ok()) {
      Reject(b.seq(), st);
      return;
    }
    session_->applied_seq = b.seq();
    service_->metrics().AddSamples(samples_.size());
    if (session_->pipeline->last_t_s() - session_->last_checkpoint_t_s >=
        service_->limits().checkpoint_every_s) {
      CheckpointLocked(service_->store(), session_);
    }
    SendAck();
  }

  void Close() {
    v1::ServerMessage m;
    {
      std::lock_guard<std::mutex> lock(session_->mu);
      FinalizeSessionLocked(service_->store(), session_.get(), m.mutable_closed());
    }
    service_->Forget(session_->id);
    Enqueue(std::move(m), false);
    closing_ = true;
  }

  void Detach() {
    std::shared_ptr<LiveSession> s;
    {
      std::lock_guard<std::mutex> lock(mu_);
      s = std::move(session_);
    }
    if (!s) return;
    {
      // A dropped stream: make what was applied durable so that a restart loses nothing.
      std::lock_guard<std::mutex> lock(s->mu);
      if (!s->closed) CheckpointLocked(service_->store(), s);
    }
    s->attached = false;
  }

  void Enqueue(v1::ServerMessage m, bool coalescable) {
    std::unique_lock<std::mutex> lock(mu_);
    if (coalescable && outbox_.size() > kCoalesceAbove) {
      // Latest wins: replace a queued estimate of the same engine (never the one in flight).
      for (size_t i = outbox_.size(); i-- > 1;) {
        if (outbox_[i].has_estimate() && outbox_[i].estimate().engine() == m.estimate().engine()) {
          outbox_[i] = std::move(m);
          return;
        }
      }
    }
    outbox_.push_back(std::move(m));
    WriteNextLocked(lock);
  }

  void WriteNextLocked(std::unique_lock<std::mutex>& lock) {
    if (writing_) return;
    if (outbox_.empty()) {
      if (finish_pending_ && !finished_) {
        finished_ = true;
        const grpc::Status st = finish_status_;
        lock.unlock();
        Finish(st);
      }
      return;
    }
    writing_ = true;
    StartWrite(&outbox_.front());
  }

  void FinishWhenDrained(grpc::Status st) {
    std::unique_lock<std::mutex> lock(mu_);
    finish_pending_ = true;
    finish_status_ = std::move(st);
    WriteNextLocked(lock);
  }

  PositioningServiceImpl* service_;
  grpc::CallbackServerContext* context_;
  v1::GatewayMessage in_;
  std::vector<Sample> samples_;  // reused batch buffer
  std::shared_ptr<LiveSession> session_;
  bool closing_ = false;

  std::mutex mu_;  // guards the outbox and the finish flags (writes complete on other threads)
  std::deque<v1::ServerMessage> outbox_;
  bool writing_ = false;
  bool finish_pending_ = false;
  bool finished_ = false;
  grpc::Status finish_status_;
};

}  // namespace

PositioningServiceImpl::~PositioningServiceImpl() = default;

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
  for (const auto& s : all) s->observers.ShutDown();
}

void PositioningServiceImpl::CheckpointAll() {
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
    if (Status st = f.get(); !st.ok()) spdlog::error("shutdown checkpoint: {}", st.message());
  }
}

Result<std::shared_ptr<LiveSession>> PositioningServiceImpl::RestoreSession(const std::string& id) {
  auto record = store_->GetSession(id);
  if (!record.ok()) {
    return NotFound(fmt::format("no session '{}' (open a new one)", id));
  }
  if (record->state != storage::SessionState::kOpen) {
    return FailedPrecondition(
        fmt::format("session '{}' is {}", id, storage::SessionStateName(record->state)));
  }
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
  s->attached = false;  // the resuming stream attaches itself
  spdlog::info("session {} restored at seq {}", id, s->applied_seq);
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
