// Samples/s of each streaming positioning engine's Push() (the pipeline target is ≥ 1 M
// samples/s per core, so each engine must stay well under 1 µs/sample). Inputs: 20 s of the
// ideal thesis kinematics with white noise added, replayed cyclically (the engines' cost does
// not depend on the values, except the analytic engine's pair rule, which the noise keeps
// realistic).
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/positioning/analytic_engine.h"
#include "core/positioning/ekf_augmented.h"
#include "core/positioning/ekf_seed.h"
#include "core/sim/simulator.h"

namespace accelpos::positioning {
namespace {

const std::vector<EngineSample>& Inputs() {
  static const std::vector<EngineSample> samples = [] {
    std::vector<EngineSample> out;
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.ideal = true;
    o.units = RawUnits::kSi;
    o.duration_s = 20.0;
    auto s = sim::Simulator::Create(o);
    if (!s.ok()) return out;
    std::mt19937_64 rng(1);
    std::normal_distribution<double> n(0.0, 0.02);  // benchmark only: portability irrelevant
    Sample raw;
    while (s->Next(&raw)) {
      const auto m = s->TrueMotion(raw.t_s);
      EngineSample e;
      e.t_s = raw.t_s;
      e.omega_rad_s = m.omega_rad_s;
      e.alpha_rad_s2 = m.alpha_rad_s2;
      e.omega_gyro_rad_s = m.omega_rad_s + 0.4 * n(rng);
      e.psi_rad = m.psi_rad;
      e.f1_in_a1 = s->TrueSpecificForceInA1(0, m) + Vec2(n(rng), n(rng));
      e.f2_in_a1 = s->TrueSpecificForceInA1(1, m) + Vec2(n(rng), n(rng));
      out.push_back(e);
    }
    return out;
  }();
  return samples;
}

Mat5 R() {
  Mat5 r = Mat5::Zero();
  r.diagonal() << 8e-4, 8e-4, 2e-4, 2e-4, 6.4e-5;
  return r;
}

template <typename Engine, typename Options>
void RunEngine(benchmark::State& state, Engine engine) {
  const auto& in = Inputs();
  size_t i = 0;
  double t_offset = 0.0;
  const double span = in.back().t_s - in.front().t_s + 1e-3;
  for (auto _ : state) {
    EngineSample s = in[i];
    s.t_s += t_offset;  // keep time increasing across replays
    engine.Push(s);
    if (++i == in.size()) {
      i = 0;
      t_offset += span;
    }
  }
  benchmark::DoNotOptimize(engine.Estimate());
  state.SetItemsProcessed(state.iterations());
}

// Args: prefilter_samples (1: off, the default 101: what the prefilter costs per sample), and
// 1 for differenced moments (the default, analytic_engine.h), 0 for plain pairs.
void BM_AnalyticPush(benchmark::State& state) {
  AnalyticEngineOptions o;
  o.prefilter_samples = static_cast<int>(state.range(0));
  o.difference_moments = state.range(1) != 0;
  RunEngine<AnalyticEngine, AnalyticEngineOptions>(state, *AnalyticEngine::Create(o));
}
void BM_EkfSeedPush(benchmark::State& state) {
  EkfSeedOptions o;
  o.r = R();
  RunEngine<EkfSeed, EkfSeedOptions>(state, *EkfSeed::Create(o));
}
void BM_EkfAugmentedPush(benchmark::State& state) {
  EkfAugmentedOptions o;
  o.r = R();
  RunEngine<EkfAugmented, EkfAugmentedOptions>(state, *EkfAugmented::Create(o));
}
// Estimate() of the analytic engine (KDE over a full 4096-pair reservoir), per call.
void BM_AnalyticEstimate(benchmark::State& state) {
  auto engine = *AnalyticEngine::Create();
  for (const EngineSample& s : Inputs()) engine.Push(s);
  for (auto _ : state) benchmark::DoNotOptimize(engine.Estimate());
}

BENCHMARK(BM_AnalyticPush)
    ->Args({1, 0})
    ->Args({AnalyticEngineOptions{}.prefilter_samples, 0})
    ->Args({AnalyticEngineOptions{}.prefilter_samples, 1});
BENCHMARK(BM_EkfSeedPush);
BENCHMARK(BM_EkfAugmentedPush);
BENCHMARK(BM_AnalyticEstimate);

}  // namespace
}  // namespace accelpos::positioning
