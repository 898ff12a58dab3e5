#pragma once
// The server's Prometheus metrics (issue #7 "Operations"): a fixed registry of atomics, so a
// hot path only does a relaxed fetch_add (no lock, no allocation per sample or batch), and
// Render() writes the text exposition format (version 0.0.4) that `/metrics` serves.
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>

#include "core/common/status.h"

namespace accelpos::server {

class Metrics {
 public:
  // Upper bounds (seconds) of the checkpoint commit latency histogram: a synchronous=FULL
  // commit takes from ~100 µs (tmpfs) to tens of ms (a disk's fsync).
  static constexpr std::array<double, 12> kCheckpointBucketsS = {
      0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5};

  void SetSessionsOpen(std::int64_t n) { sessions_open_.store(n, std::memory_order_relaxed); }
  void AddSamples(std::uint64_t n) { samples_.fetch_add(n, std::memory_order_relaxed); }
  void BatchRejected(StatusCode code);
  void CheckpointCommitted(std::chrono::steady_clock::duration latency);
  void DatabaseError() { database_errors_.fetch_add(1, std::memory_order_relaxed); }

  std::int64_t sessions_open() const { return sessions_open_.load(std::memory_order_relaxed); }
  std::uint64_t samples() const { return samples_.load(std::memory_order_relaxed); }
  std::uint64_t batches_rejected(StatusCode code) const;
  std::uint64_t database_errors() const { return database_errors_.load(); }

  // Prometheus text format; counters carry the `_total` suffix.
  std::string Render() const;

 private:
  static constexpr int kCodes = static_cast<int>(StatusCode::kUnauthenticated) + 1;
  std::atomic<std::int64_t> sessions_open_{0};
  std::atomic<std::uint64_t> samples_{0};
  std::array<std::atomic<std::uint64_t>, kCodes> rejected_{};
  std::atomic<std::uint64_t> database_errors_{0};
  // Non-cumulative bucket counts (the last one is +Inf); Render() accumulates them.
  std::array<std::atomic<std::uint64_t>, kCheckpointBucketsS.size() + 1> checkpoint_buckets_{};
  std::atomic<std::uint64_t> checkpoint_sum_ns_{0};
};

}  // namespace accelpos::server
