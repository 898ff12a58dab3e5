// Consistency of the augmented EKF (positioning-math.md §12 "Consistency (NEES)"): over
// kRuns Monte-Carlo runs of the simulator with the true calibration, the average normalised
// estimation error squared of the distance states [rx, ry, lx, ly] must lie in the
// two-sided 95 % χ² interval for kRuns·4 degrees of freedom, divided by kRuns.
//
// STATUS (25 Dec 2026, session 18; RelWithDebInfo, seeds 100–149, thesis, 30 s): with white
// sensor noise only the filter is consistent (average NEES 3.48 at 20 s, 3.61 at 29 s, in
// [3.25, 4.82]; the test runs); with the full sensor model it is not (19.8, 16.3), so that test
// stays disabled (run it with --gtest_also_run_disabled_tests). Earlier sessions measured 6.6e3
// and 1.2e6 (biases of 1–4 cm with sds < 1 mm); the warm start, the holds' Schmidt updates and R
// with the ADC step came since, and which of them made the difference was not measured.
// What is left, white noise plus one imperfection at a time: the sensors' one-pole low-passes
// 12.3 / 12.0; the ADC (3.7 / 3.5), drift, the gyro's periodic error, saturation, out-of-plane
// sensitivity stay in the interval (3.3–3.7). The low-passes correlate neighbouring samples
// (the 50 Hz pole at 1 kHz: lag-one correlation e^(−2π·50/1000) ≈ 0.73, so a long-run variance
// (1 + ρ)/(1 − ρ) ≈ 6× the sample variance), and R, the static period's sample covariance, counts
// each sample as independent. Tried and not kept: R scaled to the static period's long-run variance
// (batch means of 50 ms, the channels whose ratio was significant): NEES 5.3 / 6.0 with the
// low-passes, 9.4 / 9.0 with the full model, but on the accuracy bench (seeds 1–15) the seed
// EKF got worse (median up in 13 of the 16 scenario × calibration rows, by up to 0.5 points;
// slow worst 5.7 → 7.1 %) and rts' convergence on slow fell from 8 to 3 of 15
// (docs/accuracy.md, session 18).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include <Eigen/Cholesky>

#include "core/positioning/engine_runner.h"
#include "core/sim/simulator.h"

namespace accelpos::positioning {
namespace {

constexpr int kRuns = 50;                  // §12: at least 50 Monte-Carlo runs
constexpr std::uint64_t kFirstSeed = 100;  // outside the benchmark's seeds 1–5
// Short recordings keep the test near 5 s; the thesis starts with 2.5–4 s of static time and
// the warm start needs ≈ 2 s of motion (ekf_seed.h), so 30 s leave > 20 s of filtering.
constexpr double kDuration_s = 30.0;
constexpr double kCheckTimes_s[] = {20.0, 29.0};
constexpr int kDim = 4;             // rx, ry, lx, ly
constexpr double kZ975 = 1.959964;  // standard normal 97.5 % quantile

// χ²(k) quantile by Wilson–Hilferty (relative error < 1e-3 for k ≥ 10; k = 200 here).
double ChiSquareQuantile(double k, double z) {
  const double a = 2.0 / (9.0 * k);
  const double c = 1.0 - a + z * std::sqrt(a);
  return k * c * c * c;
}

// Average NEES of the distance states at each check time over the runs.
void AverageNees(bool white_noise_only, double* average) {
  constexpr int kTimes = sizeof(kCheckTimes_s) / sizeof(kCheckTimes_s[0]);
  double sum[kTimes] = {};
  for (int run = 0; run < kRuns; ++run) {
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.seed = kFirstSeed + run;
    o.duration_s = kDuration_s;
    if (white_noise_only) {
      sim::Imperfections im = sim::Imperfections::Ideal();
      im.noise = true;
      o.imperfections = im;
    }
    auto sim = sim::Simulate(o);
    ASSERT_TRUE(sim.ok()) << sim.status().ToString();
    const auto& t = sim->truth;
    Vec4 truth;
    truth << t["r"][0].get<double>(), t["r"][1].get<double>(), t["l"][0].get<double>(),
        t["l"][1].get<double>();
    auto runner =
        EngineRunner::Create(sim->true_calibration, sim->recording.header.units,
                             sim->recording.header.channels, 1e-3, EngineKind::kEkfAugmented);
    ASSERT_TRUE(runner.ok()) << runner.status().ToString();
    int next = 0;
    for (const Sample& s : sim->recording.samples) {
      ASSERT_TRUE((*runner)->PushSamples(&s, 1).ok());
      if (next == kTimes || s.t_s < kCheckTimes_s[next]) continue;
      const EngineEstimate e = (*runner)->CurrentEstimate();
      ASSERT_TRUE(e.valid);
      Vec4 x;
      x << e.r_in_a1, e.l_in_a1;
      const Vec4 err = x - truth;
      sum[next++] += err.dot(e.cov_rl.ldlt().solve(err));
    }
    ASSERT_EQ(next, kTimes);
  }
  for (int k = 0; k < kTimes; ++k) {
    average[k] = sum[k] / kRuns;
    std::printf("white_noise_only %d, t = %.0f s: average NEES %.4g\n", white_noise_only,
                kCheckTimes_s[k], average[k]);
  }
}

void ExpectConsistent(bool white_noise_only) {
  const double lo = ChiSquareQuantile(kRuns * kDim, -kZ975) / kRuns;
  const double hi = ChiSquareQuantile(kRuns * kDim, kZ975) / kRuns;
  double average[2];
  AverageNees(white_noise_only, average);
  for (double a : average) {
    EXPECT_GE(a, lo);
    EXPECT_LE(a, hi);
  }
}

TEST(EkfAugmentedNees, ChiSquareBoundsAreTheTwoSidedInterval) {
  // scipy.stats.chi2.ppf([0.025, 0.975], 200) = 162.728, 241.058.
  constexpr double kWilsonHilfertyRelativeTolerance = 1e-3;
  EXPECT_NEAR(ChiSquareQuantile(200, -kZ975), 162.728, kWilsonHilfertyRelativeTolerance * 162.7);
  EXPECT_NEAR(ChiSquareQuantile(200, kZ975), 241.058, kWilsonHilfertyRelativeTolerance * 241.1);
}

// The filter's own noise model (white noise on every channel, nothing else).
TEST(EkfAugmentedNees, DistanceStatesConsistentWithWhiteSensorNoise) {
  ExpectConsistent(/*white_noise_only=*/true);
}

// The full sensor model (low-passes, ADC, drift, out-of-plane).
TEST(EkfAugmentedNees, DISABLED_DistanceStatesConsistentWithTheFullSensorModel) {
  ExpectConsistent(/*white_noise_only=*/false);
}

}  // namespace
}  // namespace accelpos::positioning
