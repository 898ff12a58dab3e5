#include "core/filter/complementary_filter.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/noise/allan.h"
#include "core/noise/arma_fit.h"
#include "core/sim/rng.h"
#include "tests/core/filter/filter_testing.h"

namespace accelpos::filter {
namespace {

using testing::Arma21;
using testing::RunScenario;

// x_n = Σ a_i x_{n−i} + e_n + Σ b_j e_{n−j}, after a burn-in.
std::vector<double> SimulateArma(const ArmaModel& m, int n, std::uint64_t seed) {
  sim::SimRng rng(seed);
  std::vector<double> x(n + 500, 0.0), e(n + 500, 0.0);
  const double sd = std::sqrt(m.sigma2);
  for (int i = 0; i < n + 500; ++i) {
    e[i] = sd * rng.Gaussian();
    double v = e[i];
    for (int k = 0; k < m.p; ++k) v += i > k ? m.ar[k] * x[i - 1 - k] : 0.0;
    for (int k = 0; k < m.q; ++k) v += i > k ? m.ma[k] * e[i - 1 - k] : 0.0;
    x[i] = v;
  }
  return std::vector<double>(x.begin() + 500, x.end());
}

double Rms(const Eigen::VectorXd& v) { return std::sqrt(v.squaredNorm() / v.size()); }

TEST(HfKalman, LargeQPassesEverything) {
  HfModelOptions o;
  o.arma = Arma21();
  o.q_s = 1e6;  // ≫ σ² = 1e-4
  o.measurement_variance = 1e-10;
  auto k = HfKalmanFilter::Create(o);
  ASSERT_TRUE(k.ok()) << k.status().ToString();
  const auto y = SimulateArma(o.arma, 5000, 1);
  double max_err = 0.0, max_y = 0.0;
  for (double v : y) {
    max_err = std::max(max_err, std::abs(k->Process(v) - v));
    max_y = std::max(max_y, std::abs(v));
  }
  // With q_s/σ² = 1e10 the gain of s is 1 − O(σ²/q_s): the output is the input up to the
  // ARMA prediction, weighted by ~1e-10.
  constexpr double kPassRelTol = 1e-6;
  EXPECT_LT(max_err, kPassRelTol * max_y);
}

TEST(HfKalman, TinyQRemovesEverything) {
  HfModelOptions o;
  o.arma = Arma21();
  o.q_s = 1e-20;  // ≪ σ²
  o.measurement_variance = 1e-10;
  auto k = HfKalmanFilter::Create(o);
  ASSERT_TRUE(k.ok());
  EXPECT_TRUE(k->summary().converged);
  const auto y = SimulateArma(o.arma, 20000, 2);
  double max_out = 0.0, max_y = 0.0;
  for (double v : y) {
    max_out = std::max(max_out, std::abs(k->Process(v)));
    max_y = std::max(max_y, std::abs(v));
  }
  // Steady-state gain ≈ sqrt(q_s/var) ≈ 1e-8: the output is ~1e-8 of the input.
  constexpr double kRemoveRelTol = 1e-6;
  EXPECT_LT(max_out, kRemoveRelTol * max_y);
}

TEST(HfKalman, WienerBeatsKalmanAndBothBeatRaw) {
  // s: a random walk of variance q per sample; v: ARMA(2,1). The non-causal Wiener filter is
  // the smoother of the same model, so its error is below the causal filter's.
  const ArmaModel arma = Arma21();
  const double q = 1e-6;
  const int n = 1 << 15;
  const auto v = SimulateArma(arma, n, 3);
  sim::SimRng rng(4);
  Eigen::VectorXd s(n), y(n);
  double walk = 0.0;
  for (int i = 0; i < n; ++i) {
    walk += std::sqrt(q) * rng.Gaussian();
    s(i) = walk;
    y(i) = walk + v[i];
  }
  HfModelOptions o;
  o.arma = arma;
  o.q_s = q;
  o.measurement_variance = 1e-12;
  auto k = HfKalmanFilter::Create(o);
  ASSERT_TRUE(k.ok());
  Eigen::VectorXd kal(n);
  for (int i = 0; i < n; ++i) kal(i) = k->Process(y(i));
  auto w = HfWiener(y, o);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  // Skip the edges (start-up of the filter, padding of the FFT).
  const int a = 1000, len = n - 2000;
  const double raw = Rms(y.segment(a, len) - s.segment(a, len));
  const double err_k = Rms(kal.segment(a, len) - s.segment(a, len));
  const double err_w = Rms(w->segment(a, len) - s.segment(a, len));
  EXPECT_LT(err_k, raw);
  EXPECT_LT(err_w, err_k);
}

TEST(ComplementaryFilter, StreamingMatchesBatchInterior) {
  ComplementaryFilterOptions o;
  o.sample_rate_hz = 1000.0;
  o.sg_window = 101;
  o.notch = false;  // batch's band-stop is zero-phase, streaming's causal
  o.arma = Arma21();
  o.hf_remove_mean = false;
  const auto x = SimulateArma(*o.arma, 3000, 5);
  Eigen::VectorXd xv = Eigen::Map<const Eigen::VectorXd>(x.data(), x.size());
  auto batch = ComplementaryFilterBatch(xv, o);
  auto stream = StreamingComplementaryFilter::Create(o);
  ASSERT_TRUE(batch.ok() && stream.ok());
  EXPECT_EQ(stream->latency_samples(), 50);
  // Rounding of the SG sums (different summation order) propagated through the Kalman
  // filter, whose gain is < 1: ≤ 1e-12 of the signal.
  constexpr double kStreamVsBatchTol = 1e-12;
  int outputs = 0;
  ComplementaryFilterSample out;
  for (int i = 0; i < static_cast<int>(x.size()); ++i) {
    if (!stream->Push(x[i], &out)) continue;
    const int j = i - stream->latency_samples();
    ++outputs;
    EXPECT_NEAR(out.lf_rad_s, batch->lf_rad_s(j), kStreamVsBatchTol);
    EXPECT_NEAR(out.alpha_rad_s2, batch->alpha_rad_s2(j), kStreamVsBatchTol * 1e3);
    // The Kalman filter starts from the first streaming HF sample (j = 50) and the batch one
    // from j = 0: compare after its memory (|F| < 1) has forgotten the difference.
    if (j > 1000) {
      EXPECT_NEAR(out.omega_rad_s, batch->omega_rad_s(j), 1e-9);
    }
  }
  EXPECT_EQ(outputs, static_cast<int>(x.size()) - 100);
}

TEST(ComplementaryFilter, StagesSwitchable) {
  ComplementaryFilterOptions o;
  o.sg_window = 51;
  o.notch = false;
  o.offset_correction = false;
  o.hf_method = HfMethod::kPass;
  const auto x = SimulateArma(Arma21(), 2000, 6);
  Eigen::VectorXd xv = Eigen::Map<const Eigen::VectorXd>(x.data(), x.size());
  o.hf_remove_mean = false;
  auto pass = ComplementaryFilterBatch(xv, o);
  ASSERT_TRUE(pass.ok());
  constexpr double kIdentityTol = 1e-14;  // LF + (x − LF) in double
  EXPECT_LT((pass->omega_rad_s - xv).cwiseAbs().maxCoeff(), kIdentityTol);
  o.hf_method = HfMethod::kDrop;
  auto drop = ComplementaryFilterBatch(xv, o);
  ASSERT_TRUE(drop.ok());
  EXPECT_LT((drop->omega_rad_s - drop->lf_rad_s).cwiseAbs().maxCoeff(), kIdentityTol);
  // A fresh offset is subtracted from the output (LF) from its index on.
  o.offset_correction = true;
  auto off = ComplementaryFilterBatch(xv, o, {{1000, 0.25}});
  ASSERT_TRUE(off.ok());
  EXPECT_NEAR(off->omega_rad_s(999), drop->omega_rad_s(999), kIdentityTol);
  EXPECT_NEAR(off->omega_rad_s(1000), drop->omega_rad_s(1000) - 0.25, kIdentityTol);
  // Kalman/Wiener without a model, Wiener streaming: refused.
  o.hf_method = HfMethod::kKalman;
  EXPECT_FALSE(o.Validate().ok());
  o.arma = Arma21();
  o.hf_method = HfMethod::kWiener;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_FALSE(StreamingComplementaryFilter::Create(o).ok());
}

TEST(ComplementaryFilter, OptionsFromCalibration) {
  GyroCalibration g;
  GyroFilterSettings f;
  f.sg_order = 3;
  f.sg_window = 201;
  f.notch_hz = 2.4;
  f.notch_bandwidth_hz = 0.4;
  f.hf_q = 1e-9;
  g.filter = f;
  GyroNoiseModel nm;
  nm.arma = Arma21();
  nm.notch_hz = 2.6;
  g.noise_model = nm;
  const auto o = ComplementaryFilterOptions::FromCalibration(g, 500.0);
  EXPECT_EQ(o.sg_order, 3);
  EXPECT_EQ(o.sg_window, 201);
  EXPECT_TRUE(o.notch);
  EXPECT_DOUBLE_EQ(o.notch_hz, 2.4);  // gyro.filter wins over the noise model
  EXPECT_DOUBLE_EQ(o.EffectiveHfQ(), 1e-9);
  EXPECT_EQ(o.hf_method, HfMethod::kKalman);
  EXPECT_EQ(o.latency_samples(), 100);
  EXPECT_TRUE(o.Validate().ok());
}

// ---- Validation on simulated data (positioning-math.md §8) ----

// The HF noise model as a user would have it: ARMA fitted on the HF part of static data.
ArmaModel FitHfModel(const Eigen::VectorXd& static_omega, const ComplementaryFilterOptions& o) {
  ComplementaryFilterOptions split = o;
  split.hf_method = HfMethod::kPass;
  split.notch = false;
  auto r = ComplementaryFilterBatch(static_omega, split);
  EXPECT_TRUE(r.ok());
  std::vector<double> hf(r->hf_rad_s.data(), r->hf_rad_s.data() + r->hf_rad_s.size());
  auto fit = noise::FitArma(hf, 2, 1, noise::ArmaFitOptions{});
  EXPECT_TRUE(fit.ok()) << fit.status().ToString();
  return fit->model;
}

Eigen::VectorXd Gyro(const Recording& rec) {
  Eigen::VectorXd v(rec.samples.size());
  for (std::size_t i = 0; i < rec.samples.size(); ++i) v(i) = rec.samples[i].gyro;
  return v;
}

TEST(ComplementaryFilterValidation, StaticAdevBelowOriginalAtShortTau) {
  const auto sim = RunScenario("gyro_static", 3, RawUnits::kSi, 120.0);
  const double rate = sim.truth.at("rate_hz");
  const Eigen::VectorXd omega = Gyro(sim.recording);
  ComplementaryFilterOptions o;
  o.sample_rate_hz = rate;
  o.sg_window = 151;  // 0.3 s at 500 Hz, the seed's 301 at 1 kHz
  o.arma = FitHfModel(omega.head(static_cast<Eigen::Index>(20 * rate)), o);
  // Streaming (the deployed path).
  auto f = StreamingComplementaryFilter::Create(o);
  ASSERT_TRUE(f.ok()) << f.status().ToString();
  std::vector<double> filtered, original;
  ComplementaryFilterSample out;
  for (Eigen::Index i = 0; i < omega.size(); ++i) {
    if (f->Push(omega(i), &out)) {
      filtered.push_back(out.omega_rad_s);
      original.push_back(omega(i - f->latency_samples()));
    }
  }
  noise::AllanOptions ao;
  ao.tau0_s = 1.0 / rate;
  auto a0 = noise::ComputeAllan(original, ao);
  auto a1 = noise::ComputeAllan(filtered, ao);
  ASSERT_TRUE(a0.ok() && a1.ok());
  int checked = 0;
  for (std::size_t i = 0; i < a0->points.size(); ++i) {
    if (a0->points[i].tau_s > 0.1) break;  // "short τ": below the SG window
    EXPECT_LT(a1->points[i].adev, a0->points[i].adev) << "tau " << a0->points[i].tau_s;
    ++checked;
  }
  EXPECT_GE(checked, 5);
}

TEST(ComplementaryFilterValidation, ThesisFilteredCloserToTruthAndLfPreserved) {
  const auto sim_out = RunScenario("thesis", 5, RawUnits::kSi);
  auto simulator = sim::Simulator::Create([] {
    sim::ScenarioOptions s;
    s.name = "thesis";
    s.seed = 5;
    s.units = RawUnits::kSi;
    return s;
  }());
  ASSERT_TRUE(simulator.ok());
  const auto& rec = sim_out.recording;
  const double rate = sim_out.truth.at("rate_hz");
  const Eigen::VectorXd omega = Gyro(rec);
  Eigen::VectorXd truth(omega.size());
  for (Eigen::Index i = 0; i < omega.size(); ++i) {
    truth(i) = simulator->TrueMotion(rec.samples[i].t_s).omega_rad_s;
  }
  ComplementaryFilterOptions o;
  o.sample_rate_hz = rate;
  // The noise model from the first static hold (the scenarios start with 2.5-4 s static).
  o.arma = FitHfModel(omega.head(static_cast<Eigen::Index>(2.4 * rate)), o);
  auto r = ComplementaryFilterBatch(omega, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const Eigen::Index a = 1000, len = omega.size() - 2000;  // SG edges excluded
  const double raw_err = Rms(omega.segment(a, len) - truth.segment(a, len));
  const double filt_err = Rms(r->omega_rad_s.segment(a, len) - truth.segment(a, len));
  EXPECT_LT(filt_err, raw_err);
  // LF content: both through the same zero-phase 2 Hz low-pass (the motion is 0.2-1 Hz).
  signal::ButterworthOptions lp;
  lp.band = signal::FilterBand::kLowPass;
  lp.order = 4;
  lp.cutoff_hz = 2.0;
  lp.sample_rate_hz = rate;
  auto d = signal::DesignButterworth(lp);
  ASSERT_TRUE(d.ok());
  auto lf_f = signal::SosFiltFilt(d->sections, r->omega_rad_s);
  auto lf_t = signal::SosFiltFilt(d->sections, truth);
  ASSERT_TRUE(lf_f.ok() && lf_t.ok());
  const double lf_err = Rms(lf_f->segment(a, len) - lf_t->segment(a, len));
  const double lf_rms = Rms(lf_t->segment(a, len));
  // The gyro's own 80 Hz pole delays by ~2 ms: at 1 Hz that is 1.3 % of the rate; the SG
  // (order 4, 301) passes 1 Hz with |H| − 1 < 1e-3 and the band-stop (2.25-2.75 Hz) leaves
  // < 1 % at 1 Hz. 3 % of the LF rms bounds the three.
  constexpr double kLfRelTol = 0.03;
  EXPECT_LT(lf_err, kLfRelTol * lf_rms) << "lf_err " << lf_err << " rms " << lf_rms;
  RecordProperty("raw_err", std::to_string(raw_err));
  RecordProperty("filtered_err", std::to_string(filt_err));
}

}  // namespace
}  // namespace accelpos::filter
