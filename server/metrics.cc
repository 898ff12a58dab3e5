#include "server/metrics.h"

#include <fmt/format.h>

namespace accelpos::server {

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
  line("# HELP accelpos_database_errors_total Failed database operations.");
  line("# TYPE accelpos_database_errors_total counter");
  line(fmt::format("accelpos_database_errors_total {}", database_errors()));
  return out;
}

}  // namespace accelpos::server
