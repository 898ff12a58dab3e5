// What the store does when things go wrong: foreign or damaged files, a full disk, a
// read-only database, a writer killed mid-transaction, and many readers beside one writer.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <future>
#include <set>
#include <thread>

#include "storage/sqlite_connection.h"
#include "storage/sqlite_store.h"
#include "tests/storage/storage_testing.h"

namespace accelpos::storage {
namespace {

using testing::ExampleCalibration;
using ::testing::HasSubstr;
using testing::ReadFileBytes;
using testing::TempDir;

CalibrationVersion OffsetVersion(const std::string& set, double offset) {
  CalibrationVersion v;
  v.sensor_set = set;
  v.component = "gyro.offset";
  v.value = {{"offset", offset}};
  return v;
}

SessionRecord OpenSession(const std::string& id, const std::string& set) {
  SessionRecord s;
  s.id = id;
  s.sensor_set = set;
  return s;
}

// ---- Bad files: a clear error, nothing overwritten.

TEST(StoreBadFiles, NotADatabaseIsRefusedAndLeftAlone) {
  TempDir dir;
  const std::string path = dir.File("notes.db");
  std::ofstream(path) << "these are my notes, not a database\n" << std::string(4000, 'x');
  const std::string before = ReadFileBytes(path);
  const auto store = SqliteStore::Open(path, {});
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(store.status().message(), HasSubstr("not an SQLite database"));
  EXPECT_THAT(store.status().message(), HasSubstr("not modified"));
  EXPECT_EQ(ReadFileBytes(path), before);
  EXPECT_FALSE(std::filesystem::exists(path + "-wal"));
}

TEST(StoreBadFiles, TruncatedDatabaseIsRefusedAndLeftAlone) {
  TempDir dir;
  const std::string path = dir.File("store.db");
  {
    auto store = testing::OpenStoreWithSet(path, {}, "rig");
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
    for (int i = 0; i < 64; ++i) {
      const std::string id = "s" + std::to_string(i);
      ASSERT_TRUE(store->CreateSession(OpenSession(id, "rig")).ok());
      ASSERT_TRUE(
          store->WriteCheckpoint({id, 1, std::string(16384, char('a' + i % 26)), 0}).get().ok());
    }
  }  // the last connection's close folds the WAL into the file
  ASSERT_FALSE(std::filesystem::exists(path + "-wal"));
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size / 2);
  const std::string before = ReadFileBytes(path);
  const auto store = SqliteStore::Open(path, {});
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), StatusCode::kDataLoss) << store.status().ToString();
  EXPECT_THAT(store.status().message(), HasSubstr("refusing to open"));
  EXPECT_EQ(ReadFileBytes(path), before);
}

TEST(StoreBadFiles, SchemaFromTheFutureIsRefusedAndLeftAlone) {
  TempDir dir;
  const std::string path = dir.File("future.db");
  {
    auto store = testing::OpenStoreWithSet(path, {}, "rig");
    ASSERT_NE(store, nullptr);
  }
  {
    auto c = sqlite::Connection::Open(path, false, 1000);
    ASSERT_TRUE(c.ok());
    ASSERT_TRUE((*c)->ExecScript("PRAGMA journal_mode = DELETE; PRAGMA user_version = 99").ok());
  }
  const std::string before = ReadFileBytes(path);
  const auto store = SqliteStore::Open(path, {});
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(store.status().message(), HasSubstr("schema version 99 is newer"));
  EXPECT_EQ(ReadFileBytes(path), before);
}

// ---- Disk full (max_page_count) and read-only (mode=ro).

TEST(StoreLimits, DiskFullFailsTheWriteCleanlyAndReadsGoOn) {
  TempDir dir;
  StoreOptions options;
  // 4 KiB pages: ~1.2 MB, room for the schema and a few dozen 16 KB checkpoints.
  options.max_page_count = 300;
  auto store = testing::OpenStoreWithSet(dir.File("small.db"), options, "rig");
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
  Status failure;
  int written = 0;
  constexpr int kMaxAttempts = 1000;  // far more than 300 pages can hold
  for (int i = 0; i < kMaxAttempts && failure.ok(); ++i) {
    const std::string id = "s" + std::to_string(i);
    failure = store->CreateSession(OpenSession(id, "rig"));
    if (failure.ok()) failure = store->WriteCheckpoint({id, 7, std::string(16384, 'c'), 0}).get();
    if (failure.ok()) ++written;
  }
  ASSERT_FALSE(failure.ok()) << "the page limit was never reached";
  EXPECT_EQ(failure.code(), StatusCode::kResourceExhausted) << failure.ToString();
  EXPECT_THAT(failure.message(), HasSubstr("full"));
  EXPECT_GT(written, 0);
  // Earlier data intact and still served.
  const auto current = store->CurrentCalibration("rig");
  ASSERT_TRUE(current.ok()) << current.status().ToString();
  EXPECT_EQ(*current, ExampleCalibration("rig"));
  for (int i = 0; i < written; ++i) {
    const auto cp = store->GetCheckpoint("s" + std::to_string(i));
    ASSERT_TRUE(cp.ok()) << i;
    EXPECT_EQ(cp->state, std::string(16384, 'c'));
  }
  // An upload's session with its results does not fit: refused whole, no session left open.
  SessionRecord upload = OpenSession("up", "rig");
  StoredResult row;
  row.session_id = "up";
  row.kind = ResultKind::kPeriodic;
  row.result.method = "rls";
  constexpr int kRows = 2000;  // about 0.4 MB of result JSON: more than the free pages
  const Status full = store->StoreClosedSession(upload, std::vector<StoredResult>(kRows, row));
  EXPECT_EQ(full.code(), StatusCode::kResourceExhausted) << full.ToString();
  EXPECT_EQ(store->GetSession("up").status().code(), StatusCode::kNotFound);
  // The writer is still alive: a write that fits goes through.
  EXPECT_TRUE(store->SetSessionState("s0", SessionState::kClosed).ok());
}

TEST(StoreLimits, ReadOnlyDatabaseServesReadsAndRefusesWrites) {
  TempDir dir;
  const std::string path = dir.File("ro.db");
  {
    auto store = testing::OpenStoreWithSet(path, {}, "rig");
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
    ASSERT_TRUE(store->CreateSession(OpenSession("s", "rig")).ok());
  }
  const std::string before = ReadFileBytes(path);
  auto store = SqliteStore::Open("file:" + path + "?mode=ro", {});
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  EXPECT_TRUE((*store)->read_only());
  const auto current = (*store)->CurrentCalibration("rig");
  ASSERT_TRUE(current.ok()) << current.status().ToString();
  EXPECT_EQ(*current, ExampleCalibration("rig"));
  const auto put = (*store)->PutCalibration(OffsetVersion("rig", 1.0));
  EXPECT_EQ(put.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(put.status().message(), HasSubstr("read-only"));
  EXPECT_EQ((*store)->WriteCheckpoint({"s", 1, "x", 0}).get().code(),
            StatusCode::kFailedPrecondition);
  store->reset();
  EXPECT_EQ(ReadFileBytes(path), before);
}

// ---- Crash safety: SIGKILL a writer mid-loop; every commit it reported must be there.

struct Report {
  char kind;  // 'c': calibration row id committed; 'k': checkpoint seq durable
  std::int64_t value;
};

[[noreturn]] void WriterChild(const std::string& path, int fd) {
  auto store = SqliteStore::Open(path, {});
  if (!store.ok()) _exit(3);
  const auto session = (*store)->GetSession("s");
  if (!session.ok()) _exit(8);
  // Checkpoint seqs continue from the previous round's durable one.
  for (std::int64_t i = session->durable_seq / 2 + 1;; ++i) {
    auto v = (*store)->PutCalibration(OffsetVersion("rig", static_cast<double>(i)));
    if (!v.ok()) _exit(4);
    Report r{'c', v->id};
    if (write(fd, &r, sizeof r) != sizeof r) _exit(5);
    // A checkpoint that is not waited for, then one that is: both in flight at the kill.
    (*store)->WriteCheckpointAsync({"s", 2 * i - 1, std::string(16384, 'p'), 0},
                                   [](const Status&) {});
    if (!(*store)->WriteCheckpoint({"s", 2 * i, std::string(16384, 'q'), 0}).get().ok()) _exit(6);
    Report k{'k', 2 * i};
    if (write(fd, &k, sizeof k) != sizeof k) _exit(7);
  }
}

TEST(StoreCrashSafety, KilledWriterLosesNothingItReportedCommitted) {
  TempDir dir;
  const std::string path = dir.File("crash.db");
  {
    auto store = testing::OpenStoreWithSet(path, {}, "rig");
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->CreateSession(OpenSession("s", "rig")).ok());
  }  // no storage thread is alive when we fork
  constexpr int kRounds = 3;
  std::set<std::int64_t> committed;
  std::int64_t durable_seq = 0;
  for (int round = 0; round < kRounds; ++round) {
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      close(fds[0]);
      WriterChild(path, fds[1]);
    }
    close(fds[1]);
    // Let the child commit a different number of versions each round, then kill it while it
    // is in the middle of its loop.
    const int reports_before_kill = 20 + 17 * round;
    Report r;
    int seen = 0;
    while (seen < reports_before_kill && read(fds[0], &r, sizeof r) == sizeof r) {
      ++seen;
      if (r.kind == 'c') committed.insert(r.value);
      if (r.kind == 'k') durable_seq = std::max(durable_seq, r.value);
    }
    if (seen < reports_before_kill) {
      int wstatus = 0;
      waitpid(child, &wstatus, 0);
      FAIL() << "the writer child died early with exit code " << WEXITSTATUS(wstatus);
    }
    kill(child, SIGKILL);
    while (read(fds[0], &r, sizeof r) == sizeof r) {  // reports written before the kill
      if (r.kind == 'c') committed.insert(r.value);
      if (r.kind == 'k') durable_seq = std::max(durable_seq, r.value);
    }
    close(fds[0]);
    int wstatus = 0;
    ASSERT_EQ(waitpid(child, &wstatus, 0), child);
    ASSERT_TRUE(WIFSIGNALED(wstatus)) << "child exited with " << WEXITSTATUS(wstatus);

    StoreOptions check;
    check.full_integrity_check = true;
    auto store = SqliteStore::Open(path, check);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    const auto history = (*store)->CalibrationHistory("rig", "gyro.offset");
    ASSERT_TRUE(history.ok());
    std::set<std::int64_t> stored;
    for (const auto& v : *history) stored.insert(v.id);
    for (std::int64_t id : committed) EXPECT_TRUE(stored.count(id)) << "lost calibration " << id;
    const auto session = (*store)->GetSession("s");
    ASSERT_TRUE(session.ok());
    EXPECT_GE(session->durable_seq, durable_seq);
    const auto cp = (*store)->GetCheckpoint("s");
    ASSERT_TRUE(cp.ok());
    EXPECT_EQ(cp->seq, session->durable_seq);  // checkpoint and session move together
    EXPECT_EQ(cp->state.size(), 16384u);
  }
}

// ---- Concurrency: readers beside one writer, no SQLITE_BUSY reaches a caller.

TEST(StoreConcurrency, ManyReadersOneWriterNeverSeeErrors) {
  TempDir dir;
  auto store = testing::OpenStoreWithSet(dir.File("busy.db"), {}, "rig");
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
  ASSERT_TRUE(store->CreateSession(OpenSession("s", "rig")).ok());

  constexpr int kReaders = 6;
  constexpr int kWrites = 150;
  std::atomic<bool> stop{false};
  std::atomic<int> read_errors{0};
  std::atomic<int> regressions{0};
  std::atomic<long> reads{0};
  std::vector<std::thread> readers;
  for (int t = 0; t < kReaders; ++t) {
    readers.emplace_back([&] {
      int last_version = 0;
      while (!stop.load()) {
        const auto versions = store->VersionsInForce("rig", kEndOfTime);
        const auto cal = store->CurrentCalibration("rig");
        const auto session = store->GetSession("s");
        if (!versions.ok() || !cal.ok() || !session.ok()) {
          ++read_errors;
          continue;
        }
        for (const auto& v : *versions) {
          if (v.component != "gyro.offset") continue;
          if (v.version < last_version) ++regressions;  // a reader never goes back in time
          last_version = v.version;
        }
        ++reads;
      }
    });
  }
  int write_errors = 0;
  std::vector<std::future<Status>> checkpoints;
  for (int i = 0; i < kWrites; ++i) {
    if (!store->PutCalibration(OffsetVersion("rig", i)).ok()) ++write_errors;
    checkpoints.push_back(store->WriteCheckpoint({"s", i + 1, std::string(16384, 'z'), 0}));
  }
  for (auto& f : checkpoints) write_errors += f.get().ok() ? 0 : 1;
  stop = true;
  for (auto& t : readers) t.join();
  EXPECT_EQ(write_errors, 0);
  EXPECT_EQ(read_errors.load(), 0);
  EXPECT_EQ(regressions.load(), 0);
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(store->GetSession("s")->durable_seq, kWrites);
}

TEST(StoreConcurrency, ManyThreadsWritingEachGetTheirOwnOutcome) {
  TempDir dir;
  auto store = testing::OpenStoreWithSet(dir.File("writers.db"), {}, "rig");
  ASSERT_NE(store, nullptr);
  constexpr int kThreads = 4;
  constexpr int kPerThread = 40;
  std::vector<std::thread> threads;
  std::atomic<int> errors{0};
  std::mutex ids_mutex;
  std::set<int> versions;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < kPerThread; ++i) {
        const auto v = store->ProposeCalibration(OffsetVersion("rig", t * 1000 + i));
        if (!v.ok()) {
          ++errors;
          continue;
        }
        std::lock_guard<std::mutex> lock(ids_mutex);
        versions.insert(v->version);
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors.load(), 0);
  // Versions are dense and unique: 1..N with no duplicates.
  EXPECT_EQ(versions.size(), static_cast<std::size_t>(kThreads * kPerThread));
  EXPECT_EQ(*versions.rbegin(), kThreads * kPerThread);
}

}  // namespace
}  // namespace accelpos::storage
