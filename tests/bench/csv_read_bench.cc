// Streaming recording CSV reader throughput (target: >= 3 million rows/s on one core for the
// 7-column file of formats.md). The file (~3 M rows at 1 kHz, DAQ-like digits) is generated
// once per run in the temp dir, or kept at $ACCELPOS_CSV_BENCH_FILE when that is set (so that
// scripts/bench/csv_read_compare.sh can time NumPy on the same bytes).
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <numbers>
#include <random>
#include <string>

#include <unistd.h>

#include <fmt/format.h>

#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

constexpr int kRows = 3'000'000;
constexpr double kRateHz = 1000.0;

[[maybe_unused]] const bool kContextAdded = [] {
  benchmark::AddCustomContext("build_type", ACCELPOS_BUILD_TYPE);
  return true;
}();

// Header first and no comment lines, so that numpy.loadtxt(skiprows=1) reads the same file.
void Generate(const std::string& path) {
  std::mt19937_64 rng(20261213);
  std::normal_distribution<double> noise_v(0.0, 2e-4);
  std::uniform_real_distribution<double> jitter_s(-2e-6, 2e-6);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return;
  std::string buf = "t,a1x,a1y,a2x,a2y,gyro,encoder\n";
  for (int i = 0; i < kRows; ++i) {
    const double t = i / kRateHz + jitter_s(rng);
    const double psi = 0.8 * std::sin(2 * std::numbers::pi * 0.6 * t);
    const double omega =
        0.8 * 2 * std::numbers::pi * 0.6 * std::cos(2 * std::numbers::pi * 0.6 * t);
    fmt::format_to(std::back_inserter(buf), "{:.6f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.4f}\n", t,
                   1.3582 - 0.143 * std::sin(psi) + noise_v(rng),
                   1.3477 - 0.145 * std::cos(psi) + noise_v(rng),
                   1.3594 - 0.145 * std::sin(psi) + noise_v(rng),
                   1.3550 - 0.144 * std::cos(psi) + noise_v(rng),
                   2.40733 + 1.4324 * omega + noise_v(rng), psi);
    if (buf.size() > (1 << 20)) {
      std::fwrite(buf.data(), 1, buf.size(), f);
      buf.clear();
    }
  }
  std::fwrite(buf.data(), 1, buf.size(), f);
  std::fclose(f);
}

const std::string& BenchFile() {
  static const std::string path = [] {
    const char* env = std::getenv("ACCELPOS_CSV_BENCH_FILE");
    std::string p = env != nullptr && *env != '\0'
                        ? std::string(env)
                        : (std::filesystem::temp_directory_path() /
                           fmt::format("accelpos_csv_read_bench_{}.csv", ::getpid()))
                              .string();
    if (env == nullptr || !std::filesystem::exists(p)) Generate(p);
    if (env == nullptr) {
      static std::string temp_file = p;  // removed at exit: ~180 MB
      std::atexit([] { std::remove(temp_file.c_str()); });
    }
    return p;
  }();
  return path;
}

void BM_StreamingReaderFromFile(benchmark::State& state) {
  const std::string& path = BenchFile();
  std::int64_t rows = 0;
  for (auto _ : state) {
    Result<RecordingCsvReader> reader = RecordingCsvReader::Open(path);
    if (!reader.ok()) {
      state.SkipWithError(reader.status().ToString().c_str());
      return;
    }
    Sample s;
    double checksum = 0.0;
    for (;;) {
      Result<bool> more = reader->Next(&s);
      if (!more.ok()) {
        state.SkipWithError(more.status().ToString().c_str());
        return;
      }
      if (!*more) break;
      checksum += s.gyro;
      ++rows;
    }
    benchmark::DoNotOptimize(checksum);
  }
  state.SetItemsProcessed(rows);
  state.SetBytesProcessed(static_cast<std::int64_t>(std::filesystem::file_size(path)) *
                          state.iterations());
  state.counters["rows_per_file"] = static_cast<double>(rows) / state.iterations();
}
BENCHMARK(BM_StreamingReaderFromFile)->Unit(benchmark::kMillisecond)->MinTime(3.0);

}  // namespace
}  // namespace accelpos
