// Storage speed targets (the storage issue): >= 20 000 current-calibration lookups/s, and
// >= 500 durable checkpoint writes/s of 16 KB each, group-committed, on the build machine.
// The database lives on the same file system as the repository (never tmpfs: fsync must
// mean something); set ACCELPOS_BENCH_DIR to choose another directory.
#include <benchmark/benchmark.h>

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <future>
#include <memory>
#include <string>
#include <vector>

#include "storage/sqlite_store.h"

namespace accelpos::storage {
namespace {

constexpr std::size_t kCheckpointBytes = 16 * 1024;
constexpr int kHistoryVersions = 20;  // versions per component, so lookups search a history
constexpr int kSessions = 64;

const bool kContext = [] {
  benchmark::AddCustomContext("build_type", ACCELPOS_BUILD_TYPE);
  return true;
}();

std::string BenchDir() {
  const char* dir = std::getenv("ACCELPOS_BENCH_DIR");
  std::string base = dir != nullptr ? dir : std::string(ACCELPOS_BENCH_DEFAULT_DIR);
  return base + "/storage-bench-" + std::to_string(::getpid());
}

Calibration BenchCalibration() {
  Calibration c;
  c.sensor_set = "rig";
  GyroCalibration g;
  g.offset = 2.40733;
  g.sensitivity_per_rad_s = 1.4324;
  g.filter = GyroFilterSettings{};
  c.gyro = g;
  for (int k = 0; k < 2; ++k) {
    AccelCalibration a;
    a.bias = Vec2(1.3582, 1.3477);
    a.sensitivity_per_g << -0.143378, -0.000160, -0.000160, -0.145368;
    a.delta_rad = k == 1 ? 0.0132 : 0.0;
    c.accelerometers[k] = a;
  }
  return c;
}

// One store per process, shared by the benchmarks below.
struct Fixture {
  std::string dir = BenchDir();
  std::unique_ptr<SqliteStore> store;
  Fixture() {
    std::filesystem::create_directories(dir);
    auto opened = SqliteStore::Open(dir + "/bench.db", {});
    if (!opened.ok()) std::abort();
    store = std::move(opened).value();
    SensorSet set;
    set.id = "rig";
    if (!store->CreateSensorSet(set).ok()) std::abort();
    for (int v = 0; v < kHistoryVersions; ++v) {
      if (!store->StoreCalibration(BenchCalibration(), {true, "", "bench", ""}).ok()) std::abort();
    }
    for (int s = 0; s < kSessions; ++s) {
      SessionRecord r;
      r.id = "s" + std::to_string(s);
      r.sensor_set = "rig";
      if (!store->CreateSession(r).ok()) std::abort();
    }
  }
  ~Fixture() {
    store.reset();
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
};

Fixture& Shared() {
  static Fixture fixture;
  return fixture;
}

void BM_CurrentCalibrationLookup(benchmark::State& state) {
  SqliteStore& store = *Shared().store;
  for (auto _ : state) {
    auto cal = store.CurrentCalibration("rig");
    if (!cal.ok()) {
      state.SkipWithError(cal.status().ToString().c_str());
      break;
    }
    benchmark::DoNotOptimize(cal);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_CurrentCalibrationLookup)->ThreadRange(1, 2)->UseRealTime();

// "Which calibration was in force at T?": never memoised, so this is the cost of the SQL
// (pins, a skip scan over components, one index seek each) and of assembling the result.
void BM_CalibrationAsOfLookup(benchmark::State& state) {
  SqliteStore& store = *Shared().store;
  const TimeUs now_us = std::chrono::duration_cast<std::chrono::microseconds>(
                            std::chrono::system_clock::now().time_since_epoch())
                            .count();
  for (auto _ : state) {
    auto cal = store.CalibrationAsOf("rig", now_us);
    if (!cal.ok()) {
      state.SkipWithError(cal.status().ToString().c_str());
      break;
    }
    benchmark::DoNotOptimize(cal);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_CalibrationAsOfLookup)->UseRealTime();

// Each iteration: one 16 KB checkpoint for each of `sessions` sessions, queued at once (as
// the sessions of a busy server do), then waited for. items/s = durable checkpoints/s.
void BM_DurableCheckpointWrites(benchmark::State& state) {
  SqliteStore& store = *Shared().store;
  const int sessions = static_cast<int>(state.range(0));
  const std::string payload(kCheckpointBytes, 'c');
  static std::int64_t seq = 0;
  std::vector<std::future<Status>> pending;
  pending.reserve(sessions);
  for (auto _ : state) {
    ++seq;
    pending.clear();
    for (int s = 0; s < sessions; ++s) {
      pending.push_back(store.WriteCheckpoint({"s" + std::to_string(s), seq, payload, 0}));
    }
    for (auto& f : pending) {
      const Status status = f.get();
      if (!status.ok()) state.SkipWithError(status.ToString().c_str());
    }
  }
  state.SetItemsProcessed(state.iterations() * sessions);
  state.SetBytesProcessed(state.iterations() * sessions * kCheckpointBytes);
}
BENCHMARK(BM_DurableCheckpointWrites)->Arg(1)->Arg(8)->Arg(kSessions)->UseRealTime();

}  // namespace
}  // namespace accelpos::storage
