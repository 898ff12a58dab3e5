// The whole streaming complementary filter (SG 301/4 + band-stop + ARMA(3,2) Kalman),
// samples per second on one core. Target ≥ 5 M samples/s, no allocation per sample.
#include <vector>

#include <benchmark/benchmark.h>

#include "core/filter/complementary_filter.h"
#include "core/sim/rng.h"

namespace {

void BM_StreamingComplementaryFilter(benchmark::State& state) {
  accelpos::filter::ComplementaryFilterOptions o;
  o.sample_rate_hz = 1000.0;
  accelpos::ArmaModel arma;
  arma.p = 3;
  arma.q = 2;
  arma.ar = {0.4, -0.2, 0.1};
  arma.ma = {0.3, 0.1};
  arma.sigma2 = 6e-5;
  o.arma = arma;
  auto f = accelpos::filter::StreamingComplementaryFilter::Create(o);
  if (!f.ok()) {
    state.SkipWithError(f.status().message().c_str());
    return;
  }
  accelpos::sim::SimRng rng(1);
  std::vector<double> x(1 << 16);
  for (double& v : x) v = 0.008 * rng.Gaussian();
  accelpos::filter::ComplementaryFilterSample out;
  double sink = 0.0;
  std::size_t i = 0;
  for (auto _ : state) {
    if (f->Push(x[i], &out)) sink += out.omega_rad_s;
    i = (i + 1) & (x.size() - 1);
  }
  benchmark::DoNotOptimize(sink);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_StreamingComplementaryFilter);

}  // namespace
