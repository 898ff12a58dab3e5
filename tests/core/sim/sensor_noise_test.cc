// Noise statistics of the simulated sensors against the configured densities
// (scenarios.md "Sensors"; the rms formula in core/sim/sensors.h).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/sim/simulator.h"

namespace accelpos::sim {
namespace {

constexpr double kPi = std::numbers::pi;
// Statistical checks accept a deviation of this many standard errors (a false alarm
// probability of ~6e-7 per check for a Gaussian estimate).
constexpr double kSigmas = 5.0;

// A static run with only the named imperfections on.
Simulator StaticRun(double duration_s, double rate_hz, const Imperfections& imp,
                    std::uint64_t seed = 21) {
  ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = seed;
  o.duration_s = duration_s;
  o.rate_hz = rate_hz;
  o.imperfections = imp;
  return Simulator::Create(o).value();
}

struct Moments {
  double mean = 0.0, variance = 0.0;
  std::size_t n = 0;
};
Moments MomentsOf(const std::vector<double>& x) {
  Moments m;
  m.n = x.size();
  for (double v : x) m.mean += v;
  m.mean /= static_cast<double>(m.n);
  for (double v : x) m.variance += (v - m.mean) * (v - m.mean);
  m.variance /= static_cast<double>(m.n - 1);
  return m;
}

// Relative standard error of a variance estimate from n samples of an AR(1) process with
// coefficient phi: sqrt(2/n · (1 + phi²)/(1 − phi²)) (for white noise, phi = 0: sqrt(2/n)).
double VarianceRelativeError(std::size_t n, double phi) {
  return std::sqrt(2.0 / static_cast<double>(n) * (1.0 + phi * phi) / (1.0 - phi * phi));
}

void CheckNoiseAtRate(double rate_hz) {
  Imperfections imp = Imperfections::Ideal();
  imp.noise = true;
  imp.filters = true;
  auto sim = StaticRun(200.0, rate_hz, imp);
  std::vector<double> ax, gy;
  Sample s;
  while (sim.Next(&s)) {
    ax.push_back(s.accel[0].x());
    gy.push_back(s.gyro);
  }
  const auto& a = sim.spec().accel[0];
  const auto& g = sim.spec().gyro;
  const double dt = 1.0 / rate_hz;
  // Accelerometer x in volts: (Sxx n_x + Sxy n_y), n of rms D sqrt(pi fc / 2) per axis.
  const double accel_rms_g = a.noise_density_g_per_rt_hz * std::sqrt(kPi * a.cutoff_hz / 2.0);
  const double sxx = a.sensitivity_v_per_g(0, 0), sxy = a.sensitivity_v_per_g(0, 1);
  const double accel_var = (sxx * sxx + sxy * sxy) * accel_rms_g * accel_rms_g;
  const Moments ma = MomentsOf(ax);
  const double phi_a = std::exp(-2.0 * kPi * a.cutoff_hz * dt);
  EXPECT_NEAR(ma.variance / accel_var, 1.0, kSigmas * VarianceRelativeError(ma.n, phi_a))
      << "accelerometer noise at " << rate_hz << " Hz";
  const double gyro_rms = g.noise_density_rad_s_per_rt_hz * std::sqrt(kPi * g.cutoff_hz / 2.0);
  const double gyro_var = std::pow(g.sensitivity_v_per_rad_s * gyro_rms, 2);
  const Moments mg = MomentsOf(gy);
  const double phi_g = std::exp(-2.0 * kPi * g.cutoff_hz * dt);
  EXPECT_NEAR(mg.variance / gyro_var, 1.0, kSigmas * VarianceRelativeError(mg.n, phi_g))
      << "gyro noise at " << rate_hz << " Hz";
  // The datasheet figures of scenarios.md: 2.2 mg and 0.45 °/s rms.
  EXPECT_NEAR(accel_rms_g, 2.2e-3, 0.02e-3);
  EXPECT_NEAR(gyro_rms / kDegToRad, 0.448, 0.002);
}

TEST(SensorNoise, RmsMatchesTheAnalogueOnePoleAtAnyRate) {
  CheckNoiseAtRate(1000.0);
  CheckNoiseAtRate(500.0);
  CheckNoiseAtRate(2000.0);
}

TEST(SensorNoise, NoisyScenarioTriplesTheNoise) {
  ScenarioOptions o;
  o.name = "noisy";
  o.seed = 5;
  Imperfections imp = Imperfections::Ideal();
  imp.noise = imp.filters = true;
  imp.noise_scale = 3.0;
  auto sim = StaticRun(60.0, 1000.0, imp);
  std::vector<double> gy;
  Sample s;
  while (sim.Next(&s)) gy.push_back(s.gyro);
  const auto& g = sim.spec().gyro;
  const double rms = 3.0 * g.noise_density_rad_s_per_rt_hz * std::sqrt(kPi * g.cutoff_hz / 2.0);
  const Moments m = MomentsOf(gy);
  const double phi = std::exp(-2.0 * kPi * g.cutoff_hz / 1000.0);
  EXPECT_NEAR(m.variance / std::pow(g.sensitivity_v_per_rad_s * rms, 2), 1.0,
              kSigmas * VarianceRelativeError(m.n, phi));
  // And BuildScenario("noisy") sets that scale itself.
  auto noisy = Simulator::Create(o).value();
  EXPECT_EQ(noisy.spec().imperfections.noise_scale, 3.0);
}

TEST(SensorNoise, PeriodicGyroErrorIsThereWithItsAmplitude) {
  Imperfections imp = Imperfections::Ideal();
  imp.noise = imp.filters = imp.periodic = true;
  constexpr double kDuration = 200.0, kRate = 1000.0;
  auto sim = StaticRun(kDuration, kRate, imp);
  const auto& g = sim.spec().gyro;
  const double w = 2.0 * kPi * g.periodic_hz;
  double cs = 0.0, sn = 0.0;
  std::size_t n = 0;
  Sample s;
  while (sim.Next(&s)) {
    const double rate = (s.gyro - g.offset_v) / g.sensitivity_v_per_rad_s;
    cs += rate * std::cos(w * s.t_s);
    sn += rate * std::sin(w * s.t_s);
    ++n;
  }
  const double a = 2.0 * sn / n, b = 2.0 * cs / n;  // rate ≈ a sin + b cos
  const double amplitude = std::hypot(a, b);
  // Each quadrature coefficient of white noise of one-sided density D over T has sd D/sqrt(T).
  const double coeff_sd = g.noise_density_rad_s_per_rt_hz / std::sqrt(kDuration);
  EXPECT_NEAR(amplitude, g.periodic_amplitude_rad_s, kSigmas * coeff_sd);
  EXPECT_NEAR(std::atan2(b, a), std::remainder(g.periodic_phase_rad, 2 * kPi),
              kSigmas * coeff_sd / g.periodic_amplitude_rad_s);
  EXPECT_GT(g.periodic_amplitude_rad_s, 0.04 * kDegToRad);
  EXPECT_LT(g.periodic_amplitude_rad_s, 0.06 * kDegToRad);
}

TEST(SensorNoise, AdcOutputsAreMultiplesOfTheLsb) {
  // Integer codes times the LSB: v / lsb is an integer to within rounding (1e-9 of a code).
  constexpr double kCodeTolerance = 1e-9;
  ScenarioOptions o;
  o.name = "thesis";
  o.seed = 8;
  o.duration_s = 20.0;
  auto sim = Simulator::Create(o).value();
  const double lsb = sim.spec().adc.lsb_v();
  EXPECT_NEAR(lsb, 20.0 / 16384.0, 1e-15);
  Sample s;
  std::size_t distinct_steps = 0;
  double last = std::nan("");
  while (sim.Next(&s)) {
    for (double v : {s.accel[0].x(), s.accel[0].y(), s.accel[1].x(), s.accel[1].y(), s.gyro}) {
      ASSERT_NEAR(v / lsb, std::round(v / lsb), kCodeTolerance) << "t " << s.t_s;
    }
    if (s.gyro != last) ++distinct_steps;
    last = s.gyro;
  }
  EXPECT_GT(distinct_steps, 100u) << "the gyro must actually change";
}

TEST(SensorNoise, ArmaGyroNoiseHasTheStatsmodelsAutocovariance) {
  std::ifstream in(std::string(ACCELPOS_SOURCE_DIR) + "/tests/data/reference/sim_arma_acovf.json");
  ASSERT_TRUE(in.good());
  const nlohmann::json ref = nlohmann::json::parse(in);
  for (const auto& m : ref["models"]) {
    ArmaModel model;
    model.p = m["p"];
    model.q = m["q"];
    model.ar = m["ar"].get<std::vector<double>>();
    model.ma = m["ma"].get<std::vector<double>>();
    model.sigma2 = m["sigma2"];
    ScenarioOptions o;
    o.name = "gyro_static";
    o.seed = 17;
    o.duration_s = 400.0;
    o.rate_hz = 1000.0;
    o.ideal = true;
    o.gyro_arma = model;
    auto sim = Simulator::Create(o).value();
    const auto& g = sim.spec().gyro;
    std::vector<double> x;
    Sample s;
    while (sim.Next(&s)) x.push_back((s.gyro - g.offset_v) / g.sensitivity_v_per_rad_s);
    const auto gamma = m["acovf"].get<std::vector<double>>();
    const int lags = static_cast<int>(gamma.size());
    auto gamma_at = [&](int j) { return std::abs(j) < lags ? gamma[std::abs(j)] : 0.0; };
    const double n = static_cast<double>(x.size());
    for (int k = 0; k < lags; ++k) {
      double c = 0.0;
      for (std::size_t i = static_cast<std::size_t>(k); i < x.size(); ++i) c += x[i] * x[i - k];
      c /= n;
      // Bartlett: var(c_k) ≈ (1/n) Σ_j (γ_j² + γ_{j+k} γ_{j−k}), truncated where γ ≈ 0.
      double v = 0.0;
      for (int j = -3 * lags; j <= 3 * lags; ++j) {
        v += gamma_at(j) * gamma_at(j) + gamma_at(j + k) * gamma_at(j - k);
      }
      EXPECT_NEAR(c, gamma[k], kSigmas * std::sqrt(v / n)) << m["name"] << " lag " << k;
    }
  }
}

}  // namespace
}  // namespace accelpos::sim
