// Allan deviation speed (positioning-math.md §8; targets from the noise task):
//  * octave overlapping ADEV, one hour at 500 Hz (1.8 M samples): < 0.05 s;
//  * ~100 log-spaced τ (16 per decade) on 5.76 M samples (3.2 h at 500 Hz): < 0.5 s,
//    memory < 200 MB (max RSS reported as a counter, getrusage).
// Compare with scripts/bench/noise_compare.py (NumPy cumulative-sum ADEV, same sizes).
//
//   cmake -S . -B build-noise-release -G Ninja -DCMAKE_BUILD_TYPE=Release
//         -DACCELPOS_BUILD_SERVICE=OFF   (one line)
//   cmake --build build-noise-release --target accelpos_allan_bench
//   build-noise-release/tests/bench/accelpos_allan_bench

#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <random>
#include <vector>

#include "core/noise/allan.h"

namespace accelpos::noise {
namespace {

const int kRegisterContext = [] {
  benchmark::AddCustomContext("accelpos_build_type", ACCELPOS_BUILD_TYPE);
  return 0;
}();

std::vector<double> GyroRate(size_t n) {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> normal(0.0, 1e-3);
  std::vector<double> x(n);
  double walk = 0.0;
  for (auto& v : x) {
    walk += 1e-6 * normal(rng);
    v = 0.01 + normal(rng) + walk;
  }
  return x;
}

double MaxRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

void BM_OctaveOverlappingAdev_1h500Hz(benchmark::State& state) {
  const auto x = GyroRate(1'800'000);
  AllanOptions o;
  o.tau0_s = 0.002;
  size_t points = 0;
  for (auto _ : state) {
    auto r = ComputeAllan(x, o);
    points = r.ok() ? r->points.size() : 0;
    benchmark::DoNotOptimize(r);
  }
  state.counters["tau_points"] = static_cast<double>(points);
  state.counters["max_rss_MB"] = MaxRssMb();
}
BENCHMARK(BM_OctaveOverlappingAdev_1h500Hz)->Unit(benchmark::kMillisecond);

void BM_LogSpacedOverlappingAdev_5p76M(benchmark::State& state) {
  const auto x = GyroRate(5'760'000);
  AllanOptions o;
  o.tau0_s = 0.002;
  o.grid = TauGrid::kLogSpaced;
  o.points_per_decade = 16;  // 6.46 decades up to N/2 → ~100 unique cluster sizes
  size_t points = 0;
  for (auto _ : state) {
    auto r = ComputeAllan(x, o);
    points = r.ok() ? r->points.size() : 0;
    benchmark::DoNotOptimize(r);
  }
  state.counters["tau_points"] = static_cast<double>(points);
  state.counters["max_rss_MB"] = MaxRssMb();
}
BENCHMARK(BM_LogSpacedOverlappingAdev_5p76M)->Unit(benchmark::kMillisecond);

// The same cluster sizes one τ at a time (OverlappingAvar per m, one full pass over theta
// each: the implementation before OverlappingAvarMany), for a before/after in one run.
void BM_LogSpacedOverlappingAdev_5p76M_OnePassPerTau(benchmark::State& state) {
  const auto x = GyroRate(5'760'000);
  size_t points = 0;
  for (auto _ : state) {
    auto c = BuildCumulativeRate(x);
    const auto ms = LogSpacedClusterSizes(c->n() / 2, 16);
    std::vector<double> avar(ms.size());
    for (size_t i = 0; i < ms.size(); ++i) avar[i] = OverlappingAvar(*c, ms[i]);
    points = avar.size();
    benchmark::DoNotOptimize(avar.data());
  }
  state.counters["tau_points"] = static_cast<double>(points);
}
BENCHMARK(BM_LogSpacedOverlappingAdev_5p76M_OnePassPerTau)->Unit(benchmark::kMillisecond);

// The cumulative sum alone (the part both variants share).
void BM_CumulativeRate_5p76M(benchmark::State& state) {
  const auto x = GyroRate(5'760'000);
  for (auto _ : state) {
    auto c = BuildCumulativeRate(x);
    benchmark::DoNotOptimize(c);
  }
}
BENCHMARK(BM_CumulativeRate_5p76M)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::noise
