#include "server/metrics.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace accelpos::server {
namespace {

constexpr int kCountBits = 40;
constexpr std::uint64_t kCountMask = (std::uint64_t{1} << kCountBits) - 1;
constexpr std::uint64_t kSecondMask = (std::uint64_t{1} << 24) - 1;

std::uint64_t WallSecond() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::seconds>(
                                        std::chrono::steady_clock::now().time_since_epoch())
                                        .count()) &
         kSecondMask;
}

void RaiseTo(std::atomic<std::uint64_t>& a, std::uint64_t v) {
  std::uint64_t cur = a.load(std::memory_order_relaxed);
  while (cur < v && !a.compare_exchange_weak(cur, v, std::memory_order_relaxed)) {
  }
}

}  // namespace

void Metrics::AddSamples(std::uint64_t n) {
  samples_.fetch_add(n, std::memory_order_relaxed);
  const std::uint64_t sec = WallSecond();
  auto& slot = per_second_[sec & 1];
  std::uint64_t cur = slot.load(std::memory_order_relaxed);
  for (;;) {
    const std::uint64_t next = (cur >> kCountBits) == sec
                                   ? cur + std::min(n, kCountMask - (cur & kCountMask))
                                   : (sec << kCountBits) | std::min(n, kCountMask);
    if (slot.compare_exchange_weak(cur, next, std::memory_order_relaxed)) return;
  }
}

std::uint64_t Metrics::samples_last_second() const {
  const std::uint64_t prev = (WallSecond() + kSecondMask) & kSecondMask;
  const std::uint64_t v = per_second_[prev & 1].load(std::memory_order_relaxed);
  return (v >> kCountBits) == prev ? (v & kCountMask) : 0;
}

void Metrics::EstimateWritten(double latency_s) {
  size_t b = 0;
  while (b < kLatencyBucketsS.size() && latency_s > kLatencyBucketsS[b]) ++b;
  latency_buckets_[b].fetch_add(1, std::memory_order_relaxed);
  const auto ns = static_cast<std::int64_t>(std::llround(latency_s * 1e9));
  latency_sum_ns_.fetch_add(ns, std::memory_order_relaxed);
  std::int64_t cur = latency_max_ns_.load(std::memory_order_relaxed);
  while (cur < ns && !latency_max_ns_.compare_exchange_weak(cur, ns, std::memory_order_relaxed)) {
  }
}

std::uint64_t Metrics::estimates_written() const {
  std::uint64_t n = 0;
  for (const auto& b : latency_buckets_) n += b.load(std::memory_order_relaxed);
  return n;
}

double Metrics::estimate_latency_max_s() const {
  const std::int64_t ns = latency_max_ns_.load(std::memory_order_relaxed);
  return ns == std::numeric_limits<std::int64_t>::min() ? std::nan("")
                                                        : static_cast<double>(ns) * 1e-9;
}

double Metrics::EstimateLatencyQuantile(double q) const {
  std::array<std::uint64_t, kLatencyBucketsS.size() + 1> counts{};
  std::uint64_t total = 0;
  for (size_t b = 0; b < counts.size(); ++b) {
    counts[b] = latency_buckets_[b].load(std::memory_order_relaxed);
    total += counts[b];
  }
  if (total == 0) return std::nan("");
  const double rank = std::clamp(q, 0.0, 1.0) * static_cast<double>(total);
  double below = 0.0;
  for (size_t b = 0; b < counts.size(); ++b) {
    const double in_bucket = static_cast<double>(counts[b]);
    if (in_bucket > 0.0 && below + in_bucket >= rank) {
      // Linear within the bucket (Prometheus' histogram_quantile); the +Inf bucket and the
      // first one are capped by the observed maximum and zero.
      const double lo = b == 0 ? 0.0 : kLatencyBucketsS[b - 1];
      const double hi =
          b < kLatencyBucketsS.size() ? kLatencyBucketsS[b] : estimate_latency_max_s();
      return std::min(lo + (hi - lo) * (rank - below) / in_bucket, estimate_latency_max_s());
    }
    below += in_bucket;
  }
  return estimate_latency_max_s();
}

void Metrics::StreamQueued(std::uint64_t batches) { RaiseTo(queue_high_, batches); }
void Metrics::StreamOutbox(std::uint64_t messages) { RaiseTo(outbox_high_, messages); }

void Metrics::UploadStored(std::uint64_t bytes, std::uint64_t samples) {
  uploads_.fetch_add(1, std::memory_order_relaxed);
  upload_bytes_.fetch_add(bytes, std::memory_order_relaxed);
  upload_samples_.fetch_add(samples, std::memory_order_relaxed);
}

void Metrics::BatchRejected(StatusCode code) {
  const int i = static_cast<int>(code);
  if (i < 0 || i >= kCodes) return;
  rejected_[static_cast<size_t>(i)].fetch_add(1, std::memory_order_relaxed);
}

std::uint64_t Metrics::batches_rejected(StatusCode code) const {
  const int i = static_cast<int>(code);
  if (i < 0 || i >= kCodes) return 0;
  return rejected_[static_cast<size_t>(i)].load(std::memory_order_relaxed);
}

void Metrics::CheckpointCommitted(std::chrono::steady_clock::duration latency) {
  const double s = std::chrono::duration<double>(latency).count();
  size_t b = 0;
  while (b < kCheckpointBucketsS.size() && s > kCheckpointBucketsS[b]) ++b;
  checkpoint_buckets_[b].fetch_add(1, std::memory_order_relaxed);
  checkpoint_sum_ns_.fetch_add(
      static_cast<std::uint64_t>(
          std::chrono::duration_cast<std::chrono::nanoseconds>(latency).count()),
      std::memory_order_relaxed);
}

std::string Metrics::Render() const {
  std::string out;
  auto line = [&out](const std::string& s) {
    out += s;
    out += '\n';
  };
  line("# HELP accelpos_sessions_open Live positioning sessions held by the server.");
  line("# TYPE accelpos_sessions_open gauge");
  line(fmt::format("accelpos_sessions_open {}", sessions_open()));
  line("# HELP accelpos_samples_processed_total Samples pushed through session pipelines.");
  line("# TYPE accelpos_samples_processed_total counter");
  line(fmt::format("accelpos_samples_processed_total {}", samples()));
  line("# HELP accelpos_samples_per_second Samples processed in the last whole second.");
  line("# TYPE accelpos_samples_per_second gauge");
  line(fmt::format("accelpos_samples_per_second {}", samples_last_second()));
  line("# HELP accelpos_batches_rejected_total Sample batches rejected, by status code.");
  line("# TYPE accelpos_batches_rejected_total counter");
  for (int i = 1; i < kCodes; ++i) {
    const auto n = rejected_[static_cast<size_t>(i)].load(std::memory_order_relaxed);
    if (n == 0) continue;  // only the reasons that occurred (Prometheus convention)
    line(fmt::format("accelpos_batches_rejected_total{{reason=\"{}\"}} {}",
                     StatusCodeName(static_cast<StatusCode>(i)), n));
  }
  line(
      "# HELP accelpos_checkpoint_commit_seconds Time from a checkpoint's hand-off to the "
      "store to its commit.");
  line("# TYPE accelpos_checkpoint_commit_seconds histogram");
  std::uint64_t cumulative = 0;
  for (size_t b = 0; b < kCheckpointBucketsS.size(); ++b) {
    cumulative += checkpoint_buckets_[b].load(std::memory_order_relaxed);
    line(fmt::format("accelpos_checkpoint_commit_seconds_bucket{{le=\"{}\"}} {}",
                     kCheckpointBucketsS[b], cumulative));
  }
  cumulative += checkpoint_buckets_.back().load(std::memory_order_relaxed);
  line(fmt::format("accelpos_checkpoint_commit_seconds_bucket{{le=\"+Inf\"}} {}", cumulative));
  line(fmt::format("accelpos_checkpoint_commit_seconds_sum {}",
                   static_cast<double>(checkpoint_sum_ns_.load(std::memory_order_relaxed)) * 1e-9));
  line(fmt::format("accelpos_checkpoint_commit_seconds_count {}", cumulative));
  line(
      "# HELP accelpos_estimate_latency_seconds Receipt of the batch holding an estimate's "
      "sample to the estimate's write to the stream, minus half the Savitzky-Golay window.");
  line("# TYPE accelpos_estimate_latency_seconds histogram");
  cumulative = 0;
  for (size_t b = 0; b < kLatencyBucketsS.size(); ++b) {
    cumulative += latency_buckets_[b].load(std::memory_order_relaxed);
    line(fmt::format("accelpos_estimate_latency_seconds_bucket{{le=\"{}\"}} {}",
                     kLatencyBucketsS[b], cumulative));
  }
  cumulative += latency_buckets_.back().load(std::memory_order_relaxed);
  line(fmt::format("accelpos_estimate_latency_seconds_bucket{{le=\"+Inf\"}} {}", cumulative));
  line(fmt::format("accelpos_estimate_latency_seconds_sum {}",
                   static_cast<double>(latency_sum_ns_.load(std::memory_order_relaxed)) * 1e-9));
  line(fmt::format("accelpos_estimate_latency_seconds_count {}", cumulative));
  line(
      "# HELP accelpos_stream_queue_high_water_batches Most batches a stream had queued for "
      "its worker (bounded by the per-stream queue).");
  line("# TYPE accelpos_stream_queue_high_water_batches gauge");
  line(fmt::format("accelpos_stream_queue_high_water_batches {}", stream_queue_high_water()));
  line(
      "# HELP accelpos_stream_outbox_high_water_messages Most messages a stream had waiting "
      "to be written (estimates and acks coalesce behind a slow reader).");
  line("# TYPE accelpos_stream_outbox_high_water_messages gauge");
  line(fmt::format("accelpos_stream_outbox_high_water_messages {}", stream_outbox_high_water()));
  line("# HELP accelpos_uploads_total Uploads processed and stored.");
  line("# TYPE accelpos_uploads_total counter");
  line(fmt::format("accelpos_uploads_total {}", uploads()));
  line("# HELP accelpos_upload_bytes_total Recording bytes of the stored uploads.");
  line("# TYPE accelpos_upload_bytes_total counter");
  line(fmt::format("accelpos_upload_bytes_total {}", upload_bytes_.load()));
  line("# HELP accelpos_upload_samples_total Samples of the stored uploads.");
  line("# TYPE accelpos_upload_samples_total counter");
  line(fmt::format("accelpos_upload_samples_total {}", upload_samples_.load()));
  line("# HELP accelpos_upload_failures_total Uploads refused or failed (nothing stored).");
  line("# TYPE accelpos_upload_failures_total counter");
  line(fmt::format("accelpos_upload_failures_total {}", upload_failures()));
  line("# HELP accelpos_database_errors_total Failed database operations.");
  line("# TYPE accelpos_database_errors_total counter");
  line(fmt::format("accelpos_database_errors_total {}", database_errors()));
  return out;
}

}  // namespace accelpos::server
