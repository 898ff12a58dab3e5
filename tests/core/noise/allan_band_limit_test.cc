// The NNLS IEEE fit's extensions (allan_coefficients.h): the band-limited white-noise term,
// the sinusoid term, and the fit on the simulator's gyro_static, whose plain five-term fit
// read the angle random walk 20–35 % low.
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/noise/allan.h"
#include "core/noise/allan_coefficients.h"
#include "core/noise/noise_analysis.h"
#include "core/sim/simulator.h"

namespace accelpos::noise {
namespace {

// An AllanResult holding only the cluster sizes (and τ0), to evaluate a fitted model.
IeeeFit ModelWith(double tau0, double n, double corner_hz, std::vector<SinusoidTerm> sins) {
  IeeeFit fit;
  fit.tau0_s = tau0;
  fit.n.present = true;
  fit.n.value = n;
  fit.white_noise_corner_hz = corner_hz;
  fit.sinusoids = std::move(sins);
  return fit;
}

TEST(BandLimitedWhiteTerm, EqualsTheAr1AutocovarianceSum) {
  // AVAR(m) = (1/m²)[Var(S_m) − Cov(S_m, S'_m)] with γ_k = σ²φ^|k|, summed term by term.
  constexpr double kTau0 = 0.002, kCorner = 80.0, kSigma2 = 2.0;
  const double phi = std::exp(-2.0 * M_PI * kCorner * kTau0);
  const double n2 = kSigma2 * kTau0 * (1.0 + phi) / (1.0 - phi);
  const IeeeFit fit = ModelWith(kTau0, std::sqrt(n2), kCorner, {});
  constexpr double kRelTol = 1e-12;  // closed form against a finite sum of the same terms
  for (int64_t m : {1, 2, 3, 7, 40, 300}) {
    double var = 0.0, cov = 0.0;
    for (int64_t i = 0; i < m; ++i) {
      for (int64_t j = 0; j < m; ++j) var += kSigma2 * std::pow(phi, std::abs(i - j));
      for (int64_t j = m; j < 2 * m; ++j) cov += kSigma2 * std::pow(phi, j - i);
    }
    const double direct = (var - cov) / static_cast<double>(m * m);
    EXPECT_NEAR(FittedModelAvar(fit, m), direct, kRelTol * direct) << "m " << m;
  }
}

TEST(SinusoidTerm, EqualsTheOverlappingAvarOfASampledSinusoid) {
  constexpr double kTau0 = 0.002, kF = 2.53, kA = 0.7;
  const IeeeFit fit = ModelWith(kTau0, 0.0, 0.0, {{kF, true, kA}});
  // 2 M samples: the overlapping sum covers ~10⁴ periods at every m below, so the phase
  // average it approximates is off by ≲ period/count ≈ 1e-4 of A².
  const std::size_t n = 2'000'000;
  std::vector<double> x(n);
  for (std::size_t i = 0; i < n; ++i) x[i] = kA * std::sin(2.0 * M_PI * kF * kTau0 * i + 0.3);
  auto c = BuildCumulativeRate(x);
  ASSERT_TRUE(c.ok());
  constexpr double kAbsTol = 1e-3 * kA * kA;
  for (int64_t m : {1, 5, 30, 99, 198, 400, 1000, 5000}) {
    EXPECT_NEAR(FittedModelAvar(fit, m), OverlappingAvar(*c, m), kAbsTol) << "m " << m;
  }
}

TEST(AllanEdf, FlickerFmAtClusterSizeOneIsOfOrderN) {
  // SP 1065 Table 5: 2(N−2)²/(2.3N−4.9); the square had been lost (edf < 1 at every N).
  constexpr int64_t kN = 1001;
  const double expected = 2.0 * 999.0 * 999.0 / (2.3 * 1001.0 - 4.9);
  EXPECT_NEAR(OverlappingAvarEdf(kN, 1, PowerLawNoise::kFlickerFm), expected, 1e-9 * expected);
}

struct GyroStaticRun {
  double n_true = 0.0;  // the sampled process's ARW, rad/√s
  double corner_hz = 0.0;
  double periodic_amplitude = 0.0;
  std::vector<double> rate;
};

// 300 s of gyro_static in SI units. The simulator's white noise is the point-sampled
// one-pole (AR(1), φ = exp(−2π f_c τ0)) with the analogue rms σ² = D²π f_c/2, so the
// recording's low-frequency density is N² = σ²τ0(1+φ)/(1−φ) (8 % above the analogue D²/2 at
// 500 Hz with an 80 Hz pole: the aliased spectrum folds back). The ADC step adds
// LSB²τ0/12 to N², 0.05 %: neglected.
GyroStaticRun SimulateGyroStatic(uint64_t seed) {
  sim::ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = seed;
  o.duration_s = 300.0;
  o.units = RawUnits::kSi;
  auto s = sim::Simulator::Create(o);
  EXPECT_TRUE(s.ok());
  GyroStaticRun run;
  const nlohmann::json& g = s->truth().at("gyro");
  const double d = g.at("noise_density_rad_s_per_rt_hz").get<double>();
  run.corner_hz = g.at("cutoff_hz").get<double>();
  run.periodic_amplitude = g.at("periodic_amplitude_rad_s").get<double>();
  const double tau0 = 1.0 / s->rate_hz();
  const double phi = std::exp(-2.0 * M_PI * run.corner_hz * tau0);
  const double sigma2 = d * d * M_PI * run.corner_hz / 2.0;
  run.n_true = std::sqrt(sigma2 * tau0 * (1.0 + phi) / (1.0 - phi));
  Sample smp;
  while (s->Next(&smp)) run.rate.push_back(smp.gyro);
  return run;
}

NoiseAnalysisResult Analyze(const GyroStaticRun& run, bool extensions) {
  NoiseAnalysisOptions o;
  o.sample_rate_hz = 500.0;
  o.arma = false;
  o.stationarity_tests = false;
  if (!extensions) {
    o.ieee.band_limit = WhiteNoiseBandLimit::kNone;
    o.model_periodic_in_allan = false;
  }
  auto r = AnalyzeNoise(run.rate, o);
  EXPECT_TRUE(r.ok()) << r.status().message();
  EXPECT_TRUE(r->ieee_status.ok()) << r->ieee_status.message();
  return std::move(r).value();
}

// Seeds 21–23 were not used while developing the fit (1–10 were: N/N_true − 1 over them
// −0.56 … +0.65 %, mean −0.14 %, sd 0.42 %; the fit's own 1σ 0.3–0.4 %).
TEST(IeeeNnlsGyroStatic, BandLimitAndSinusoidRecoverTheAngleRandomWalk) {
  // 2 %: ≈ 4.5 sd of the development seeds' spread and ≈ 5 of the fit's own σ, so a
  // correct fit fails it with probability ≪ 1e-4 while the plain fit (−20 … −35 %) and a
  // fit that leaves either extension out (+1 … +9 %, see the log) are caught.
  constexpr double kArwRelTol = 0.02;
  // The corner's 1σ from the fit is 0.5–1.2 Hz: 5 Hz is > 4σ.
  constexpr double kCornerTol_hz = 5.0;
  // The amplitude rests on a few short-τ points beside much larger white noise: over the
  // development seeds A_fit/A_true was 0.76–1.07 (sd ≈ 0.1); 0.4 is 4 of those.
  constexpr double kAmplitudeRelTol = 0.4;
  for (uint64_t seed : {21u, 22u, 23u}) {
    const GyroStaticRun run = SimulateGyroStatic(seed);
    const NoiseAnalysisResult r = Analyze(run, true);
    const IeeeFit& fit = r.ieee;
    ASSERT_TRUE(fit.n.present) << fit.summary.message;
    EXPECT_NEAR(fit.n.value, run.n_true, kArwRelTol * run.n_true) << "seed " << seed;
    // The fit's interval is informative (well below the tolerance) and covers the truth
    // within 4 of its half-widths.
    const double half = 0.5 * (fit.n.hi - fit.n.lo);
    EXPECT_LT(half, 0.01 * run.n_true) << "seed " << seed;
    EXPECT_LT(std::abs(fit.n.value - run.n_true), 4.0 * half) << "seed " << seed;
    EXPECT_NEAR(fit.white_noise_corner_hz, run.corner_hz, kCornerTol_hz) << "seed " << seed;
    ASSERT_EQ(fit.sinusoids.size(), r.periodic.components.size());
    ASSERT_FALSE(fit.sinusoids.empty()) << "the 2.5 Hz error was not found by Welch";
    EXPECT_NEAR(fit.sinusoids.front().frequency_hz, 2.5, 0.06);  // drawn 2.45–2.55 Hz
    EXPECT_NEAR(fit.sinusoids.front().amplitude_rad_s, run.periodic_amplitude,
                kAmplitudeRelTol * run.periodic_amplitude)
        << "seed " << seed;
    // The model describes the curve: χ² of the same order as its degrees of freedom
    // (diagonal weights; 4 × dof leaves room for the correlation of neighbouring points).
    EXPECT_LT(fit.summary.chi2, 4.0 * fit.summary.dof) << fit.summary.message;
  }
}

TEST(IeeeNnlsGyroStatic, PlainFiveTermFitReadsTheArwLow) {
  // The cause of the old 16–20 % deficit: the short-τ points (m = 1, 2, 4 at 0.29, 0.47,
  // 0.68 of N²/τ) carry the most edf, and N²/τ cannot bend down to them.
  const GyroStaticRun run = SimulateGyroStatic(21);
  const NoiseAnalysisResult r = Analyze(run, false);
  ASSERT_TRUE(r.ieee.n.present);
  EXPECT_LT(r.ieee.n.value, 0.85 * run.n_true);
  EXPECT_EQ(r.ieee.white_noise_corner_hz, 0.0);
}

TEST(IeeeNnlsOptions, RefusesBadExtensions) {
  IeeeNnlsOptions o;
  o.band_limit = WhiteNoiseBandLimit::kFixed;
  EXPECT_FALSE(o.Validate().ok());  // corner missing
  o.white_noise_corner_hz = 80.0;
  EXPECT_TRUE(o.Validate().ok());
  o.sinusoid_hz = {-1.0};
  EXPECT_FALSE(o.Validate().ok());
  // Above Nyquist is refused by the fit (it needs τ0).
  AllanResult a;
  for (int64_t m : {1, 2, 4, 8}) {
    AllanPoint p;
    p.m = m;
    p.tau_s = 0.002 * m;
    p.avar = 1.0 / p.tau_s;
    p.edf = 100;
    a.points.push_back(p);
  }
  a.summary.n_samples = 1000;
  IeeeNnlsOptions nyq;
  nyq.sinusoid_hz = {300.0};
  auto f = FitIeeeNnls(a, nyq);
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("sinusoid_hz[0]"), std::string::npos);
}

}  // namespace
}  // namespace accelpos::noise
