// ARMA(3,2) exact-likelihood fit on 360 000 samples (6 min at 1 kHz): target < 1 s
// (statsmodels ARIMA(3,0,2) ≈ 8.5 s; scripts/bench/noise_compare.py measures it here).
//
//   cmake --build build-noise-release --target accelpos_arma_bench
//   build-noise-release/tests/bench/accelpos_arma_bench

#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "core/noise/arma_fit.h"
#include "core/noise/arma_likelihood.h"

namespace accelpos::noise {
namespace {

const int kRegisterContext = [] {
  benchmark::AddCustomContext("accelpos_build_type", ACCELPOS_BUILD_TYPE);
  return 0;
}();

// ARMA(3,2) of the seed's kind: x = 0.5x₁ + 0.2x₂ − 0.1x₃ + e + 0.4e₁ + 0.1e₂.
std::vector<double> Series(size_t n) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal(0.0, 1e-3);
  std::vector<double> x(n + 1000, 0.0), e(n + 1000, 0.0);
  for (size_t t = 3; t < x.size(); ++t) {
    e[t] = normal(rng);
    x[t] =
        0.5 * x[t - 1] + 0.2 * x[t - 2] - 0.1 * x[t - 3] + e[t] + 0.4 * e[t - 1] + 0.1 * e[t - 2];
  }
  return {x.begin() + 1000, x.end()};
}

void BM_Arma32Fit_360k(benchmark::State& state) {
  const auto x = Series(360'000);
  ArmaFitOptions o;
  o.estimator = static_cast<ArmaEstimator>(state.range(0));
  int evals = 0, iters = 0;
  double llf = 0;
  for (auto _ : state) {
    auto f = FitArma(x, 3, 2, o);
    if (f.ok()) {
      evals = f->summary.objective_evaluations;
      iters = f->summary.iterations;
      llf = f->loglik;
    }
    benchmark::DoNotOptimize(f);
  }
  state.SetLabel(state.range(0) == 0 ? "exact_mle" : "css");
  state.counters["objective_evals"] = evals;
  state.counters["bfgs_iterations"] = iters;
  state.counters["loglik"] = llf;
}
BENCHMARK(BM_Arma32Fit_360k)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

void BM_Arma32ExactLikelihood_360k(benchmark::State& state) {
  const auto x = Series(360'000);
  ArmaModel m;
  m.p = 3;
  m.q = 2;
  m.ar = {0.5, 0.2, -0.1};
  m.ma = {0.4, 0.1};
  m.sigma2 = 1e-6;
  for (auto _ : state) benchmark::DoNotOptimize(ArmaConcentratedLogLikelihood(x, m));
}
BENCHMARK(BM_Arma32ExactLikelihood_360k)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::noise
