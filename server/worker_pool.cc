#include "server/worker_pool.h"

#include <algorithm>
#include <cstdint>
#include <future>

#include "server/log.h"

namespace accelpos::server {
namespace {
thread_local int t_current_worker = -1;
}  // namespace

WorkerPool::WorkerPool(int workers) {
  if (workers <= 0) workers = static_cast<int>(std::thread::hardware_concurrency());
  workers = std::max(1, workers);
  for (int i = 0; i < workers; ++i) workers_.push_back(std::make_unique<Worker>());
  for (int i = 0; i < workers; ++i)
    workers_[static_cast<size_t>(i)]->thread = std::thread([this, i] { Run(i); });
}

WorkerPool::~WorkerPool() {
  for (auto& w : workers_) {
    std::lock_guard<std::mutex> lock(w->mu);
    w->stop = true;
    w->cv.notify_all();
  }
  for (auto& w : workers_) w->thread.join();
}

int WorkerPool::WorkerFor(const std::string& session_id) const {
  // FNV-1a: stable across processes and standard libraries (std::hash is not).
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : session_id) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return static_cast<int>(h % workers_.size());
}

void WorkerPool::Submit(int index, Task task) {
  Worker& w = *workers_[static_cast<size_t>(index) % workers_.size()];
  std::lock_guard<std::mutex> lock(w.mu);
  w.tasks.push_back(std::move(task));
  w.cv.notify_one();
}

void WorkerPool::Drain() {
  std::vector<std::future<void>> done;
  for (int i = 0; i < size(); ++i) {
    if (CurrentWorker() == i) continue;  // a task cannot wait for its own worker
    auto p = std::make_shared<std::promise<void>>();
    done.push_back(p->get_future());
    Submit(i, [p] { p->set_value(); });
  }
  for (auto& f : done) f.wait();
}

int WorkerPool::CurrentWorker() { return t_current_worker; }

size_t WorkerPool::queued(int index) const {
  const Worker& w = *workers_[static_cast<size_t>(index) % workers_.size()];
  std::lock_guard<std::mutex> lock(w.mu);
  return w.tasks.size();
}

void WorkerPool::Run(int index) {
  t_current_worker = index;
  Worker& w = *workers_[static_cast<size_t>(index)];
  for (;;) {
    Task task;
    {
      std::unique_lock<std::mutex> lock(w.mu);
      w.cv.wait(lock, [&] { return w.stop || !w.tasks.empty(); });
      if (w.tasks.empty()) return;  // stop, and everything queued has run
      task = std::move(w.tasks.front());
      w.tasks.pop_front();
    }
    try {
      task();
    } catch (const std::exception& e) {
      LogError("unexpected exception", {{"worker", index}, {"what", e.what()}});
    }
  }
}

}  // namespace accelpos::server
