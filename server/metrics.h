#pragma once
// The server's Prometheus metrics (issue #7 "Operations"): a fixed registry of atomics, so a
// hot path only does a relaxed fetch_add (no lock, no allocation per sample or batch), and
// Render() writes the text exposition format (version 0.0.4) that `/metrics` serves.
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <limits>
#include <string>

#include "core/common/status.h"

namespace accelpos::server {

class Metrics {
 public:
  // Upper bounds (seconds) of the checkpoint commit latency histogram: a synchronous=FULL
  // commit takes from ~100 µs (tmpfs) to tens of ms (a disk's fsync).
  static constexpr std::array<double, 12> kCheckpointBucketsS = {
      0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5};

  // Upper bounds (seconds) of the estimate latency histogram (service.md "Measures": receipt
  // of the batch holding the estimate's sample to its write, minus the half SG window). Fine
  // around the 50 ms target so that p50/p99 can be read off it.
  static constexpr std::array<double, 20> kLatencyBucketsS = {
      0.00025, 0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.02,
      0.03,    0.04,   0.05,  0.075, 0.1,   0.15,  0.25,   0.5,  1.0,   2.5};

  void SetSessionsOpen(std::int64_t n) { sessions_open_.store(n, std::memory_order_relaxed); }
  // Also feeds the samples/s gauge (samples of the last whole second of wall time).
  void AddSamples(std::uint64_t n);
  // One estimate written to a gateway's stream; `latency_s` per service.md (may be negative
  // when the pipeline delay was covered by the batching: counted in the first bucket).
  void EstimateWritten(double latency_s);
  // The highest number of batches a stream had queued for its worker / messages in its outbox.
  void StreamQueued(std::uint64_t batches);
  void StreamOutbox(std::uint64_t messages);
  // PositioningService.Upload: a stored upload (its CSV bytes and samples), or one that failed.
  void UploadStored(std::uint64_t bytes, std::uint64_t samples);
  void UploadFailed() { upload_failures_.fetch_add(1, std::memory_order_relaxed); }
  void BatchRejected(StatusCode code);
  void CheckpointCommitted(std::chrono::steady_clock::duration latency);
  void DatabaseError() { database_errors_.fetch_add(1, std::memory_order_relaxed); }

  std::int64_t sessions_open() const { return sessions_open_.load(std::memory_order_relaxed); }
  std::uint64_t samples() const { return samples_.load(std::memory_order_relaxed); }
  std::uint64_t batches_rejected(StatusCode code) const;
  std::uint64_t database_errors() const { return database_errors_.load(); }
  std::uint64_t estimates_written() const;
  double estimate_latency_max_s() const;
  // The q-quantile (0..1) of the estimate latency, interpolated within its bucket (NaN: none).
  double EstimateLatencyQuantile(double q) const;
  std::uint64_t stream_queue_high_water() const { return queue_high_.load(); }
  std::uint64_t stream_outbox_high_water() const { return outbox_high_.load(); }
  std::uint64_t uploads() const { return uploads_.load(); }
  std::uint64_t upload_failures() const { return upload_failures_.load(); }
  // Samples processed in the last whole second (0 when that second saw none).
  std::uint64_t samples_last_second() const;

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
  std::array<std::atomic<std::uint64_t>, kLatencyBucketsS.size() + 1> latency_buckets_{};
  std::atomic<std::int64_t> latency_sum_ns_{0};
  std::atomic<std::int64_t> latency_max_ns_{std::numeric_limits<std::int64_t>::min()};
  std::atomic<std::uint64_t> queue_high_{0};
  std::atomic<std::uint64_t> outbox_high_{0};
  std::atomic<std::uint64_t> uploads_{0};
  std::atomic<std::uint64_t> upload_bytes_{0};
  std::atomic<std::uint64_t> upload_samples_{0};
  std::atomic<std::uint64_t> upload_failures_{0};
  // Two slots indexed by wall second parity; each packs (second mod 2^24) << 40 | count, so
  // that rolling over to a new second and adding is one compare-exchange (no lock).
  std::array<std::atomic<std::uint64_t>, 2> per_second_{};
};

}  // namespace accelpos::server
