#pragma once
// A live positioning session as the PositioningService holds it (private to server/).
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.pb.h"
#include "core/session/session_pipeline.h"
#include "server/metrics.h"
#include "storage/store.h"

namespace accelpos::server {

// A read-only watcher of a live session (PositioningService.Watch). Deliver is called with the
// session's `mu` held (estimates and convergence changes from the pipeline) or on the storage
// writer thread (`closed`, once FinalizeSessionLocked's results committed), and must only
// queue: never block, never write to the network inline.
class SessionObserver {
 public:
  virtual ~SessionObserver() = default;
  // `coalescable`: an estimate the observer may replace by a newer one of the same engine.
  virtual void Deliver(const accelpos::v1::ServerMessage& m, bool coalescable) = 0;
  // The session ends without a close (the server is shutting down, or the idle sweeper
  // expired it): end the watch now with UNAVAILABLE and `why` rather than leave it hanging.
  virtual void EndWatch(const std::string& why) = 0;
};

// The observer list of one session, guarded by its own mutex (not the pipeline's) so that
// watchers attach and detach without waiting for a batch. Observers are held weakly: a
// watcher that went away is skipped and pruned.
class SessionObservers {
 public:
  // Cheap check for the gateway's hot path (no lock, no copy without observers).
  bool empty() const { return count_.load(std::memory_order_acquire) == 0; }

  // False when the session has already closed; `*closed` then holds its closed message.
  bool Add(const std::shared_ptr<SessionObserver>& o, accelpos::v1::ServerMessage* closed) {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) {
      *closed = closed_message_;
      return false;
    }
    list_.push_back(o);
    count_.store(list_.size(), std::memory_order_release);
    return true;
  }

  void Remove(const SessionObserver* o) {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = list_.begin(); it != list_.end();) {
      auto live = it->lock();
      it = (!live || live.get() == o) ? list_.erase(it) : it + 1;
    }
    count_.store(list_.size(), std::memory_order_release);
  }

  void Notify(const accelpos::v1::ServerMessage& m, bool coalescable) {
    if (empty()) return;
    std::lock_guard<std::mutex> lock(mu_);
    NotifyLocked(m, coalescable);
  }

  // Ends every watch with UNAVAILABLE and `why` (server shutdown, idle expiry); later Add()s
  // still succeed (a shut-down server ends them at the drain; an expired session is no longer
  // in the registry, so none can attach).
  void EndAll(const std::string& why) {
    std::vector<std::weak_ptr<SessionObserver>> list;
    {
      std::lock_guard<std::mutex> lock(mu_);
      list.swap(list_);
      count_.store(0, std::memory_order_release);
    }
    for (const auto& weak : list) {
      if (auto o = weak.lock()) o->EndWatch(why);
    }
  }

  // The last message: every observer gets `closed`, later Add()s get it at once.
  void NotifyClosed(const accelpos::v1::ServerMessage& closed) {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
    closed_message_ = closed;
    NotifyLocked(closed, false);
    list_.clear();
    count_.store(0, std::memory_order_release);
  }

 private:
  void NotifyLocked(const accelpos::v1::ServerMessage& m, bool coalescable) {
    for (const auto& weak : list_) {
      if (auto o = weak.lock()) o->Deliver(m, coalescable);
    }
  }

  mutable std::mutex mu_;
  std::atomic<size_t> count_{0};
  std::vector<std::weak_ptr<SessionObserver>> list_;
  bool closed_ = false;
  accelpos::v1::ServerMessage closed_message_;
};

// The stream attached to a session, as the session's worker sees it (positioning_service.cc):
// told when the idle sweeper expired the session, on the session's worker, with `mu` not held.
class SessionWriter {
 public:
  virtual ~SessionWriter() = default;
  // The session was checkpointed and expired: end the stream with UNAVAILABLE and `why`.
  virtual void SessionExpired(const std::string& why) = 0;
};

// Owned by the registry, used by at most one stream at a time. `mu` guards the pipeline,
// applied_seq and closed (a stream's batches, and checkpoints or closes from other threads);
// durable_seq is raised by the storage writer thread.
struct LiveSession {
  std::string id;
  std::string sensor_set;
  nlohmann::json config;  // everything needed to rebuild the pipeline (stored with the session)
  std::mutex mu;
  std::unique_ptr<session::SessionPipeline> pipeline;
  std::uint64_t applied_seq = 0;
  std::uint64_t checkpointed_seq = 0;  // newest seq handed to the store
  double last_checkpoint_t_s = -std::numeric_limits<double>::infinity();
  // Guarded by mu: data time of each engine's last stored periodic result (by EngineKind;
  // not checkpointed, so after a restart the replayed span may store a few again, which
  // readers drop: a track's times only increase).
  std::array<double, 4> last_periodic_t_s{
      -std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
      -std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  std::atomic<std::uint64_t> durable_seq{0};
  std::vector<accelpos::v1::CalibrationVersionRef> versions;
  std::atomic<bool> attached{false};
  bool closed = false;
  SessionObservers observers;  // PositioningService.Watch
  Metrics* metrics = nullptr;  // the server's (set by PositioningServiceImpl::Register)
  // Idle timeout: steady_clock time (ns since its epoch) of the last batch, open or resume.
  std::atomic<std::int64_t> last_activity_ns{0};
  bool expired = false;  // guarded by mu; the registry no longer holds it
  // Guarded by mu: the worker that processed the last batch, and whether a batch ever ran on
  // another worker than the one before (it must not: sessions are pinned).
  int worker = -1;
  bool worker_changed = false;
  std::weak_ptr<SessionWriter> writer;  // guarded by mu; the attached stream, if any
  void Touch() {
    last_activity_ns.store(std::chrono::duration_cast<std::chrono::nanoseconds>(
                               std::chrono::steady_clock::now().time_since_epoch())
                               .count(),
                           std::memory_order_relaxed);
  }
};

// Ends `s`: the final results of every engine into a SessionClosed, then queues them and the
// closed state in one store transaction (Store::CloseSessionAsync: the caller's thread, a
// session worker, never waits for the fsync). `stored` runs on the storage writer thread once
// that transaction committed (or failed: logged and counted, the results are still in the
// message), after the session's watchers got the message; it must only queue (send the
// message to the gateway, finish a call). Caller holds s->mu and removes the session from the
// registry.
using SessionClosedCallback =
    std::function<void(const Status& stored, const accelpos::v1::ServerMessage& closed)>;
void FinalizeSessionLocked(storage::Store* store, const std::shared_ptr<LiveSession>& s,
                           SessionClosedCallback stored);

}  // namespace accelpos::server
