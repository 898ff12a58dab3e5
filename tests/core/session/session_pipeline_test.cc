// The session pipeline: batching invariance, whole-batch validation, events.
#include "core/session/session_pipeline.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "core/sim/simulator.h"

namespace accelpos::session {
namespace {

using positioning::ConvergenceState;
using positioning::EngineKind;

sim::SimulationOutput SimulateThesis(double duration_s) {
  sim::ScenarioOptions options;
  options.name = "thesis";
  options.seed = 3;
  options.duration_s = duration_s;
  auto out = sim::Simulate(options);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return std::move(out).value();
}

struct Recorder : SessionSink {
  std::vector<EstimateEvent> estimates;
  std::vector<ConvergenceEvent> changes;
  std::vector<CalibrationUpdateEvent> updates;  // refinement pointers not kept (call-scoped)
  void OnEstimate(const EstimateEvent& e) override { estimates.push_back(e); }
  void OnConvergence(const ConvergenceEvent& e) override { changes.push_back(e); }
  void OnCalibrationUpdate(const CalibrationUpdateEvent& e) override {
    ASSERT_NE(e.refinement, nullptr);
    EXPECT_TRUE(e.refinement->summary.accepted);
    updates.push_back(e);
    updates.back().refinement = nullptr;
  }
};

std::unique_ptr<SessionPipeline> MakePipeline(const sim::SimulationOutput& sim) {
  SessionOptions options;
  options.engines = {EngineKind::kRls, EngineKind::kEkfAugmented};
  auto p = SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                   sim.recording.header.channels, 1000.0, options);
  EXPECT_TRUE(p.ok()) << p.status().ToString();
  return std::move(p).value();
}

// Index of the first sample at or after t_s.
size_t IndexAt(const std::vector<Sample>& samples, double t_s) {
  return static_cast<size_t>(std::lower_bound(samples.begin(), samples.end(), t_s,
                                              [](const Sample& x, double t) { return x.t_s < t; }) -
                             samples.begin());
}

// A gateway's dropout: removes n samples from t_s on; returns the first removed one's time.
double DropSamples(Recording* recording, double t_s, size_t n) {
  auto& samples = recording->samples;
  const auto first = samples.begin() + static_cast<std::ptrdiff_t>(IndexAt(samples, t_s));
  const double dropped_t_s = first->t_s;
  samples.erase(first, first + static_cast<std::ptrdiff_t>(n));
  return dropped_t_s;
}

// The gap tests' bounds on |A1A2| for MakePipeline's engines: 0.5 % for rls with the true
// calibration on 60 s (rls_engine_test.cc says why), 2 % for ekf-aug (measured without gaps on
// seeds 1-5: up to 1.2 %).
void ExpectRlsAndEkfAugAccurate(const std::vector<EngineOutcome>& out, double truth,
                                const char* what) {
  ASSERT_EQ(out.size(), 2u);
  for (const auto& [engine, tolerance] : {std::pair{0, 0.005}, std::pair{1, 0.02}}) {
    const auto& o = out[static_cast<size_t>(engine)];
    ASSERT_TRUE(o.status.ok()) << o.status.ToString();
    std::printf("%s %s: |A1A2| %+.4f %%\n", o.run.result.method.c_str(), what,
                100.0 * (o.run.result.distance_a1_a2_m / truth - 1.0));
    EXPECT_NEAR(o.run.result.distance_a1_a2_m, truth, tolerance * truth) << o.run.result.method;
  }
}

// The estimates of a run cut at a checkpoint (`before` it, `after` the restore) against the
// uninterrupted run's: the same number, and every one after the cut bit-identical.
void ExpectRestoredEstimatesMatch(const Recorder& whole, const Recorder& before,
                                  const Recorder& after) {
  ASSERT_EQ(before.estimates.size() + after.estimates.size(), whole.estimates.size());
  for (size_t i = 0; i < after.estimates.size(); ++i) {
    const auto& a = after.estimates[i];
    const auto& w = whole.estimates[before.estimates.size() + i];
    ASSERT_EQ(a.engine, w.engine);
    ASSERT_EQ(a.sample_count, w.sample_count);
    ASSERT_EQ(a.estimate.l_in_a1, w.estimate.l_in_a1);
    ASSERT_EQ(a.estimate.r_in_a1, w.estimate.r_in_a1);
    ASSERT_EQ(a.estimate.cov_rl, w.estimate.cov_rl);
  }
}

// The restore-and-continue half of every bit-identity test here: samples [0, cut) into one
// pipeline, its checkpoint restored into a fresh one, the rest pushed there.
struct CutRun {
  Recorder before, after;
  std::string checkpoint;
  std::vector<EngineOutcome> results;  // the restored pipeline's, at the end
};
template <typename MakePipelineFn>
CutRun RunCutAt(const MakePipelineFn& make, const std::vector<Sample>& samples, size_t cut) {
  CutRun out;
  auto first = make();
  EXPECT_TRUE(first->Push(samples.data(), cut, &out.before).ok());
  out.checkpoint = first->Checkpoint();
  auto second = make();
  EXPECT_TRUE(second->Restore(out.checkpoint).ok());
  EXPECT_TRUE(second->Checkpoint() == out.checkpoint) << "round trip";
  EXPECT_TRUE(second->Push(samples.data() + cut, samples.size() - cut, &out.after).ok());
  out.results = second->Results();
  return out;
}

// Every engine's final result against the uninterrupted run's, bit for bit.
void ExpectSameResults(const std::vector<EngineOutcome>& reference,
                       const std::vector<EngineOutcome>& restored) {
  ASSERT_EQ(restored.size(), reference.size());
  for (size_t e = 0; e < reference.size(); ++e) {
    EXPECT_EQ(restored[e].run.result, reference[e].run.result)
        << positioning::EngineKindName(reference[e].engine);
  }
}

// Results must not depend on how samples are cut into batches: compare one big batch with
// random batch sizes 1..200, bit for bit (the same arithmetic in the same order).
TEST(SessionPipeline, EventsDoNotDependOnBatching) {
  const auto sim = SimulateThesis(30.0);
  const auto& samples = sim.recording.samples;
  Recorder whole, pieces;
  auto a = MakePipeline(sim);
  ASSERT_TRUE(a->Push(samples.data(), samples.size(), &whole).ok());
  auto b = MakePipeline(sim);
  std::mt19937_64 rng(7);
  std::uniform_int_distribution<size_t> size(1, 200);
  for (size_t i = 0; i < samples.size();) {
    const size_t n = std::min(size(rng), samples.size() - i);
    ASSERT_TRUE(b->Push(samples.data() + i, n, &pieces).ok());
    i += n;
  }
  ASSERT_FALSE(whole.estimates.empty());
  ASSERT_EQ(whole.estimates.size(), pieces.estimates.size());
  for (size_t i = 0; i < whole.estimates.size(); ++i) {
    EXPECT_EQ(whole.estimates[i].sample_count, pieces.estimates[i].sample_count);
    EXPECT_EQ(whole.estimates[i].estimate.l_in_a1, pieces.estimates[i].estimate.l_in_a1);
    EXPECT_EQ(whole.estimates[i].estimate.r_in_a1, pieces.estimates[i].estimate.r_in_a1);
  }
  ASSERT_EQ(whole.changes.size(), pieces.changes.size());
  // The first change leaves "waiting for static" (the alignment itself completes within the
  // sample that ends the initial static block).
  EXPECT_EQ(whole.changes.front().from, ConvergenceState::kWaitingForStatic);
  EXPECT_NE(whole.changes.front().to, ConvergenceState::kWaitingForStatic);
}

// A bad batch is refused whole: the session continues as if it had never been sent.
TEST(SessionPipeline, RejectedBatchChangesNothing) {
  const auto sim = SimulateThesis(20.0);
  const auto& samples = sim.recording.samples;
  const size_t half = samples.size() / 2;
  Recorder clean, dirty;
  auto a = MakePipeline(sim);
  ASSERT_TRUE(a->Push(samples.data(), samples.size(), &clean).ok());
  auto b = MakePipeline(sim);
  ASSERT_TRUE(b->Push(samples.data(), half, &dirty).ok());
  std::vector<Sample> bad(samples.begin() + half, samples.begin() + half + 50);
  bad[17].accel[1].x() = std::nan("");
  const Status st = b->Push(bad.data(), bad.size(), &dirty);
  ASSERT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("sample 17"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("a2"), std::string::npos) << st.message();
  EXPECT_EQ(b->samples(), static_cast<long long>(half));
  ASSERT_TRUE(b->Push(samples.data() + half, samples.size() - half, &dirty).ok());
  ASSERT_EQ(clean.estimates.size(), dirty.estimates.size());
  for (size_t i = 0; i < clean.estimates.size(); ++i) {
    EXPECT_EQ(clean.estimates[i].estimate.l_in_a1, dirty.estimates[i].estimate.l_in_a1);
  }
}

TEST(SessionPipeline, RefusesTimeGoingBackAndGaps) {
  const auto sim = SimulateThesis(10.0);
  auto p = MakePipeline(sim);
  std::vector<Sample> s(sim.recording.samples.begin(), sim.recording.samples.begin() + 10);
  ASSERT_TRUE(p->Push(s.data(), 5, nullptr).ok());
  // Resending an applied sample: t does not increase across batches.
  Status st = p->Push(s.data() + 4, 2, nullptr);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("does not increase"), std::string::npos) << st.message();
  // A gap longer than max_gap_s (a clock jump): refused, naming it.
  std::vector<Sample> gap = {s[5]};
  gap[0].t_s += 4000.0;
  st = p->Push(gap.data(), 1, nullptr);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("a gap of"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("longer than the 3600 s"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("a gap of 4000"), std::string::npos) << st.message();
  // A step far below the period: a duplicate or a wrong rate.
  std::vector<Sample> fast = {s[5]};
  fast[0].t_s = s[4].t_s + 0.0001;
  st = p->Push(fast.data(), 1, nullptr);
  EXPECT_NE(st.message().find("far below the nominal period"), std::string::npos) << st.message();
  EXPECT_EQ(p->samples(), 5);
}

// The thesis recording with three 50 ms dropouts in motion (a gateway losing a batch at 1 kHz):
// the streaming engines bridge them (formats.md: separate stretches, engine state kept) and
// still meet the accuracy they meet without gaps (ExpectRlsAndEkfAugAccurate; with these gaps
// the results move by at most 0.02 points for rls and 0.16 for ekf-aug). Estimates go on after
// the last gap.
TEST(SessionPipeline, BridgesShortGapsKeepingEachEnginesAccuracy) {
  const auto sim = SimulateThesis(60.0);
  Recording cut = sim.recording;
  for (const double at_s : {50.0, 35.0, 20.0}) DropSamples(&cut, at_s, 50);  // from the end
  SessionOptions options = MakePipeline(sim)->options();
  Recorder rec;
  auto out = RunSessionOnRecording(cut, sim.true_calibration, options, &rec);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ExpectRlsAndEkfAugAccurate(*out, sim.truth.at("distance_a1_a2_m").get<double>(),
                             "after three 50 ms gaps");
  double last_estimate_t_s = 0.0;
  for (const auto& e : rec.estimates) last_estimate_t_s = std::max(last_estimate_t_s, e.t_s);
  EXPECT_GT(last_estimate_t_s, 55.0);

  // With a max_gap_s below them the same recording is refused at the first gap, naming it.
  options.max_bridged_gap_s = 0.0;
  options.max_gap_s = 0.0;
  auto refused = RunSessionOnRecording(cut, sim.true_calibration, options, nullptr);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("a gap of"), std::string::npos)
      << refused.status().message();
}

// A gateway that lost 2 s of samples in motion (longer than the 0.1 s bridged: the gravity
// angle is lost). The engines wait for the next static hold (state waiting_for_static, no
// estimates), re-anchor psi there and go on with their state. Measured |A1A2| errors on this
// 60 s thesis with the true calibration: rls +0.05 %, ekf-aug +0.14 %; bounds as in the
// short-gap test above. A checkpoint taken while they wait continues bit-identically.
TEST(SessionPipeline, LongGapsWaitForTheNextHoldThenGoOn) {
  const auto sim = SimulateThesis(60.0);
  Recording cut = sim.recording;
  const double gap_start_s = DropSamples(&cut, 30.0, 2000);
  const SessionOptions options = MakePipeline(sim)->options();
  Recorder rec;
  auto out = RunSessionOnRecording(cut, sim.true_calibration, options, &rec);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ExpectRlsAndEkfAugAccurate(*out, sim.truth.at("distance_a1_a2_m").get<double>(),
                             "after a 2 s gap");
  // Each engine went to waiting_for_static right after the gap and left it later.
  for (EngineKind kind : options.engines) {
    SCOPED_TRACE(positioning::EngineKindName(kind));
    const ConvergenceEvent* waited = nullptr;
    const ConvergenceEvent* resumed = nullptr;
    for (const auto& c : rec.changes) {
      if (c.engine != kind) continue;
      if (c.to == ConvergenceState::kWaitingForStatic && c.t_s > gap_start_s) waited = &c;
      if (waited && !resumed && c.from == ConvergenceState::kWaitingForStatic) resumed = &c;
    }
    ASSERT_NE(waited, nullptr);
    ASSERT_NE(resumed, nullptr);
    EXPECT_LT(waited->t_s, gap_start_s + 2.1);   // at the first sample after the gap
    EXPECT_GT(resumed->t_s, gap_start_s + 2.3);  // after the checkpoint below is taken
    // No estimate of this engine while it waited.
    for (const auto& e : rec.estimates) {
      if (e.engine != kind) continue;
      EXPECT_FALSE(e.sample_count > waited->sample_count && e.sample_count < resumed->sample_count)
          << e.sample_count;
    }
  }
  double last_estimate_t_s = 0.0;
  for (const auto& e : rec.estimates) last_estimate_t_s = std::max(last_estimate_t_s, e.t_s);
  EXPECT_GT(last_estimate_t_s, 55.0);

  // While waiting (1.3 s after the gap, with the hold still to come):
  const size_t cut_at = IndexAt(cut.samples, gap_start_s + 2.3);
  auto make = [&] { return MakePipeline(sim); };
  auto whole = make();
  ASSERT_TRUE(whole->Push(cut.samples.data(), cut.samples.size(), nullptr).ok());
  ExpectSameResults(whole->Results(), RunCutAt(make, cut.samples, cut_at).results);
}

// A long gap before the engines started (inside the thesis's initial 2.5–4 s hold, after the
// 1 s anchor): the anchor may be stale, so each runner collects the initial static period
// afresh after the gap (state back to waiting_for_static) and the session ends as accurate as
// without the gap (bounds as above; measured rls +0.07 %, ekf-aug +0.12 %).
TEST(SessionPipeline, ALongGapDuringTheAlignmentCollectsTheStaticPeriodAgain) {
  const auto sim = SimulateThesis(60.0);
  Recording cut = sim.recording;
  DropSamples(&cut, 1.2, 500);
  const SessionOptions options = MakePipeline(sim)->options();
  Recorder rec;
  auto out = RunSessionOnRecording(cut, sim.true_calibration, options, &rec);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ExpectRlsAndEkfAugAccurate(*out, sim.truth.at("distance_a1_a2_m").get<double>(),
                             "after a gap in the alignment");
  for (EngineKind kind : options.engines) {
    bool back_to_waiting = false;
    for (const auto& c : rec.changes) {
      back_to_waiting |= c.engine == kind && c.to == ConvergenceState::kWaitingForStatic &&
                         c.t_s > 1.2 && c.t_s < 2.0;
    }
    EXPECT_TRUE(back_to_waiting) << positioning::EngineKindName(kind);
  }
}

// A checkpoint taken just after a gap (the smoothers refilling, the angle's bridge pending)
// restores into a pipeline that continues bit-identically.
TEST(SessionPipeline, CheckpointJustAfterAGapContinuesBitIdentically) {
  const auto sim = SimulateThesis(30.0);
  Recording cut = sim.recording;
  const size_t gap_index = IndexAt(cut.samples, 20.0);
  DropSamples(&cut, 20.0, 40);
  const std::vector<Sample>& samples = cut.samples;
  Recorder whole;
  auto reference = MakePipeline(sim);
  ASSERT_TRUE(reference->Push(samples.data(), samples.size(), &whole).ok());
  const auto final_reference = reference->Results();
  for (const size_t cut : {gap_index + 1, gap_index + 100}) {
    SCOPED_TRACE(cut);
    const CutRun run = RunCutAt([&] { return MakePipeline(sim); }, samples, cut);
    ExpectRestoredEstimatesMatch(whole, run.before, run.after);
    ExpectSameResults(final_reference, run.results);
  }
}

TEST(SessionPipeline, OptionsRefuseDuplicateEngines) {
  SessionOptions o;
  o.engines = {EngineKind::kRls, EngineKind::kRls};
  EXPECT_EQ(o.Validate().code(), StatusCode::kInvalidArgument);
}

// The offline entry point gives every engine's final result; rls on the noisy thesis with the
// true calibration lands within the 0.5 % best-engine target (rls_engine_test.cc says why).
TEST(SessionPipeline, OfflineRunGivesEveryEngine) {
  const auto sim = SimulateThesis(60.0);
  SessionOptions options;
  options.engines = {EngineKind::kRls, EngineKind::kEkfAugmented};
  Recorder rec;
  auto out = RunSessionOnRecording(sim.recording, sim.true_calibration, options, &rec);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_EQ(out->size(), 2u);
  ASSERT_TRUE((*out)[0].status.ok()) << (*out)[0].status.ToString();
  const double truth = sim.truth.at("distance_a1_a2_m").get<double>();
  constexpr double kRlsTolerance = 0.005;
  EXPECT_NEAR((*out)[0].run.result.distance_a1_a2_m, truth, kRlsTolerance * truth);
  EXPECT_EQ((*out)[0].run.result.method, "rls");
}

// The engines of a session share one front end (conversion, smoothing, holds, refinement);
// each must still see exactly what it sees alone: every estimate, state change and calibration
// update bit-identical to a session of that engine only, and the same final result. With the
// perturbed calibration (the refinement re-bases the front end) and a long gap (the engines
// wait for a hold together).
TEST(SessionPipeline, EachEngineOfASessionGivesWhatItGivesAlone) {
  sim::ScenarioOptions so;
  so.name = "thesis";
  so.seed = 3;
  auto simulated = sim::Simulate(so);
  ASSERT_TRUE(simulated.ok());
  Recording recording = simulated->recording;
  DropSamples(&recording, 50.0, 500);
  const std::vector<EngineKind> all = {EngineKind::kAnalytic, EngineKind::kEkf,
                                       EngineKind::kEkfAugmented, EngineKind::kRls};
  SessionOptions options;
  options.engines = all;
  Recorder together;
  auto out = RunSessionOnRecording(recording, simulated->perturbed_calibration, options, &together);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_EQ(out->size(), all.size());
  ASSERT_GE(together.updates.size(), 1u);
  for (size_t e = 0; e < all.size(); ++e) {
    SCOPED_TRACE(positioning::EngineKindName(all[e]));
    options.engines = {all[e]};
    Recorder alone;
    auto single =
        RunSessionOnRecording(recording, simulated->perturbed_calibration, options, &alone);
    ASSERT_TRUE(single.ok()) << single.status().ToString();
    std::vector<EstimateEvent> mine;
    std::copy_if(together.estimates.begin(), together.estimates.end(), std::back_inserter(mine),
                 [&](const EstimateEvent& x) { return x.engine == all[e]; });
    ASSERT_FALSE(alone.estimates.empty());
    ASSERT_EQ(mine.size(), alone.estimates.size());
    for (size_t i = 0; i < mine.size(); ++i) {
      ASSERT_EQ(mine[i].sample_count, alone.estimates[i].sample_count);
      ASSERT_EQ(mine[i].t_s, alone.estimates[i].t_s);
      ASSERT_EQ(mine[i].estimate.l_in_a1, alone.estimates[i].estimate.l_in_a1);
      ASSERT_EQ(mine[i].estimate.r_in_a1, alone.estimates[i].estimate.r_in_a1);
      ASSERT_EQ(mine[i].estimate.cov_rl, alone.estimates[i].estimate.cov_rl);
      ASSERT_EQ(mine[i].state, alone.estimates[i].state);
    }
    std::vector<ConvergenceEvent> changes;
    std::copy_if(together.changes.begin(), together.changes.end(), std::back_inserter(changes),
                 [&](const ConvergenceEvent& x) { return x.engine == all[e]; });
    ASSERT_EQ(changes.size(), alone.changes.size());
    for (size_t i = 0; i < changes.size(); ++i) {
      EXPECT_EQ(changes[i].sample_count, alone.changes[i].sample_count);
      EXPECT_EQ(changes[i].to, alone.changes[i].to);
    }
    ASSERT_EQ(together.updates.size(), alone.updates.size());
    for (size_t i = 0; i < alone.updates.size(); ++i) {
      EXPECT_EQ(together.updates[i].sample_count, alone.updates[i].sample_count);
    }
    ASSERT_TRUE((*single)[0].status.ok()) << (*single)[0].status.ToString();
    ASSERT_TRUE((*out)[e].status.ok()) << (*out)[e].status.ToString();
    EXPECT_EQ((*out)[e].run.result, (*single)[0].run.result);
    EXPECT_EQ((*out)[e].run.summary.message, (*single)[0].run.summary.message);
  }
}

}  // namespace
}  // namespace accelpos::session

namespace accelpos::session {
namespace {

// Checkpoint at several points, restore into a fresh pipeline, continue: every later event and
// the final result are bit-identical to the uninterrupted run (positioning issue). Covers every
// engine kind, before the alignment, during it and in motion.
TEST(SessionPipeline, RestoredCheckpointContinuesBitIdentically) {
  const auto sim = SimulateThesis(30.0);
  const auto& samples = sim.recording.samples;
  SessionOptions options;
  options.engines = {EngineKind::kRls, EngineKind::kEkfAugmented, EngineKind::kEkf,
                     EngineKind::kAnalytic};
  options.estimate_every_samples = 250;
  auto make = [&] {
    auto p = SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                     sim.recording.header.channels, 1000.0, options);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return std::move(p).value();
  };
  Recorder whole;
  auto reference = make();
  ASSERT_TRUE(reference->Push(samples.data(), samples.size(), &whole).ok());
  const auto final_reference = reference->Results();
  for (size_t cut : {size_t{500}, size_t{2800}, samples.size() / 2}) {
    SCOPED_TRACE(cut);
    const CutRun run = RunCutAt(make, samples, cut);
    ExpectRestoredEstimatesMatch(whole, run.before, run.after);
    ASSERT_FALSE(::testing::Test::HasFatalFailure());
    ExpectSameResults(final_reference, run.results);
    if (cut == samples.size() / 2) {
      std::printf("checkpoint of 4 engines in motion: %zu bytes\n", run.checkpoint.size());
    }
  }
}

// The EKFs' jump test (convergence.h, `solve --slip-test`) across a checkpoint: a slip of a2 on
// the thesis (seed 23, (0.03, −0.04) m at mid-recording, detected 1.7 s later by both EKFs,
// slip_detection_test.cc), cut after the slip and inside the test's 1 s persistence run. What
// the test carries (its blocks, its run, its gate on the sds) restores bit-identically: the
// detection comes at the same sample and every later event is the same.
TEST(SessionPipeline, ACheckpointWhileASlipIsBeingDetectedContinuesBitIdentically) {
  sim::ScenarioOptions o;
  o.name = "thesis";
  o.seed = 23;
  auto spec = sim::BuildScenario(o);
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  const double slip_at_s = 0.5 * spec->duration_s;
  o.slip =
      sim::SensorSlip{1, slip_at_s, spec->placements[1].p_from_joint_in_a1 + Vec2(0.03, -0.04)};
  auto sim = sim::Simulate(o);
  ASSERT_TRUE(sim.ok()) << sim.status().ToString();
  const auto& samples = sim->recording.samples;
  SessionOptions options;
  options.engines = {EngineKind::kEkfAugmented, EngineKind::kEkf};
  options.engine.convergence.jump_test = true;
  // An estimate (which re-evaluates the sds' gate) every second: the test's blocks in between
  // see only the restored gate.
  options.estimate_every_samples = 1000;
  auto make = [&] {
    auto p = SessionPipeline::Create(sim->true_calibration, sim->recording.header.units,
                                     sim->recording.header.channels, 1000.0, options);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return std::move(p).value();
  };
  Recorder whole;
  auto reference = make();
  ASSERT_TRUE(reference->Push(samples.data(), samples.size(), &whole).ok());
  const auto diverged = [](const Recorder& r) {
    return std::count_if(r.changes.begin(), r.changes.end(), [](const ConvergenceEvent& c) {
      return c.to == positioning::ConvergenceState::kDiverged;
    });
  };
  ASSERT_EQ(diverged(whole), 2);  // the case must exercise the test: both EKFs detect it
  const auto final_reference = reference->Results();
  for (double after_slip_s : {0.5, 1.2}) {
    SCOPED_TRACE(after_slip_s);
    const size_t cut = IndexAt(samples, slip_at_s + after_slip_s);
    const CutRun run = RunCutAt(make, samples, cut);
    ASSERT_EQ(diverged(run.before), 0);
    ExpectRestoredEstimatesMatch(whole, run.before, run.after);
    ASSERT_FALSE(::testing::Test::HasFatalFailure());
    ASSERT_EQ(run.before.changes.size() + run.after.changes.size(), whole.changes.size());
    for (size_t i = 0; i < run.after.changes.size(); ++i) {
      const ConvergenceEvent& a = run.after.changes[i];
      const ConvergenceEvent& w = whole.changes[run.before.changes.size() + i];
      EXPECT_EQ(a.engine, w.engine);
      EXPECT_EQ(a.sample_count, w.sample_count);
      EXPECT_EQ(a.to, w.to);
    }
    ExpectSameResults(final_reference, run.results);
  }
}

// In-session refinement (EngineRunOptions::refine_calibration) with the perturbed calibration:
// the pipeline reports each calibration put in force once (not once per engine), every engine
// ends on the same calibration, and a checkpoint taken just after an update (the runners'
// holds, steps and the refinement in force) restores bit-identically.
TEST(SessionPipeline, CalibrationUpdatesAreReportedOnceAndSurviveACheckpoint) {
  sim::ScenarioOptions so;
  so.name = "thesis";
  so.seed = 3;
  auto simulated = sim::Simulate(so);
  ASSERT_TRUE(simulated.ok());
  const auto& sim = *simulated;
  const auto& samples = sim.recording.samples;
  SessionOptions options;
  options.engines = {EngineKind::kRls, EngineKind::kEkfAugmented};
  auto make = [&] {
    auto p = SessionPipeline::Create(sim.perturbed_calibration, sim.recording.header.units,
                                     sim.recording.header.channels, 1000.0, options);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return std::move(p).value();
  };
  Recorder whole;
  auto reference = make();
  ASSERT_TRUE(reference->Push(samples.data(), samples.size(), &whole).ok());
  ASSERT_GE(whole.updates.size(), 1u);
  for (size_t i = 0; i < whole.updates.size(); ++i) {
    EXPECT_EQ(whole.updates[i].update, static_cast<int>(i) + 1);
  }
  const auto final_reference = reference->Results();
  ASSERT_EQ(final_reference.size(), 2u);
  for (const auto& o : final_reference) {
    ASSERT_TRUE(o.status.ok());
    ASSERT_TRUE(o.run.summary.refinement.has_value());
    EXPECT_EQ(o.run.summary.calibration_updates, static_cast<int>(whole.updates.size()));
    EXPECT_EQ(o.run.summary.refinement->calibration,
              final_reference[0].run.summary.refinement->calibration);
  }
  const size_t cut = static_cast<size_t>(whole.updates.front().sample_count) + 1;
  const CutRun run = RunCutAt(make, samples, cut);
  ASSERT_EQ(run.before.updates.size(), 1u);
  std::printf("checkpoint of rls + ekf-aug after a calibration update: %zu bytes\n",
              run.checkpoint.size());
  ASSERT_EQ(run.before.updates.size() + run.after.updates.size(), whole.updates.size());
  ExpectRestoredEstimatesMatch(whole, run.before, run.after);
  ASSERT_FALSE(::testing::Test::HasFatalFailure());
  ExpectSameResults(final_reference, run.results);
  ASSERT_FALSE(::testing::Test::HasFatalFailure());
  for (size_t e = 0; e < final_reference.size(); ++e) {
    EXPECT_EQ(run.results[e].run.summary.refinement->calibration,
              final_reference[e].run.summary.refinement->calibration);
  }
}

TEST(SessionPipeline, RestoreRefusesForeignOrTruncatedBlobs) {
  const auto sim = SimulateThesis(10.0);
  auto p = MakePipeline(sim);
  ASSERT_TRUE(p->Push(sim.recording.samples.data(), 5000, nullptr).ok());
  const std::string blob = p->Checkpoint();
  // The target for a typical checkpoint (rls + ekf-aug, in motion): <= 64 KB.
  constexpr size_t kTypicalCheckpointBytes = 64 * 1024;
  EXPECT_LE(blob.size(), kTypicalCheckpointBytes);
  std::printf("checkpoint of rls + ekf-aug after 5 s: %zu bytes\n", blob.size());
  auto q = MakePipeline(sim);
  EXPECT_EQ(q->Restore("not a checkpoint").code(), StatusCode::kDataLoss);
  auto t = MakePipeline(sim);
  const Status st = t->Restore(blob.substr(0, blob.size() / 2));
  EXPECT_EQ(st.code(), StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("truncated"), std::string::npos) << st.message();
  // A pipeline with other engines cannot take it.
  SessionOptions other;
  other.engines = {EngineKind::kRls};
  auto o = SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                   sim.recording.header.channels, 1000.0, other);
  ASSERT_TRUE(o.ok());
  EXPECT_EQ((*o)->Restore(blob).code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace accelpos::session
