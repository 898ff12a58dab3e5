#pragma once
// The one writer of an SQLite store: a thread that owns the write connection and runs write
// jobs from a queue. Whatever is queued while a transaction commits goes into the next one
// (group commit), so many small writes share one fsync; each job still gets its own
// outcome, because jobs of a group run in savepoints and a failed group is re-run job by
// job. Jobs that carry the same coalescing key (a session's checkpoint) replace a queued
// predecessor that has not started: only the newest state is written, and every waiter of
// the replaced job is told when the newer one commits.
//
// `done` callbacks run on the writer thread after COMMIT returned. With synchronous=FULL on
// the write connection that is when the data survives a power loss.

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include "core/common/status.h"
#include "storage/sqlite_connection.h"

namespace accelpos::storage::sqlite {

class Writer {
 public:
  using Job = std::function<Status(Connection&)>;
  using Done = std::function<void(const Status&)>;

  // max_group_jobs bounds one transaction (and so the latency of its first job).
  Writer(std::unique_ptr<Connection> connection, std::size_t max_group_jobs);
  // Runs what is queued, then stops the thread.
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  void Submit(Job job, Done done);
  // Empty key: never coalesced.
  void SubmitCoalesced(const std::string& key, Job job, Done done);
  // Submits and waits for the commit.
  Status Run(Job job);

 private:
  struct Entry {
    std::string key;
    Job job;
    std::vector<Done> dones;
  };

  void Loop();
  void RunGroup(std::vector<Entry>& group);
  Status RunAlone(Entry& entry);

  std::unique_ptr<Connection> connection_;
  const std::size_t max_group_jobs_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::shared_ptr<Entry>> queue_;                        // guarded by mutex_
  std::unordered_map<std::string, std::shared_ptr<Entry>> queued_;  // key -> queued entry
  bool stopping_ = false;                                           // guarded by mutex_
  std::thread thread_;
};

}  // namespace accelpos::storage::sqlite
