// rts: the RTS smoother over the augmented EKF (rts_smoother.h).
#include "core/positioning/rts_smoother.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include "core/positioning/ekf_augmented.h"
#include "core/session/solve_methods.h"
#include "core/sim/simulator.h"
#include "tests/core/positioning/engines_testing.h"

namespace accelpos::positioning {
namespace {

using testing::ExactInputOptions;
using testing::MakeExactInputs;

double RelativeError(const Vec2& estimate, const Vec2& truth) {
  return (estimate - truth).norm() / truth.norm();
}

// Noise-free inputs: the filter's R is tiny and every sample fits the model exactly, so what is
// left is the filter's convergence and rounding (measured 1.9e-10 with the plain pass, 3.8e-11
// after one Gauss–Newton pass, 40 s of thesis); 1e-6 relative is the bound engines_test.cc
// holds the streaming EKFs to on the same inputs.
constexpr double kExactRelativeTolerance = 1e-6;

TEST(RtsSmoother, RecoversTheGeometryFromNoiseFreeInputs) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  for (int iterations : {0, 1, 2}) {
    SCOPED_TRACE(iterations);
    RtsSmootherOptions so;
    so.gauss_newton_iterations = iterations;
    auto res = SmoothEngineSamples(in.samples, eo, so);
    ASSERT_TRUE(res.ok()) << res.status().ToString();
    EXPECT_EQ(res->summary.passes, 1 + iterations);
    EXPECT_LT(RelativeError(res->estimate.l_in_a1, in.l_true), kExactRelativeTolerance);
    EXPECT_LT(RelativeError(res->estimate.r_in_a1, in.r_true), kExactRelativeTolerance);
  }
}

struct Rms {
  double omega = 0.0, alpha = 0.0, psi = 0.0;
};
Rms RmsError(const std::vector<Vec8>& x, const std::vector<EngineSample>& truth) {
  Rms r;
  for (size_t k = 0; k < x.size(); ++k) {
    r.omega += std::pow(x[k][0] - truth[k].omega_rad_s, 2);
    r.alpha += std::pow(x[k][1] - truth[k].alpha_rad_s2, 2);
    r.psi += std::pow(x[k][6] - truth[k].psi_rad, 2);
  }
  const double n = static_cast<double>(x.size());
  return {std::sqrt(r.omega / n), std::sqrt(r.alpha / n), std::sqrt(r.psi / n)};
}

// Fixed noise seed 7, 40 s of thesis, accelerometers 0.02 m/s² and gyro 0.005 rad/s white.
// Measured RMS errors against the simulator's kinematics (omega rad/s, alpha rad/s², psi rad):
//   forward EKF (pass 1, filtered)     0.0310  2.98    0.0088
//   plain RTS (pass 1, smoothed)       0.0114  2.03    0.0070
//   + 1 Gauss–Newton pass, smoothed    0.00042 0.0199  0.00010
// (the forward EKF's error is dominated by its warm-up, where |r| ≈ 0 and psi is an input; the
// relinearised pass has no warm-up). With the fixed q_jerk of 2000 (before JerkTracker): NIS
// mean 70.9 → 3.95; r, l: l 6.5e-4 → 4.5e-4 relative,
// r 1.8e-4 both: on r, l the iteration is within the noise (the constants' estimate is the
// final filtered one in both passes, rts_smoother.h).
TEST(RtsSmoother, SmoothedKinematicsBeatTheForwardFilterOnNoisyInputs) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  o.sigma_accel_mps2 = 0.02;
  o.sigma_gyro_rad_s = 0.005;
  o.noise_seed = 7;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(o.sigma_accel_mps2, o.sigma_gyro_rad_s);
  Rms smoothed[2];
  for (int iterations : {0, 1}) {
    SCOPED_TRACE(iterations);
    RtsSmootherOptions so;
    so.keep_trajectory = true;
    so.gauss_newton_iterations = iterations;
    auto res = SmoothEngineSamples(in.samples, eo, so);
    ASSERT_TRUE(res.ok()) << res.status().ToString();
    ASSERT_EQ(res->trajectory.smoothed.size(), in.samples.size());
    const Rms f = RmsError(res->trajectory.ekf_filtered, in.samples);
    const Rms s = RmsError(res->trajectory.smoothed, in.samples);
    std::printf(
        "gauss-newton %d: RMS filtered omega %.4g alpha %.4g psi %.4g; smoothed %.4g "
        "%.4g %.4g\n",
        iterations, f.omega, f.alpha, f.psi, s.omega, s.alpha, s.psi);
    EXPECT_LT(s.omega, f.omega);
    EXPECT_LT(s.alpha, f.alpha);
    EXPECT_LT(s.psi, f.psi);
    smoothed[iterations] = s;
  }
  // The iteration is kept because it helps: every kinematic error drops.
  EXPECT_LT(smoothed[1].omega, smoothed[0].omega);
  EXPECT_LT(smoothed[1].alpha, smoothed[0].alpha);
  EXPECT_LT(smoothed[1].psi, smoothed[0].psi);
}

// --- The covariance correction for what the white-noise model misses ---

// Adds AR(1) noise of marginal sd `sigma` and lag-1 correlation `rho` to both accelerometers'
// axes: integrated autocorrelation time (1 + rho) / (1 − rho).
void AddAr1AccelNoise(double sigma, double rho, std::uint64_t seed,
                      std::vector<EngineSample>* samples) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const double innovation_sd = sigma * std::sqrt(1.0 - rho * rho);
  Vec4 e(sigma * unit(rng), sigma * unit(rng), sigma * unit(rng), sigma * unit(rng));
  for (EngineSample& s : *samples) {
    for (int i = 0; i < 4; ++i) e[i] = rho * e[i] + innovation_sd * unit(rng);
    s.f1_in_a1 += e.head<2>();
    s.f2_in_a1 += e.tail<2>();
  }
}

Result<RtsSmootherResult> SmoothWithCorrection(const std::vector<EngineSample>& samples,
                                               const EkfAugmentedOptions& eo, int max_lag) {
  RtsSmootherOptions so;
  so.residual_max_lag = max_lag;
  return SmoothEngineSamples(samples, eo, so);
}

// Two smoother windows at 1 kHz, as SolveRts takes.
constexpr int kResidualMaxLag = 602;

// White measurement noise exactly as R says: the correction must leave P alone. The smoothed
// residuals' mean square is ≈ 1 − (fitted dof)/n < 1 (so max(1, ·) = 1), and their sample
// autocorrelations are ≈ N(0, 1/n), n = 40 000: the sum up to the first non-positive one is a
// few hundredths; 1.2 allows that several times over and is far below any real correlation.
TEST(RtsSmoother, ResidualCorrectionLeavesWhiteNoiseAlone) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  o.sigma_accel_mps2 = 0.02;
  o.sigma_gyro_rad_s = 0.005;
  o.noise_seed = 11;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(o.sigma_accel_mps2, o.sigma_gyro_rad_s);
  auto plain = SmoothWithCorrection(in.samples, eo, 0);
  auto corrected = SmoothWithCorrection(in.samples, eo, kResidualMaxLag);
  ASSERT_TRUE(plain.ok() && corrected.ok());
  const RtsSmootherSummary& m = corrected->summary;
  std::printf("white noise: inflation r %.4f, l %.4f\n", m.inflation_r, m.inflation_l);
  EXPECT_GE(m.inflation_r, 1.0);
  EXPECT_GE(m.inflation_l, 1.0);
  EXPECT_LT(m.inflation_r, 1.2);
  EXPECT_LT(m.inflation_l, 1.2);
  EXPECT_EQ(plain->summary.inflation_r, 1.0);
  // The estimate is the same; only its covariance is corrected.
  EXPECT_EQ(plain->x_final, corrected->x_final);
}

// AR(1) accelerometer noise with rho = 0.9 (tau = 19) but the R of white noise of the same
// variance: the filter's P is too small by at least tau, and the correction must say so.
// l is fed by the difference channels, whose innovations carry the noise nearly unfiltered
// (omega, alpha are pinned by the gyro and l is constant): their factor is tau, estimated
// from n = 40 000 innovations whose truncated autocorrelation sum (lag ≈ 40) has a relative
// sd of about sqrt(2 · 40 / (n / tau)) ≈ 20 %; ±30 % holds that. r is fed by the sum
// channels, where the psi state also follows the slow noise and the innovations are
// correlated beyond the noise itself: at least 0.7 tau (measured 63).
TEST(RtsSmoother, ResidualCorrectionMeasuresColouredNoise) {
  ExactInputOptions o;
  o.duration_s = 40.0;
  o.sigma_gyro_rad_s = 0.005;
  o.noise_seed = 12;
  auto in = MakeExactInputs(o);
  constexpr double kSigma = 0.02, kRho = 0.9;
  AddAr1AccelNoise(kSigma, kRho, 13, &in.samples);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(kSigma, o.sigma_gyro_rad_s);
  auto plain = SmoothWithCorrection(in.samples, eo, 0);
  auto corrected = SmoothWithCorrection(in.samples, eo, kResidualMaxLag);
  ASSERT_TRUE(plain.ok() && corrected.ok());
  const RtsSmootherSummary& m = corrected->summary;
  const double tau = (1.0 + kRho) / (1.0 - kRho);
  std::printf("AR(1) rho %.2f (tau %.1f): inflation r %.2f, l %.2f\n", kRho, tau, m.inflation_r,
              m.inflation_l);
  EXPECT_NEAR(m.inflation_l, tau, 0.3 * tau);
  EXPECT_GT(m.inflation_r, 0.7 * tau);
  // cov_rl = D P D, D = diag(sqrt f_r, sqrt f_r, sqrt f_l, sqrt f_l).
  const Mat4& p = plain->estimate.cov_rl;
  const Mat4& c = corrected->estimate.cov_rl;
  EXPECT_NEAR(c(0, 0), m.inflation_r * p(0, 0), 1e-12 * c(0, 0));
  EXPECT_NEAR(c(3, 3), m.inflation_l * p(3, 3), 1e-12 * c(3, 3));
  EXPECT_NEAR(c(0, 2), std::sqrt(m.inflation_r * m.inflation_l) * p(0, 2),
              1e-12 * std::abs(c(0, 0) + c(2, 2)));
  EXPECT_EQ(plain->x_final, corrected->x_final);
}

// Monte Carlo (positioning-math.md §12's NEES) over kNeesRuns recordings of 20 s with the
// AR(1) noise above: the average NEES of r and of l (2 dof each; 2 when consistent) with the
// filter's own P and with the corrected one. Measured (seeds 100–109): r 7.1e3 -> 37, l 1.0e3
// -> 7.9; with white noise instead (20 runs, seeds 100–119) the plain P is as far off (r
// 5.4e3, l 680: at 20 s the errors are the bilinear model's linearisation bias,
// ekf_augmented.h) and the correction takes it to 256, 24. So the corrected covariance is still too
// small, but by 2–4x in sd instead of 20–80x: the test holds the gain (at least 5x in NEES) and the
// direction (never below 2, which would mean the correction overshoots into a covariance larger
// than the scatter).
constexpr int kNeesRuns = 10;
TEST(RtsSmoother, ResidualCorrectionBringsTheNeesTowardsConsistency) {
  double nees_plain[2] = {0.0, 0.0}, nees_corrected[2] = {0.0, 0.0};
  for (int run = 0; run < kNeesRuns; ++run) {
    ExactInputOptions o;
    o.duration_s = 20.0;
    o.sigma_gyro_rad_s = 0.005;
    o.noise_seed = 100 + static_cast<std::uint64_t>(run);
    auto in = MakeExactInputs(o);
    AddAr1AccelNoise(0.02, 0.9, 200 + static_cast<std::uint64_t>(run), &in.samples);
    EkfAugmentedOptions eo;
    eo.r = testing::WhiteNoiseR(0.02, o.sigma_gyro_rad_s);
    auto plain = SmoothWithCorrection(in.samples, eo, 0);
    auto corrected = SmoothWithCorrection(in.samples, eo, kResidualMaxLag);
    ASSERT_TRUE(plain.ok() && corrected.ok());
    const Vec4 truth(in.r_true.x(), in.r_true.y(), in.l_true.x(), in.l_true.y());
    const Vec4 e = corrected->x_final.segment<4>(2) - truth;
    for (int b = 0; b < 2; ++b) {
      const Vec2 eb = e.segment<2>(2 * b);
      const Mat2 pp = plain->estimate.cov_rl.block<2, 2>(2 * b, 2 * b);
      const Mat2 pc = corrected->estimate.cov_rl.block<2, 2>(2 * b, 2 * b);
      nees_plain[b] += eb.dot(pp.ldlt().solve(eb)) / kNeesRuns;
      nees_corrected[b] += eb.dot(pc.ldlt().solve(eb)) / kNeesRuns;
    }
  }
  std::printf("average NEES (2 dof): r %.3g -> %.3g, l %.3g -> %.3g\n", nees_plain[0],
              nees_corrected[0], nees_plain[1], nees_corrected[1]);
  for (int b = 0; b < 2; ++b) {
    EXPECT_LT(nees_corrected[b], nees_plain[b] / 5.0);
    EXPECT_GT(nees_corrected[b], 2.0);
  }
}

// --- The backward recursion against a dense linear-Gaussian smoother ---

void PackUpper(const Mat8& p, double* out) {  // RtsStep's layout: upper triangle, row-major
  int k = 0;
  for (int i = 0; i < 8; ++i) {
    for (int j = i; j < 8; ++j) out[k++] = p(i, j);
  }
}
Mat8 UnpackUpper(const double* in) {
  Mat8 p;
  int k = 0;
  for (int i = 0; i < 8; ++i) {
    for (int j = i; j < 8; ++j) p(i, j) = p(j, i) = in[k++];
  }
  return p;
}

// The smoothed means and covariances of a linear-Gaussian model are those of the joint
// Gaussian of all states given all observations: with ≈ 50 unknowns of order 1 and a
// well-conditioned 18×18 innovation covariance, the two computations differ by rounding
// (≈ 1e-14 measured); 1e-9 leaves room for other compilers' contraction choices.
constexpr double kDenseAgreement = 1e-9;

TEST(RtsBackwardPass, MatchesTheDenseJointGaussianOnALinearModel) {
  constexpr int kSteps = 6;
  EkfAugmentedOptions o;
  o.q_jerk = 50.0;
  o.q_distance = 1e-3;  // every state noisy: the joint covariance is well conditioned
  o.q_bias = 1e-3;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal;  // test data only (not the simulator's noise)
  Eigen::Matrix<double, 3, 8> h;
  for (int i = 0; i < h.size(); ++i) h.data()[i] = normal(rng);
  const Eigen::Matrix3d r = Eigen::Vector3d(0.1, 0.2, 0.05).asDiagonal();
  const double dts[kSteps] = {0.0, 0.1, 0.05, 0.2, 0.1, 0.15};
  Vec8 m0;
  for (int i = 0; i < 8; ++i) m0[i] = normal(rng);
  Mat8 p0 = Mat8::Identity() * 0.5;
  p0(0, 1) = p0(1, 0) = 0.1;
  std::vector<Eigen::Vector3d> ys(kSteps);
  for (auto& y : ys) y = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));

  // Forward Kalman filter into RtsSteps.
  std::vector<RtsStep> steps(kSteps);
  Vec8 x = m0;
  Mat8 p = p0;
  for (int k = 0; k < kSteps; ++k) {
    if (k > 0) {
      const Mat8 f = EkfAugmented::Transition(dts[k]);
      x = f * x;
      p = f * p * f.transpose() + EkfAugmented::ProcessNoise(dts[k], o.q_jerk, o);
    }
    steps[k].dt_s = dts[k];
    for (int i = 0; i < 8; ++i) steps[k].x_prior[i] = x[i];
    PackUpper(p, steps[k].p_prior);
    const Eigen::Matrix3d sm = h * p * h.transpose() + r;
    const Eigen::Matrix<double, 8, 3> gain = p * h.transpose() * sm.inverse();
    x += gain * (ys[k] - h * x);
    p = (Mat8::Identity() - gain * h) * p;
    p = 0.5 * (p + p.transpose());
    for (int i = 0; i < 8; ++i) steps[k].x_post[i] = x[i];
    PackUpper(p, steps[k].p_post);
  }
  ASSERT_TRUE(RtsBackwardPass(&steps).ok());

  // Dense: the prior of the stacked states, then one conditioning on all observations.
  constexpr int n = 8 * kSteps;
  Eigen::VectorXd mu(n);
  Eigen::MatrixXd sigma = Eigen::MatrixXd::Zero(n, n);
  mu.segment<8>(0) = m0;
  sigma.block<8, 8>(0, 0) = p0;
  for (int k = 1; k < kSteps; ++k) {
    const Mat8 f = EkfAugmented::Transition(dts[k]);
    mu.segment<8>(8 * k) = f * mu.segment<8>(8 * (k - 1));
    for (int j = 0; j < k; ++j) {
      sigma.block<8, 8>(8 * j, 8 * k) = sigma.block<8, 8>(8 * j, 8 * (k - 1)) * f.transpose();
      sigma.block<8, 8>(8 * k, 8 * j) = sigma.block<8, 8>(8 * j, 8 * k).transpose();
    }
    sigma.block<8, 8>(8 * k, 8 * k) =
        f * sigma.block<8, 8>(8 * (k - 1), 8 * (k - 1)) * f.transpose() +
        EkfAugmented::ProcessNoise(dts[k], o.q_jerk, o);
  }
  Eigen::MatrixXd hb = Eigen::MatrixXd::Zero(3 * kSteps, n);
  Eigen::MatrixXd rb = Eigen::MatrixXd::Zero(3 * kSteps, 3 * kSteps);
  Eigen::VectorXd y(3 * kSteps);
  for (int k = 0; k < kSteps; ++k) {
    hb.block<3, 8>(3 * k, 8 * k) = h;
    rb.block<3, 3>(3 * k, 3 * k) = r;
    y.segment<3>(3 * k) = ys[k];
  }
  const Eigen::MatrixXd s = hb * sigma * hb.transpose() + rb;
  const Eigen::MatrixXd gain = sigma * hb.transpose() * s.inverse();
  const Eigen::VectorXd mean = mu + gain * (y - hb * mu);
  const Eigen::MatrixXd cov = sigma - gain * hb * sigma;
  for (int k = 0; k < kSteps; ++k) {
    SCOPED_TRACE(k);
    for (int i = 0; i < 8; ++i) EXPECT_NEAR(steps[k].x_post[i], mean[8 * k + i], kDenseAgreement);
    const Mat8 ps = UnpackUpper(steps[k].p_post);
    EXPECT_LT((ps - cov.block<8, 8>(8 * k, 8 * k)).cwiseAbs().maxCoeff(), kDenseAgreement);
  }
}

// PushWithPrior is Push plus a copy: the same arithmetic, so bit-identical states; its prior
// is F P Fᵀ + Q of the previous posterior up to the order of the additions (rounding ≈ 1e-16
// relative; 1e-12 relative to the largest entry is far below any real difference).
constexpr double kPriorRelativeAgreement = 1e-12;

TEST(EkfAugmented, PushWithPriorChangesNothingAndReturnsTheModelsPrediction) {
  ExactInputOptions o;
  o.duration_s = 20.0;
  o.sigma_accel_mps2 = 0.02;
  o.sigma_gyro_rad_s = 0.005;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(o.sigma_accel_mps2, o.sigma_gyro_rad_s);
  auto a = EkfAugmented::Create(eo);
  auto b = EkfAugmented::Create(eo);
  ASSERT_TRUE(a.ok() && b.ok());
  int checked = 0;
  bool saw_warm_start = false, saw_psi_input = false;
  for (const EngineSample& s : in.samples) {
    const Vec8 x_prev = b->state();
    const Mat8 p_prev = b->covariance();
    const EkfStepInfo ia = a->Push(s);
    EkfAugmentedPrior prior;
    const EkfStepInfo ib = b->PushWithPrior(s, &prior);
    ASSERT_TRUE((a->state().array() == b->state().array()).all());
    ASSERT_TRUE((a->covariance().array() == b->covariance().array()).all());
    ASSERT_EQ(ia.nis, ib.nis);
    saw_warm_start |= prior.warm_start_applied;
    saw_psi_input |= prior.psi_input;
    if (prior.first || prior.warm_start_applied || prior.psi_input) continue;
    const Mat8 f = EkfAugmented::Transition(prior.dt_s);
    const Mat8 p_pred =
        f * p_prev * f.transpose() + EkfAugmented::ProcessNoise(prior.dt_s, prior.q_jerk, eo);
    const double scale = p_pred.cwiseAbs().maxCoeff();
    ASSERT_LT((prior.p - p_pred).cwiseAbs().maxCoeff(), kPriorRelativeAgreement * scale);
    ASSERT_LT((prior.x - f * x_prev).cwiseAbs().maxCoeff(),
              kPriorRelativeAgreement * (1.0 + x_prev.cwiseAbs().maxCoeff()));
    ++checked;
  }
  EXPECT_TRUE(saw_warm_start);
  EXPECT_TRUE(saw_psi_input);
  EXPECT_GT(checked, 1000);
}

// --- Covariance and errors ---

TEST(RtsSmoother, CovariancesAreSymmetricPositiveDefinite) {
  ExactInputOptions o;
  o.duration_s = 30.0;
  o.sigma_accel_mps2 = 0.02;
  o.sigma_gyro_rad_s = 0.005;
  const auto in = MakeExactInputs(o);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(o.sigma_accel_mps2, o.sigma_gyro_rad_s);
  for (int iterations : {0, 1}) {
    SCOPED_TRACE(iterations);
    RtsSmootherOptions so;
    so.gauss_newton_iterations = iterations;
    auto res = SmoothEngineSamples(in.samples, eo, so);
    ASSERT_TRUE(res.ok()) << res.status().ToString();
    for (const Mat8* p : {&res->p_final, &res->p_first_smoothed}) {
      EXPECT_TRUE((p->array() == p->transpose().array()).all());
      const Eigen::SelfAdjointEigenSolver<Mat8> eig(*p);
      EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
    }
    const Eigen::SelfAdjointEigenSolver<Mat4> eig4(res->estimate.cov_rl);
    EXPECT_GT(eig4.eigenvalues().minCoeff(), 0.0);
  }
}

TEST(RtsSmoother, TooLittleDataIsAClearError) {
  ExactInputOptions o;
  o.duration_s = 10.0;  // the simulator's shortest positioning recording
  auto in = MakeExactInputs(o);
  in.samples.resize(10);
  EkfAugmentedOptions eo;
  eo.r = testing::WhiteNoiseR(1e-4, 1e-5);
  auto res = SmoothEngineSamples(in.samples, eo);
  ASSERT_FALSE(res.ok());
  EXPECT_EQ(res.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(res.status().message().find("10 engine samples"), std::string::npos)
      << res.status().message();

  // A recording that ends inside its initial static period (thesis: 2.5–4 s of it): the front
  // end's error, named as rts's.
  auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/false, 10.0);
  sim.recording.samples.resize(1500);  // 1.5 s at 1 kHz
  auto solved = SolveRts(sim.recording, sim.true_calibration);
  ASSERT_FALSE(solved.ok());
  EXPECT_EQ(solved.status().message().rfind("rts: ", 0), 0u) << solved.status().message();
}

// The whole chain as `accelpos solve --method rts` runs it (sensor model, front end, in-session
// refined calibration), thesis seed 1 (85 s). Measured worst relative errors: 0.72 % with the
// true and 0.68 % with the perturbed calibration (1.32 % and 1.35 % with the fixed q_jerk before
// JerkTracker; batch-ls: 0.18 %, 0.17 %), so 2 % guards against regressions of the smoother,
// not the 0.5 % target, which rts does not meet on every scenario.
constexpr double kThesisRegressionBound = 0.02;

TEST(RtsSmoother, SolvesTheSimulatedThesisThroughTheSessionDispatch) {
  const auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/false);
  for (const Calibration* cal : {&sim.true_calibration, &sim.perturbed_calibration}) {
    auto solved = session::SolveWithMethod(sim.recording, *cal, "rts");
    ASSERT_TRUE(solved.ok()) << solved.status().ToString();
    const PositioningResult& r = solved->result;
    EXPECT_EQ(r.method, "rts");
    double worst = 0.0;
    for (const auto& [key, estimate] : {std::pair{"distance_a1_a2_m", r.distance_a1_a2_m},
                                        std::pair{"distance_joint_a1_m", r.distance_joint_a1_m},
                                        std::pair{"distance_joint_a2_m", r.distance_joint_a2_m}}) {
      const double t = sim.truth[key].get<double>();
      worst = std::max(worst, std::abs(estimate - t) / t);
    }
    std::printf("rts thesis seed 1: worst %.4f; %s\n", worst, solved->message.c_str());
    EXPECT_LT(worst, kThesisRegressionBound);
    ASSERT_TRUE(r.sigma.distance_a1_a2_m.has_value());
    EXPECT_GT(*r.sigma.distance_a1_a2_m, 0.0);
    // The step, the sample and the four normalised innovations of the covariance correction.
    EXPECT_EQ(r.extra["bytes_per_sample"].get<std::size_t>(),
              sizeof(RtsStep) + sizeof(EngineSample) + 4 * sizeof(float));
    EXPECT_TRUE(r.converged);  // the forward filter converged on both (engine_runner_test)
  }
}

// The same recording cut at 16 s: ≈ 10 s of motion, not enough for the forward filter's 10 s
// stability window after its warm start. The filter's own smoothed covariance is small (it is
// the EKF's, ekf_augmented.h), so rts must not call that converged; with the innovations'
// correction the covariance is larger (measured: |A1A2|'s sigma 1.3x the 1 % bound), and the
// verdict is the same.
TEST(RtsSmoother, IsNotConvergedWhereTheForwardFilterIsNot) {
  const auto sim = testing::SimulateScenario("thesis", 1, /*ideal=*/false, 16.0);
  for (bool correct : {false, true}) {
    SCOPED_TRACE(correct);
    RtsSolveOptions options;
    options.correct_covariance = correct;
    auto solved = SolveRts(sim.recording, sim.true_calibration, options);
    ASSERT_TRUE(solved.ok()) << solved.status().ToString();
    const PositioningResult& r = solved->result;
    ASSERT_TRUE(r.sigma.distance_a1_a2_m.has_value());
    if (!correct) {
      EXPECT_LT(*r.sigma.distance_a1_a2_m, 0.01 * r.distance_a1_a2_m);
    }
    EXPECT_FALSE(r.converged) << solved->message;
  }
}

}  // namespace
}  // namespace accelpos::positioning
