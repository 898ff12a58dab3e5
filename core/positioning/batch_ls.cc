#include "core/positioning/batch_ls.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <fmt/format.h>
#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "core/common/eigen_types.h"
#include "core/common/sensor_model.h"
#include "core/io/recording_csv.h"
#include "core/signal/savitzky_golay.h"

namespace accelpos::positioning {
namespace {

// Huber IRLS for b_i = A_i x over rows stacked in pairs (x and y components of one sample).
// `eiv` is subtracted from the weighted normal matrix per unit weight (errors in variables).
struct LinearFit {
  Vec2 x = Vec2::Zero();
  Mat2 covariance = Mat2::Zero();
  int iterations = 0;
  double residual_rms = 0.0;
};

// tau_int = 1 + 2 Σ_k rho_k of the residual components, summed until rho first drops below 0
// (a standard truncation) or max_lag. Rows are in time order.
double IntegratedAutocorrelationTime(const std::vector<Mat2>& a, const std::vector<Vec2>& b,
                                     const Vec2& x, int max_lag) {
  const size_t n = a.size();
  std::vector<Vec2> e(n);
  for (size_t i = 0; i < n; ++i) e[i] = b[i] - a[i] * x;
  double c0 = 0.0;
  for (const Vec2& v : e) c0 += v.squaredNorm();
  if (!(c0 > 0.0)) return 1.0;
  double tau = 1.0;
  for (int k = 1; k <= max_lag && static_cast<size_t>(k) < n; ++k) {
    double ck = 0.0;
    for (size_t i = k; i < n; ++i) ck += e[i].dot(e[i - k]);
    const double rho = ck / c0;
    if (rho <= 0.0) break;
    tau += 2.0 * rho;
  }
  return tau;
}

LinearFit HuberFit(const std::vector<Mat2>& a, const std::vector<Vec2>& b, double eiv_variance,
                   double huber_k, int max_iterations, int max_lag) {
  const size_t n = a.size();
  std::vector<double> w(n, 1.0);
  LinearFit fit;
  std::vector<double> abs_res(n);
  for (int it = 0; it < max_iterations; ++it) {
    Mat2 ata = Mat2::Zero();
    Vec2 atb = Vec2::Zero();
    double wsum = 0.0;
    for (size_t i = 0; i < n; ++i) {
      ata.noalias() += w[i] * a[i].transpose() * a[i];
      atb.noalias() += w[i] * a[i].transpose() * b[i];
      wsum += w[i];
    }
    // Each sample contributes alpha noise to both diagonal entries once (x row: the ly
    // column, y row: the lx column); the off-diagonal noise terms cancel (−ω²·(−α) + α·(−ω²)).
    ata -= wsum * eiv_variance * Mat2::Identity();
    const Vec2 x = ata.ldlt().solve(atb);
    for (size_t i = 0; i < n; ++i) abs_res[i] = (b[i] - a[i] * x).norm() / std::sqrt(2.0);
    std::vector<double> sorted = abs_res;
    std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.end());
    const double scale = std::max(1.4826 * sorted[n / 2], 1e-12);  // MAD of the residuals
    double ss = 0.0, ws = 0.0;
    for (size_t i = 0; i < n; ++i) {
      const double u = abs_res[i] / scale;
      w[i] = u <= huber_k ? 1.0 : huber_k / u;
      ss += w[i] * abs_res[i] * abs_res[i];
      ws += w[i];
    }
    const bool done = it > 0 && (x - fit.x).norm() <= 1e-10 * std::max(1.0, x.norm());
    fit.x = x;
    fit.iterations = it + 1;
    const double sigma2 = ss / std::max(ws - 1.0, 1.0);  // per component
    fit.covariance = sigma2 * ata.inverse();
    fit.residual_rms = std::sqrt(sigma2);
    if (done) break;
  }
  // The smoother makes neighbouring residuals correlated, so n rows hold fewer independent
  // observations: inflate by the integrated autocorrelation time of the residuals.
  fit.covariance *= IntegratedAutocorrelationTime(a, b, fit.x, max_lag);
  return fit;
}

// Standard deviation of |v| for v with covariance c (first-order propagation).
double NormSigma(const Vec2& v, const Mat2& c) {
  const double n = v.norm();
  if (n <= 0.0) return std::sqrt(c.trace());
  const Vec2 u = v / n;
  return std::sqrt(std::max(0.0, u.dot(c * u)));
}

}  // namespace

Status BatchLsOptions::Validate() const {
  if (!(sg_window_s > 0.0)) return InvalidArgument("batch-ls: sg_window_s must be positive");
  if (sg_order < 2) return InvalidArgument("batch-ls: sg_order must be at least 2");
  if (!(min_excitation_rad2_s2 >= 0.0)) {
    return InvalidArgument("batch-ls: min_excitation_rad2_s2 must be >= 0");
  }
  if (!(initial_static_s > 0.0)) return InvalidArgument("batch-ls: initial_static_s must be > 0");
  if (!(huber_k > 0.0)) return InvalidArgument("batch-ls: huber_k must be positive");
  if (max_irls_iterations < 1) return InvalidArgument("batch-ls: max_irls_iterations must be >= 1");
  return Status::Ok();
}

Result<BatchLsResult> SolveBatchLs(const Recording& recording, const Calibration& calibration,
                                   const BatchLsOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ChannelSet need;
  need.gyro = true;
  need.accel[0] = need.accel[1] = true;
  ACCELPOS_RETURN_IF_ERROR(
      RequireChannels(recording.header.channels, need, "batch-ls positioning"));
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  ACCELPOS_ASSIGN_OR_RETURN(const SensorConverter conv,
                            SensorConverter::Create(calibration, recording.header.units, need));

  const auto& samples = recording.samples;
  const Eigen::Index n = static_cast<Eigen::Index>(samples.size());
  const double dt = time_base.median_dt_s;
  int window = static_cast<int>(std::lround(options.sg_window_s / dt));
  window |= 1;  // odd
  if (window <= options.sg_order + 1) window = options.sg_order + 2 + (options.sg_order % 2 == 0);
  if (n < 3 * window) {
    return FailedPrecondition(fmt::format(
        "batch-ls: recording too short ({} samples; needs at least {} = 3 smoother windows)", n,
        3 * window));
  }
  Eigen::VectorXd omega(n), f1x(n), f1y(n), f2x(n), f2y(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Sample& s = samples[i];
    omega[i] = conv.OmegaRadPerS(s.gyro, s.t_s);
    const Vec2 f1 = conv.SpecificForceInA1(0, s.accel[0]);
    const Vec2 f2 = conv.SpecificForceInA1(1, s.accel[1]);
    f1x[i] = f1.x();
    f1y[i] = f1.y();
    f2x[i] = f2.x();
    f2y[i] = f2.y();
  }
  signal::SavitzkyGolayOptions sg;
  sg.window_length = window;
  sg.polynomial_order = options.sg_order;
  sg.delta_s = dt;
  // Initial static period: psi0 from a1 (§2: psi0 = atan2(f1x, f1y)), the gyro's white-noise
  // variance and the alpha noise (for the errors-in-variables corrections).
  const double t0 = samples.front().t_s;
  Eigen::Index static_end = 0;
  while (static_end < n && samples[static_end].t_s - t0 < options.initial_static_s) ++static_end;
  const Eigen::Index static_begin = std::min<Eigen::Index>(window / 2, static_end);
  if (static_end - static_begin < 10) {
    return FailedPrecondition("batch-ls: the initial static period is too short");
  }
  const double psi0 =
      std::atan2(f1x.segment(0, static_end).mean(), f1y.segment(0, static_end).mean());
  const Eigen::VectorXd w_static = omega.segment(0, static_end);
  const double omega_var = (w_static.array() - w_static.mean()).square().mean();

  // Gravity in a1's axes from psi = psi0 + ∫ omega dt (§3), per raw sample.
  const double g = conv.gravity_mps2();
  Eigen::VectorXd gx(n), gy(n), omega_sq(n);
  double psi = psi0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (i > 0) psi += 0.5 * (omega[i] + omega[i - 1]) * (samples[i].t_s - samples[i - 1].t_s);
    gx[i] = g * std::sin(psi);
    gy[i] = g * std::cos(psi);
    omega_sq[i] = omega[i] * omega[i] - omega_var;  // E[(w + e)²] = w² + var(e)
  }
  // One linear zero-phase smoother applied to every term of §3 *before* the products are
  // matched: SG(alpha J p − omega² p + g) = SG(alpha) J p − SG(omega²) p + SG(g). Smoothing
  // omega and squaring it afterwards would bias |l| and |r| by the smoother's droop at twice
  // the swing frequency (≈ +0.1 % at 1 Hz with 301 samples at 1 kHz).
  auto smooth = [&](const Eigen::VectorXd& x, int deriv) -> Result<Eigen::VectorXd> {
    ACCELPOS_ASSIGN_OR_RETURN(auto r, signal::SavitzkyGolayFilter(x, sg, deriv));
    return std::move(r.output);
  };
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd w2s, smooth(omega_sq, 0));
  // alpha = D(SG(omega)) with D the central difference, not SG's own derivative filter: the
  // latter is a different linear filter (its droop differs from SG(alpha)'s) and biased the
  // geometry by ≈ 0.1 %; D's own gain error is (2π f dt)²/6 ≈ 7e-6 at 1 Hz, 1 kHz.
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd w_smooth, smooth(omega, 0));
  Eigen::VectorXd alpha(n);
  for (Eigen::Index i = 1; i + 1 < n; ++i) {
    alpha[i] = (w_smooth[i + 1] - w_smooth[i - 1]) / (samples[i + 1].t_s - samples[i - 1].t_s);
  }
  alpha[0] = alpha[1];
  alpha[n - 1] = alpha[n - 2];
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd s1x, smooth(f1x, 0));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd s1y, smooth(f1y, 0));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd s2x, smooth(f2x, 0));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd s2y, smooth(f2y, 0));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd sgx, smooth(gx, 0));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd sgy, smooth(gy, 0));

  const Eigen::VectorXd a_static = alpha.segment(static_begin, static_end - static_begin);
  double alpha_var = (a_static.array() - a_static.mean()).square().mean();
  if (!options.noise_ranges.empty()) {
    // Pooled over the given holds (see BatchLsOptions::noise_ranges): Σ (x − mean_h)² / Σ (n_h −
    // 1).
    double ss = 0.0;
    Eigen::Index dof = 0;
    for (const auto& [b0, e0] : options.noise_ranges) {
      const Eigen::Index b = std::max<Eigen::Index>(0, b0 + window / 2);
      const Eigen::Index e = std::min<Eigen::Index>(n - 1, e0 - window / 2);
      if (e - b + 1 < 10) continue;
      const Eigen::VectorXd a = alpha.segment(b, e - b + 1);
      ss += (a.array() - a.mean()).square().sum();
      dof += e - b;
    }
    if (dof > 0) alpha_var = ss / static_cast<double>(dof);
  }

  BatchLsResult out;
  out.summary.psi0_rad = psi0;
  out.summary.alpha_noise_variance = alpha_var;
  std::vector<Mat2> rows;
  std::vector<Vec2> d_obs, s_obs;
  rows.reserve(n);
  d_obs.reserve(n);
  s_obs.reserve(n);
  // Sample selection must not depend on alpha's own noise: a sample picked because its noisy
  // alpha crossed the threshold carries E[e² | picked] > var(e), more than the
  // errors-in-variables correction removes, and biases the geometry low where the excitation
  // is small (≈ −1…−2 % in `slow`). So the test uses alpha smoothed a second time (its noise
  // is several times smaller; only the selection sees it).
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd alpha_sel, smooth(alpha, 0));
  for (Eigen::Index i = 0; i < n; ++i) {
    const double w2 = w2s[i];
    const double q_sel = std::sqrt(w2 * w2 + alpha_sel[i] * alpha_sel[i]);
    if (q_sel < options.min_excitation_rad2_s2) continue;
    const double q = std::sqrt(w2 * w2 + alpha[i] * alpha[i]);
    Mat2 a;  // alpha J − omega² I (§3)
    a << -w2, -alpha[i], alpha[i], -w2;
    rows.push_back(a);
    d_obs.emplace_back(s2x[i] - s1x[i], s2y[i] - s1y[i]);
    s_obs.emplace_back(0.5 * (s1x[i] + s2x[i]) - sgx[i], 0.5 * (s1y[i] + s2y[i]) - sgy[i]);
    out.summary.excitation += q * q * dt;
  }
  out.summary.samples_used = static_cast<int>(rows.size());
  if (rows.size() < 100) {
    return FailedPrecondition(fmt::format(
        "batch-ls: insufficient excitation ({} samples with sqrt(omega^4 + alpha^2) >= {})",
        rows.size(), options.min_excitation_rad2_s2));
  }
  const double eiv = options.errors_in_variables_correction ? alpha_var : 0.0;
  const LinearFit fit_l =
      HuberFit(rows, d_obs, eiv, options.huber_k, options.max_irls_iterations, 2 * window);
  const LinearFit fit_r =
      HuberFit(rows, s_obs, eiv, options.huber_k, options.max_irls_iterations, 2 * window);

  PositioningResult& r = out.result;
  r.method = "batch-ls";
  r.l_in_a1 = fit_l.x;
  r.r_in_a1 = fit_r.x;
  r.DeriveFromLR();
  r.sigma.distance_a1_a2_m = NormSigma(fit_l.x, fit_l.covariance);
  const Mat2 joint_cov = 0.25 * fit_l.covariance + fit_r.covariance;  // l and r fitted apart
  r.sigma.distance_joint_a1_m = NormSigma(r.joint_in_a1, joint_cov);
  r.sigma.distance_joint_a2_m = NormSigma(0.5 * fit_l.x + fit_r.x, joint_cov);
  r.delta_rad = calibration.accelerometers[1] ? calibration.accelerometers[1]->delta_rad : 0.0;
  // Converged by §12's uncertainty rule (a batch estimate has no stability window).
  auto small = [](double sigma, double value) { return sigma <= std::max(0.01 * value, 0.002); };
  r.converged = small(*r.sigma.distance_a1_a2_m, r.distance_a1_a2_m) &&
                small(*r.sigma.distance_joint_a1_m, r.distance_joint_a1_m) &&
                small(*r.sigma.distance_joint_a2_m, r.distance_joint_a2_m);
  out.summary.irls_iterations_l = fit_l.iterations;
  out.summary.irls_iterations_r = fit_r.iterations;
  out.summary.residual_rms_l_mps2 = fit_l.residual_rms;
  out.summary.residual_rms_r_mps2 = fit_r.residual_rms;
  out.summary.message = fmt::format("{} samples, excitation {:.1f}, alpha noise var {:.3g}",
                                    rows.size(), out.summary.excitation, alpha_var);
  return out;
}

}  // namespace accelpos::positioning
