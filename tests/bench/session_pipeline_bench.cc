// Samples/s of the whole session pipeline (core/session): raw volts → conversion → smoothers →
// alignment → engines → events, as a server session runs it. The positioning issue's target:
// the seed's configuration at ≥ 1 M samples/s on one core. Input: 60 s of the simulated
// `thesis` recording (every sensor imperfection), pushed in batches of 50 like a gateway's;
// each iteration is a fresh session over the whole recording. Also reports the checkpoint
// size at the end (bytes) — the issue's ≤ 64 KB typical — and the heap the session holds
// (glibc's mallinfo2 in-use bytes less those before Create(); the issue's ≤ 256 KB resident):
// just after Create() (its preallocated rings and initial static buffers) and at the end.
// The label names the build type and the kernels' clones in use (core/common/simd.h;
// ACCELPOS_SIMD=baseline for the baseline ones on any CPU).
#include <benchmark/benchmark.h>
#include <malloc.h>

#include <string>
#include <vector>

#include "core/common/simd.h"
#include "core/session/session_pipeline.h"
#include "core/sim/simulator.h"

namespace accelpos::session {
namespace {

using positioning::EngineKind;

const sim::SimulationOutput& Thesis() {
  static const sim::SimulationOutput out = [] {
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.seed = 1;
    o.duration_s = 60.0;
    auto s = sim::Simulate(o);
    return s.ok() ? std::move(s).value() : sim::SimulationOutput{};
  }();
  return out;
}

void RunPipeline(benchmark::State& state, std::vector<EngineKind> engines, bool slip_test = true) {
  const auto& sim = Thesis();
  const auto& samples = sim.recording.samples;
  if (samples.empty()) {
    state.SkipWithError("simulation failed");
    return;
  }
  SessionOptions options;
  options.engines = std::move(engines);
  options.engine.convergence.jump_test = slip_test;
  size_t checkpoint_bytes = 0;
  double heap_after_create = 0.0, heap_at_end = 0.0;
  auto heap_in_use = [] { return static_cast<double>(mallinfo2().uordblks); };
  for (auto _ : state) {
    state.PauseTiming();
    const double heap_before = heap_in_use();
    state.ResumeTiming();
    auto p = SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                     sim.recording.header.channels, 1000.0, options);
    state.PauseTiming();
    heap_after_create = heap_in_use() - heap_before;
    state.ResumeTiming();
    if (!p.ok()) {
      state.SkipWithError(p.status().message().c_str());
      return;
    }
    for (size_t i = 0; i < samples.size(); i += 50) {
      const size_t n = std::min<size_t>(50, samples.size() - i);
      if (!(*p)->Push(samples.data() + i, n, nullptr).ok()) {
        state.SkipWithError("push failed");
        return;
      }
    }
    state.PauseTiming();
    heap_at_end = heap_in_use() - heap_before;
    checkpoint_bytes = (*p)->Checkpoint().size();
    state.ResumeTiming();
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(samples.size()));
  state.counters["checkpoint_bytes"] = static_cast<double>(checkpoint_bytes);
  state.counters["heap_after_create_bytes"] = heap_after_create;
  state.counters["heap_at_end_bytes"] = heap_at_end;
  state.SetLabel(std::string(ACCELPOS_BUILD_TYPE) + ", SIMD " + SimdLevelName(SelectedSimdLevel()));
}

void BM_SessionRls(benchmark::State& s) { RunPipeline(s, {EngineKind::kRls}); }
void BM_SessionDefault(benchmark::State& s) {
  RunPipeline(s, {EngineKind::kRls, EngineKind::kEkfAugmented});
}
// The seed's configuration: analytic + seed EKF + augmented EKF (the speed target).
void BM_SessionSeedConfiguration(benchmark::State& s) {
  RunPipeline(s, {EngineKind::kAnalytic, EngineKind::kEkf, EngineKind::kEkfAugmented});
}
// The same two without the slip test (convergence.h, ConvergenceOptions::jump_test, on by
// default): what its score (a few flops a sample per EKF, from the sequential update) and the
// monitor's block sums cost, as the ratio to the two above in one run.
void BM_SessionDefaultNoSlipTest(benchmark::State& s) {
  RunPipeline(s, {EngineKind::kRls, EngineKind::kEkfAugmented}, false);
}
void BM_SessionSeedConfigurationNoSlipTest(benchmark::State& s) {
  RunPipeline(s, {EngineKind::kAnalytic, EngineKind::kEkf, EngineKind::kEkfAugmented}, false);
}
// What a server's checkpoint costs the session's worker (every 5 s of data, service.md):
// Checkpoint() at the end of the recording, serialisation and compression (the store's write is
// on its own thread and not timed here).
void CheckpointCost(benchmark::State& state, std::vector<EngineKind> engines) {
  const auto& sim = Thesis();
  const auto& samples = sim.recording.samples;
  SessionOptions options;
  options.engines = std::move(engines);
  auto p = SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                   sim.recording.header.channels, 1000.0, options);
  if (samples.empty() || !p.ok() || !(*p)->Push(samples.data(), samples.size(), nullptr).ok()) {
    state.SkipWithError("pipeline failed");
    return;
  }
  size_t bytes = 0;
  for (auto _ : state) {
    const std::string c = (*p)->Checkpoint();
    bytes = c.size();
    benchmark::DoNotOptimize(c.data());
  }
  state.counters["checkpoint_bytes"] = static_cast<double>(bytes);
  state.SetLabel(ACCELPOS_BUILD_TYPE);
}
void BM_CheckpointRls(benchmark::State& s) { CheckpointCost(s, {EngineKind::kRls}); }
void BM_CheckpointDefault(benchmark::State& s) {
  CheckpointCost(s, {EngineKind::kRls, EngineKind::kEkfAugmented});
}
BENCHMARK(BM_CheckpointRls)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_CheckpointDefault)->Unit(benchmark::kMicrosecond);

BENCHMARK(BM_SessionRls)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SessionDefault)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SessionSeedConfiguration)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SessionDefaultNoSlipTest)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SessionSeedConfigurationNoSlipTest)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::session
