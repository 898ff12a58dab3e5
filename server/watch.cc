// PositioningService.Watch: read-only observers of a live session. Each watcher is a
// ServerWriteReactor with one write outstanding and its own bounded outbox; the session hands
// it copies of its estimate / convergence / closed messages (SessionObservers in
// live_session.h) and never waits for it: estimates queued behind a slow reader are coalesced
// (the newest of an engine replaces the queued one), so the outbox holds at most one estimate
// per engine plus the non-coalescable messages, which are capped as well.
#include <deque>
#include <memory>
#include <mutex>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "server/auth.h"
#include "server/grpc_status.h"
#include "server/live_session.h"
#include "server/log.h"
#include "server/positioning_service.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;

// Non-coalescable messages (convergence changes) a watcher may have queued; beyond it the
// oldest queued one is dropped. Convergence changes come a few per engine and session, so a
// watcher that falls this far behind has stopped reading; `closed` is never dropped.
constexpr size_t kMaxQueued = 256;

class WatchReactor;

// What the session holds (weakly): the outbox, shared between the session's thread (Deliver)
// and gRPC's (OnWriteDone). `reactor` is cleared under `mu` in OnDone, so Deliver never
// touches a deleted reactor.
class Watcher final : public SessionObserver {
 public:
  explicit Watcher(WatchReactor* reactor) : reactor_(reactor) {}
  void Deliver(const v1::ServerMessage& m, bool coalescable) override;
  void EndWatch(const std::string& why) override {
    FinishWhenDrained({grpc::StatusCode::UNAVAILABLE, why});
  }
  void OnWriteDone(bool ok);
  void OnDone() {
    std::lock_guard<std::mutex> lock(mu_);
    reactor_ = nullptr;
  }
  // Finishes with `st` once the queued messages are written (cancel: at once).
  void FinishWhenDrained(grpc::Status st);

 private:
  void WriteNextLocked(std::unique_lock<std::mutex>& lock);

  std::mutex mu_;
  WatchReactor* reactor_;
  std::deque<v1::ServerMessage> outbox_;  // front() is in flight while writing_
  bool writing_ = false;
  bool finish_pending_ = false;
  bool finished_ = false;
  grpc::Status finish_status_;
};

class WatchReactor final : public grpc::ServerWriteReactor<v1::ServerMessage> {
 public:
  WatchReactor() : watcher_(std::make_shared<Watcher>(this)) {}

  // Attaches to `s`: `opened` first, then whatever the session sends; a session that closed
  // in between gets its closed message at once.
  void Attach(std::shared_ptr<LiveSession> s) {
    session_ = std::move(s);
    v1::ServerMessage opened;
    v1::SessionOpened* o = opened.mutable_opened();
    o->set_session_id(session_->id);
    for (const auto& v : session_->versions) *o->add_calibration_versions() = v;
    {
      std::lock_guard<std::mutex> lock(session_->mu);
      o->set_applied_seq(session_->applied_seq);
    }
    o->set_durable_seq(session_->durable_seq.load());
    watcher_->Deliver(opened, false);
    v1::ServerMessage closed;
    if (!session_->observers.Add(watcher_, &closed)) {
      watcher_->Deliver(closed, false);
    }
    LogInfo("watcher attached", {{"session", session_->id}, {"sensor_set", session_->sensor_set}});
  }

  // Ends the call without attaching (Finish goes through the watcher: exactly once).
  void Refuse(grpc::Status st) { watcher_->FinishWhenDrained(std::move(st)); }

  void OnWriteDone(bool ok) override { watcher_->OnWriteDone(ok); }
  void OnCancel() override { watcher_->FinishWhenDrained(grpc::Status::CANCELLED); }
  void OnDone() override {
    watcher_->OnDone();
    if (session_) session_->observers.Remove(watcher_.get());
    delete this;
  }

 private:
  std::shared_ptr<Watcher> watcher_;
  std::shared_ptr<LiveSession> session_;
};

void Watcher::Deliver(const v1::ServerMessage& m, bool coalescable) {
  std::unique_lock<std::mutex> lock(mu_);
  if (reactor_ == nullptr || finish_pending_) return;
  const size_t first_queued = writing_ ? 1 : 0;  // never replace the message in flight
  if (coalescable) {
    for (size_t i = first_queued; i < outbox_.size(); ++i) {
      if (outbox_[i].has_estimate() && outbox_[i].estimate().engine() == m.estimate().engine()) {
        // Latest wins, and it keeps its place after anything that came before it.
        outbox_.erase(outbox_.begin() + static_cast<std::ptrdiff_t>(i));
        break;
      }
    }
  } else if (outbox_.size() >= kMaxQueued + first_queued) {
    for (size_t i = first_queued; i < outbox_.size(); ++i) {
      if (!outbox_[i].has_estimate() && !outbox_[i].has_closed()) {
        outbox_.erase(outbox_.begin() + static_cast<std::ptrdiff_t>(i));
        break;
      }
    }
  }
  outbox_.push_back(m);
  if (m.has_closed()) {
    finish_pending_ = true;
    finish_status_ = grpc::Status::OK;
  }
  WriteNextLocked(lock);
}

void Watcher::OnWriteDone(bool ok) {
  std::unique_lock<std::mutex> lock(mu_);
  writing_ = false;
  if (!ok) {  // the watcher went away: nothing more can be written
    outbox_.clear();
    finish_pending_ = true;
    finish_status_ = grpc::Status::CANCELLED;
  } else {
    outbox_.pop_front();
  }
  WriteNextLocked(lock);
}

void Watcher::FinishWhenDrained(grpc::Status st) {
  std::unique_lock<std::mutex> lock(mu_);
  if (finish_pending_ && st.ok()) return;
  finish_pending_ = true;
  finish_status_ = std::move(st);
  if (!finish_status_.ok()) {
    // Cancelled: drop what is queued (the in-flight write completes with ok = false).
    while (outbox_.size() > (writing_ ? 1u : 0u)) outbox_.pop_back();
  }
  WriteNextLocked(lock);
}

void Watcher::WriteNextLocked(std::unique_lock<std::mutex>& lock) {
  if (writing_ || reactor_ == nullptr) return;
  if (outbox_.empty()) {
    if (finish_pending_ && !finished_) {
      finished_ = true;
      const grpc::Status st = finish_status_;
      WatchReactor* reactor = reactor_;
      // OnDone (which clears reactor_ under mu_) cannot run before Finish is called.
      lock.unlock();
      reactor->Finish(st);
    }
    return;
  }
  writing_ = true;
  reactor_->StartWrite(&outbox_.front());
}

}  // namespace

grpc::ServerWriteReactor<v1::ServerMessage>* PositioningServiceImpl::Watch(
    grpc::CallbackServerContext* context, const v1::WatchRequest* request) {
  auto* reactor = new WatchReactor();
  // server/auth.h: the sensor set decides (a gateway may watch its own), so authenticate first
  // and check the scope once the watched session's set is known.
  auto principal = Authenticate(store_, *context);
  if (!principal.ok()) {
    reactor->Refuse(ToGrpcStatus(principal.status()));
    return reactor;
  }
  if (request->target_case() == v1::WatchRequest::kSensorSet) {
    if (Status st = Permit(*principal, Rpc::kWatch, request->sensor_set()); !st.ok()) {
      reactor->Refuse(ToGrpcStatus(st));
      return reactor;
    }
  }
  if (shutting_down()) {
    reactor->Refuse({grpc::StatusCode::UNAVAILABLE, "the server is shutting down"});
    return reactor;
  }
  std::shared_ptr<LiveSession> s;
  std::string what;
  switch (request->target_case()) {
    case v1::WatchRequest::kSessionId:
      s = FindSession(request->session_id());
      what = fmt::format("session '{}'", request->session_id());
      break;
    case v1::WatchRequest::kSensorSet:
      s = FindLiveSessionOfSensorSet(request->sensor_set());
      what = fmt::format("sensor set '{}'", request->sensor_set());
      break;
    default:
      reactor->Refuse({grpc::StatusCode::INVALID_ARGUMENT, "watch: set session_id or sensor_set"});
      return reactor;
  }
  if (!s) {
    reactor->Refuse(
        {grpc::StatusCode::NOT_FOUND, fmt::format("watch: no live {} on this server", what)});
    return reactor;
  }
  if (Status st = Permit(*principal, Rpc::kWatch, s->sensor_set); !st.ok()) {
    reactor->Refuse(ToGrpcStatus(st));
    return reactor;
  }
  reactor->Attach(std::move(s));
  return reactor;
}

}  // namespace accelpos::server
