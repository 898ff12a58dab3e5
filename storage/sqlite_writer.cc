#include "storage/sqlite_writer.h"

#include <future>
#include <utility>

namespace accelpos::storage::sqlite {

Writer::Writer(std::unique_ptr<Connection> connection, std::size_t max_group_jobs)
    : connection_(std::move(connection)),
      max_group_jobs_(max_group_jobs == 0 ? 1 : max_group_jobs),
      thread_([this] { Loop(); }) {}

Writer::~Writer() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void Writer::Submit(Job job, Done done) {
  SubmitCoalesced(std::string(), std::move(job), std::move(done));
}

void Writer::SubmitCoalesced(const std::string& key, Job job, Done done) {
  {
    std::unique_lock<std::mutex> lock(mutex_);
    if (stopping_) {
      lock.unlock();
      if (done) done(Unavailable("the store is shutting down; nothing was written"));
      return;
    }
    if (!key.empty()) {
      const auto it = queued_.find(key);
      if (it != queued_.end()) {
        // The queued job has not started (the writer erases the key when it takes a group):
        // the newer state supersedes it in place.
        it->second->job = std::move(job);
        it->second->dones.push_back(std::move(done));
        return;
      }
    }
    auto entry = std::make_shared<Entry>();
    entry->key = key;
    entry->job = std::move(job);
    entry->dones.push_back(std::move(done));
    if (!key.empty()) queued_.emplace(key, entry);
    queue_.push_back(std::move(entry));
  }
  cv_.notify_one();
}

Status Writer::Run(Job job) {
  std::promise<Status> promise;
  std::future<Status> future = promise.get_future();
  Submit(std::move(job), [&promise](const Status& status) { promise.set_value(status); });
  return future.get();
}

void Writer::Loop() {
  for (;;) {
    std::vector<Entry> group;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      while (!queue_.empty() && group.size() < max_group_jobs_) {
        std::shared_ptr<Entry> entry = std::move(queue_.front());
        queue_.pop_front();
        if (!entry->key.empty()) queued_.erase(entry->key);
        group.push_back(std::move(*entry));
      }
    }
    RunGroup(group);
  }
}

Status Writer::RunAlone(Entry& entry) {
  Status status = connection_->BeginImmediate();
  if (!status.ok()) return status;
  status = entry.job(*connection_);
  if (status.ok()) status = connection_->Commit();
  if (!status.ok()) connection_->Rollback();
  return status;
}

void Writer::RunGroup(std::vector<Entry>& group) {
  std::vector<Status> outcomes(group.size());
  bool group_ok = group.size() > 1;
  if (group_ok) {
    group_ok = connection_->BeginImmediate().ok();
    for (std::size_t i = 0; group_ok && i < group.size(); ++i) {
      group_ok = connection_->Execute("SAVEPOINT job").ok();
      if (!group_ok) break;
      outcomes[i] = group[i].job(*connection_);
      if (!connection_->InTransaction()) {
        // SQLite rolled the whole transaction back (e.g. SQLITE_FULL): the jobs before this
        // one are lost too, so the group is re-run job by job below.
        group_ok = false;
        break;
      }
      if (!outcomes[i].ok()) {
        group_ok = connection_->Execute("ROLLBACK TO job").ok();
      }
      group_ok = group_ok && connection_->Execute("RELEASE job").ok();
    }
    if (group_ok) group_ok = connection_->Commit().ok();
    if (!group_ok) connection_->Rollback();
  }
  if (!group_ok) {
    for (std::size_t i = 0; i < group.size(); ++i) outcomes[i] = RunAlone(group[i]);
  }
  for (std::size_t i = 0; i < group.size(); ++i) {
    for (const Done& done : group[i].dones) {
      if (done) done(outcomes[i]);
    }
  }
}

}  // namespace accelpos::storage::sqlite
