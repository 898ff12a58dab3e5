// Streaming Savitzky–Golay, window 301, order 4 (positioning-math.md §8): smoothed value AND
// first derivative per sample. Target >= 10 M samples/s on one core in the portable Release
// build; compare with scripts/bench/savgol_compare.py (SciPy savgol_filter, same length).
//
//   cmake -S . -B build-signal-release -G Ninja -DCMAKE_BUILD_TYPE=Release
//         -DACCELPOS_BUILD_SERVICE=OFF   (one line)
//   cmake --build build-signal-release --target accelpos_savgol_bench
//   build-signal-release/tests/bench/accelpos_savgol_bench

#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include <Eigen/Core>

#include "core/signal/savitzky_golay.h"

namespace accelpos::signal {
namespace {

const int kRegisterContext = [] {
  benchmark::AddCustomContext("accelpos_build_type", ACCELPOS_BUILD_TYPE);
  return 0;
}();

constexpr int kSamples = 1 << 20;  // ~17 min at 1 kHz

Eigen::VectorXd Input() {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd x(kSamples);
  for (auto& v : x) v = normal(rng);
  return x;
}

SavitzkyGolayOptions Options() {
  SavitzkyGolayOptions o;
  o.window_length = 301;
  o.polynomial_order = 4;
  o.delta_s = 1e-3;
  return o;
}

// The production path: one Push() per sample, both outputs from one fused loop over the
// window folded about its centre.
void BM_StreamingSavgolSmoothAndDerivative(benchmark::State& state) {
  const Eigen::VectorXd x = Input();
  auto f = StreamingSavitzkyGolay::Create(Options());
  if (!f.ok()) state.SkipWithError(f.status().ToString().c_str());
  double acc = 0.0;
  for (auto _ : state) {
    f->Reset();
    SavitzkyGolayEstimate e;
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      if (f->Push(x(i), &e)) acc += e.value + e.first_derivative;
    }
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * kSamples);
}
BENCHMARK(BM_StreamingSavgolSmoothAndDerivative)->Unit(benchmark::kMillisecond);

// Alternative kernel, for the record: two separate Eigen Map dot products per sample on the
// same doubled ring buffer layout.
void BM_EigenTwoDotsOnContiguousWindow(benchmark::State& state) {
  const Eigen::VectorXd x = Input();
  auto c0 = SavitzkyGolayCoefficients(Options(), 0);
  auto c1 = SavitzkyGolayCoefficients(Options(), 1);
  const int w = 301;
  double acc = 0.0;
  for (auto _ : state) {
    for (Eigen::Index i = 0; i + w <= x.size(); ++i) {
      const Eigen::Map<const Eigen::VectorXd> win(x.data() + i, w);
      acc += win.dot(*c0) + win.dot(*c1);
    }
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * (kSamples - w + 1));
}
BENCHMARK(BM_EigenTwoDotsOnContiguousWindow)->Unit(benchmark::kMillisecond);

// Alternative kernel, for the record: the unfolded fused loop (301 taps, both outputs, x
// loaded once) on the same doubled ring buffer, i.e. what Push() did before folding.
void BM_UnfoldedFusedKernel(benchmark::State& state) {
  const Eigen::VectorXd x = Input();
  const Eigen::VectorXd c0 = *SavitzkyGolayCoefficients(Options(), 0);
  const Eigen::VectorXd c1 = *SavitzkyGolayCoefficients(Options(), 1);
  const int w = 301;
  std::vector<double> ring(2 * w, 0.0);
  double acc = 0.0;
  for (auto _ : state) {
    int write = 0;
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      ring[write] = ring[write + w] = x(i);
      if (++write == w) write = 0;
      if (i + 1 < w) continue;
      double v, d;
      internal::DualDot(ring.data() + write, c0.data(), c1.data(), w, &v, &d);
      acc += v + d;
    }
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * kSamples);
}
BENCHMARK(BM_UnfoldedFusedKernel)->Unit(benchmark::kMillisecond);

// Batch smoothing + derivative (two SavitzkyGolayFilter calls, interp edges), as SciPy does.
void BM_BatchSavgolSmoothAndDerivative(benchmark::State& state) {
  const Eigen::VectorXd x = Input();
  for (auto _ : state) {
    auto s = SavitzkyGolayFilter(x, Options(), 0);
    auto d = SavitzkyGolayFilter(x, Options(), 1);
    benchmark::DoNotOptimize(s->output.data());
    benchmark::DoNotOptimize(d->output.data());
  }
  state.SetItemsProcessed(state.iterations() * kSamples);
}
BENCHMARK(BM_BatchSavgolSmoothAndDerivative)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::signal
