#pragma once
// Shared fixtures for the storage tests: a fresh temporary directory per test, a settable
// clock, and realistic values (formats.md's example calibration).

#include <atomic>
#include <memory>
#include <string>

#include "core/common/calibration.h"
#include "storage/sqlite_store.h"

namespace accelpos::storage::testing {

// A directory under $TMPDIR (or /tmp), removed with everything in it on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// Starts at 2026-01-01T00:00:00Z and moves only when told (or by 1 µs per reading when
// auto_advance, so that successive events are ordered).
class FakeClock {
 public:
  static constexpr TimeUs kStart = 1767225600LL * 1000000;
  void Set(TimeUs t_us) { now_us_ = t_us; }
  TimeUs Now() { return auto_advance_ ? now_us_.fetch_add(1) : now_us_.load(); }
  void set_auto_advance(bool on) { auto_advance_ = on; }
  std::function<TimeUs()> AsFunction() {
    return [this] { return Now(); };
  }

 private:
  std::atomic<TimeUs> now_us_{kStart};
  std::atomic<bool> auto_advance_{false};
};

// formats.md's example calibration (volts), with sigmas and provenance on some components.
Calibration ExampleCalibration(const std::string& sensor_set);
SensorSet ExampleSensorSet(const std::string& id);
Provenance ExampleProvenance(const std::string& method);

// Opens (creating) a store and registers ExampleSensorSet(sensor_set); asserts on failure.
std::unique_ptr<SqliteStore> OpenStoreWithSet(const std::string& path, const StoreOptions& options,
                                              const std::string& sensor_set);

// The whole file's bytes ("" if missing), to prove a refused file was not modified.
std::string ReadFileBytes(const std::string& path);

}  // namespace accelpos::storage::testing
