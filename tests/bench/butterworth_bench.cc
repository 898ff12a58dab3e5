// Streaming Butterworth (sosfilt, DF-II transposed), order 4 band-stop 2–3 Hz at 1 kHz: the
// LF-branch notch of the complementary filter (positioning-math.md §8).
//   build-signal-release/tests/bench/accelpos_butterworth_bench

#include <benchmark/benchmark.h>

#include <random>

#include <Eigen/Core>

#include "core/signal/butterworth.h"

namespace accelpos::signal {
namespace {

const int kRegisterContext = [] {
  benchmark::AddCustomContext("accelpos_build_type", ACCELPOS_BUILD_TYPE);
  return 0;
}();

constexpr int kSamples = 1 << 20;

void BM_StreamingBandStopOrder4(benchmark::State& state) {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd x(kSamples);
  for (auto& v : x) v = normal(rng);
  ButterworthOptions o;
  o.band = FilterBand::kBandStop;
  o.order = 4;
  o.cutoff_hz = 2.0;
  o.cutoff_high_hz = 3.0;
  o.sample_rate_hz = 1000.0;
  auto d = DesignButterworth(o);
  if (!d.ok()) state.SkipWithError(d.status().ToString().c_str());
  auto f = SosFilter::Create(d->sections);
  double acc = 0.0;
  for (auto _ : state) {
    f->Reset();
    for (Eigen::Index i = 0; i < x.size(); ++i) acc += f->Process(x(i));
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * kSamples);
}
BENCHMARK(BM_StreamingBandStopOrder4)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::signal
