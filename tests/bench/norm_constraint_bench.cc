// Samples/s of the norm-constraint batch solve (core/positioning/norm_constraint.h) over a
// whole 90 s thesis recording at 1 kHz (datasheet noise, volts, the true calibration): raw →
// SI, the Savitzky–Golay smoothing of every channel, the two starts' Levenberg–Marquardt fits
// and the corrected Gauss–Newton polish per accelerometer. Items = recording samples.
#include <benchmark/benchmark.h>

#include "core/common/sensor_model.h"
#include "core/positioning/batch_channels.h"
#include "core/positioning/norm_constraint.h"
#include "core/sim/simulator.h"

namespace accelpos::positioning {
namespace {

const sim::SimulationOutput& Thesis90s() {
  static const sim::SimulationOutput out = [] {
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.seed = 1;
    o.duration_s = 90.0;
    auto s = sim::Simulate(o);
    return s.ok() ? std::move(s).value() : sim::SimulationOutput{};
  }();
  return out;
}

void BM_NormConstraintSolve(benchmark::State& state, int accel_count) {
  sim::SimulationOutput data = Thesis90s();
  if (data.recording.samples.empty()) {
    state.SkipWithError("simulation failed");
    return;
  }
  if (accel_count == 1) data.recording.header.channels.accel[1] = false;
  NormConstraintOptions options;
  for (auto _ : state) {
    auto solved = SolveNormConstraint(data.recording, data.true_calibration, options);
    if (!solved.ok()) {
      state.SkipWithError(solved.status().ToString().c_str());
      return;
    }
    benchmark::DoNotOptimize(solved->result.distance_a1_a2_m);
  }
  state.SetItemsProcessed(state.iterations() *
                          static_cast<std::int64_t>(data.recording.samples.size()));
}

// The shared preparation alone (conversion and the six 301-tap smoothers), to show how the
// solve's time splits.
void BM_PrepareBatchChannels(benchmark::State& state) {
  const sim::SimulationOutput& data = Thesis90s();
  ChannelSet use;
  use.gyro = true;
  use.accel[0] = use.accel[1] = true;
  auto conv = SensorConverter::Create(data.true_calibration, data.recording.header.units, use);
  if (!conv.ok()) {
    state.SkipWithError(conv.status().ToString().c_str());
    return;
  }
  for (auto _ : state) {
    auto ch = PrepareBatchChannels(data.recording, *conv, use, BatchChannelOptions{}, "bench");
    benchmark::DoNotOptimize(ch.ok());
  }
  state.SetItemsProcessed(state.iterations() *
                          static_cast<std::int64_t>(data.recording.samples.size()));
}

BENCHMARK(BM_PrepareBatchChannels)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_NormConstraintSolve, two_accelerometers, 2)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_NormConstraintSolve, a1_only, 1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace accelpos::positioning
