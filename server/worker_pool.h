#pragma once
// The pool of session workers (issue #7 "Backpressure"): the gRPC callback threads only read
// and write; every message of a stream is processed on one worker thread, chosen by its
// session id, so all the work of a session (batches, checkpoints, idle expiry, close) runs in
// order on one thread and the pipeline needs no lock per sample. Each worker has its own FIFO;
// its length is bounded by the streams feeding it (each stream keeps at most
// PositioningLimits::max_queued_batches batches queued and stops reading beyond, see
// positioning_service.cc), not by the pool.
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace accelpos::server {

class WorkerPool {
 public:
  using Task = std::function<void()>;

  // `workers` threads (0: std::thread::hardware_concurrency(), at least 1).
  explicit WorkerPool(int workers);
  // Runs what is queued, then joins.
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int size() const { return static_cast<int>(workers_.size()); }
  // The worker a session is pinned to: a stable hash of its id (the same on every stream of
  // the session and across restarts with the same worker count).
  int WorkerFor(const std::string& session_id) const;
  // Queues `task` on worker `index` (FIFO per worker); the destructor still runs it.
  void Submit(int index, Task task);
  // Blocks until every task queued before the call (on every worker) has run.
  void Drain();
  // The worker running the calling thread, or -1 off the pool.
  static int CurrentWorker();
  // Tasks queued on worker `index` (not counting the one running), for tests and metrics.
  size_t queued(int index) const;

 private:
  struct Worker {
    mutable std::mutex mu;
    std::condition_variable cv;
    std::deque<Task> tasks;
    bool stop = false;
    std::thread thread;
  };
  void Run(int index);

  std::vector<std::unique_ptr<Worker>> workers_;
};

}  // namespace accelpos::server
