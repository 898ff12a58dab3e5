// Throughput of the simulator's per-sample path (target: >= 5 million samples/s on one core
// for the thesis scenario; a sample = one row of all channels: t, a1, a2, gyro, encoder).
//   build-release/tests/bench/accelpos_sim_bench --benchmark_min_time=2
#include <benchmark/benchmark.h>

#include "core/sim/simulator.h"

namespace {

void RunScenario(benchmark::State& state, const char* name, bool ideal) {
  accelpos::sim::ScenarioOptions o;
  o.name = name;
  o.seed = 1;
  o.ideal = ideal;
  auto sim = accelpos::sim::Simulator::Create(o).value();
  accelpos::Sample s;
  for (auto _ : state) {
    if (!sim.Next(&s)) {
      sim.Restart();
      sim.Next(&s);
    }
    benchmark::DoNotOptimize(s);
  }
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(ACCELPOS_BUILD_TYPE);
}

void BM_SimThesis(benchmark::State& state) { RunScenario(state, "thesis", false); }
void BM_SimThesisIdeal(benchmark::State& state) { RunScenario(state, "thesis", true); }
void BM_SimRandom(benchmark::State& state) { RunScenario(state, "random", false); }

}  // namespace

BENCHMARK(BM_SimThesis);
BENCHMARK(BM_SimThesisIdeal);
BENCHMARK(BM_SimRandom);
