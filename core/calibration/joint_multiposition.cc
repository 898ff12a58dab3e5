#include "core/calibration/joint_multiposition.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>
#include <Eigen/Dense>
#include <Eigen/SVD>

namespace accelpos::calibration {

Status JointMultipositionOptions::Validate() const {
  if (!bias0.allFinite() || !sensitivity0.allFinite()) {
    return InvalidArgument("bias0/sensitivity0: not finite");
  }
  if (std::abs(sensitivity0.determinant()) <= 0.0) {
    return InvalidArgument("sensitivity0: singular");
  }
  if (!(bias_prior_sigma > 0.0 && sensitivity_prior_relative > 0.0 &&
        gyro_scale_prior_relative > 0.0 && step_sigma_rad > 0.0)) {
    return InvalidArgument("prior and step sigmas: must be > 0");
  }
  if (!(adc_step >= 0.0)) return InvalidArgument("adc_step: must be >= 0");
  if (max_iterations < 1) return InvalidArgument("max_iterations: must be >= 1");
  return Status::Ok();
}

namespace {
constexpr int kFixed = 6;  // Ox, Oy, Sxx, Sxy, Syy, kappa

nlohmann::json V2(const Vec2& v) { return nlohmann::json::array({v.x(), v.y()}); }

double Condition(const Eigen::MatrixXd& j) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(j);
  const auto& s = svd.singularValues();
  return s(s.size() - 1) > 0.0 ? s(0) / s(s.size() - 1) : std::numeric_limits<double>::infinity();
}

Mat2 SymS(const Eigen::VectorXd& x) {
  Mat2 s;
  s << x(2), x(3), x(3), x(4);
  return s;
}

// |S⁻¹(V_j − O)| − 1 per hold, and its Jacobian in (O, Sxx, Sxy, Syy) by central differences.
Eigen::MatrixXd NormFitJacobian(const std::vector<Vec2>& v, const Eigen::VectorXd& x) {
  const int n = static_cast<int>(v.size());
  Eigen::MatrixXd j(n, 5);
  for (int c = 0; c < 5; ++c) {
    const double h = 1e-6 * std::max(1e-3, std::abs(x(c)));
    Eigen::VectorXd xp = x, xm = x;
    xp(c) += h;
    xm(c) -= h;
    for (int i = 0; i < n; ++i) {
      const double rp = (SymS(xp).inverse() * (v[i] - xp.head<2>())).norm();
      const double rm = (SymS(xm).inverse() * (v[i] - xm.head<2>())).norm();
      j(i, c) = (rp - rm) / (2.0 * h);
    }
  }
  return j;
}
}  // namespace

void JointResidualsAndJacobian(const std::vector<Vec2>& readings, const std::vector<Vec2>& sigmas,
                               const std::vector<double>& gyro_angles, double step_sigma,
                               const Eigen::VectorXd& x, Eigen::VectorXd* r, Eigen::MatrixXd* j) {
  const int n = static_cast<int>(readings.size());
  const int steps = gyro_angles.empty() ? 0 : n - 1;
  r->setZero(2 * n + steps);
  j->setZero(2 * n + steps, kFixed + n);
  const Vec2 o = x.head<2>();
  const Mat2 s = SymS(x);
  for (int i = 0; i < n; ++i) {
    const double th = x(kFixed + i);
    const Vec2 u(std::cos(th), std::sin(th)), du(-std::sin(th), std::cos(th));
    const Vec2 w = sigmas[i].cwiseInverse();
    const Vec2 e = readings[i] - o - s * u;
    r->segment<2>(2 * i) = e.cwiseProduct(w);
    // d e / d O = −I; d e / d Sxx = −(ux, 0); d Sxy = −(uy, ux); d Syy = −(0, uy).
    (*j)(2 * i, 0) = -w.x();
    (*j)(2 * i + 1, 1) = -w.y();
    (*j)(2 * i, 2) = -u.x() * w.x();
    (*j)(2 * i, 3) = -u.y() * w.x();
    (*j)(2 * i + 1, 3) = -u.x() * w.y();
    (*j)(2 * i + 1, 4) = -u.y() * w.y();
    j->block<2, 1>(2 * i, kFixed + i) = -(s * du).cwiseProduct(w);
  }
  for (int i = 0; i < steps; ++i) {
    const int row = 2 * n + i;
    const double dpsi = gyro_angles[i + 1] - gyro_angles[i];
    (*r)(row) = (x(kFixed + i + 1) - x(kFixed + i) + x(5) * dpsi) / step_sigma;
    (*j)(row, kFixed + i + 1) = 1.0 / step_sigma;
    (*j)(row, kFixed + i) = -1.0 / step_sigma;
    (*j)(row, 5) = dpsi / step_sigma;
  }
}

nlohmann::json JointMultipositionResult::Details() const {
  return {{"bias", V2(bias)},
          {"bias_sigma", V2(bias_sigma)},
          {"bias_prior_sigma", V2(bias_prior_sigma)},
          {"sensitivity_sigma", {sensitivity_sigma(0), sensitivity_sigma(1), sensitivity_sigma(2)}},
          {"sensitivity_prior_sigma",
           {sensitivity_prior_sigma(0), sensitivity_prior_sigma(1), sensitivity_prior_sigma(2)}},
          {"gyro_scale", gyro_scale},
          {"gyro_scale_sigma", gyro_scale_sigma},
          {"theta_rad", theta_rad},
          {"theta_span_rad", summary.theta_span_rad},
          {"norm_residual_rms_g", norm_residual_rms_g},
          {"norm_residual_max_g", norm_residual_max_g},
          {"norm_residual_rms_start_g", norm_residual_rms_start_g},
          {"converged", summary.converged},
          {"iterations", summary.iterations},
          {"chi2", summary.chi2},
          {"dof", summary.dof},
          {"condition_scaled", summary.condition_scaled},
          {"condition_unscaled", summary.condition_unscaled},
          {"condition_norm_fit_scaled", summary.condition_norm_fit_scaled},
          {"condition_norm_fit_unscaled", summary.condition_norm_fit_unscaled},
          {"message", summary.message}};
}

Result<JointMultipositionResult> EstimateJointMultiposition(
    const std::vector<Hold>& holds, int accel_index, const JointMultipositionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const int n = static_cast<int>(holds.size());
  const bool steps = options.use_gyro_steps;
  if (n < 2) return FailedPrecondition(fmt::format("joint estimate: {} hold(s), need >= 2", n));
  std::vector<Vec2> v, sig;
  std::vector<double> psi;
  const double q = options.adc_step * options.adc_step / 12.0;
  for (int i = 0; i < n; ++i) {
    const Hold& h = holds[static_cast<std::size_t>(i)];
    if (!h.mean_accel[accel_index].allFinite()) {
      return FailedPrecondition(
          fmt::format("joint estimate: {} absent in hold {}", AccelName(accel_index), i));
    }
    v.push_back(h.mean_accel[accel_index]);
    const Vec2 var = h.var_accel[accel_index] / h.accel_effective_samples + Vec2::Constant(q);
    sig.push_back(var.cwiseMax(1e-18).cwiseSqrt());
    if (steps) {
      if (!std::isfinite(h.gyro_angle_rad)) {
        return FailedPrecondition("joint estimate: gyro angles missing (IntegrateGyroAngles)");
      }
      psi.push_back(h.gyro_angle_rad);
    }
  }
  // Observability without steps and prior: 2n residuals for n + 5 unknowns.
  if (!options.use_prior && !steps && n < 5) {
    return FailedPrecondition(
        fmt::format("joint estimate: {} holds; the |a| = 1 g fit alone needs >= 5", n));
  }
  const int np = kFixed + n;
  Eigen::VectorXd x0(np), d(np);
  const Mat2& s0 = options.sensitivity0;
  const double s_abs = 0.5 * (std::abs(s0(0, 0)) + std::abs(s0(1, 1)));
  x0 << options.bias0, s0(0, 0), 0.5 * (s0(0, 1) + s0(1, 0)), s0(1, 1), 1.0,
      Eigen::VectorXd::Zero(n);
  const Mat2 s0_inv = s0.inverse();
  for (int i = 0; i < n; ++i) {
    const Vec2 a = s0_inv * (v[i] - options.bias0);
    x0(kFixed + i) = std::atan2(a.y(), a.x());
  }
  d << Vec2::Constant(options.bias_prior_sigma),
      Vec3::Constant(options.sensitivity_prior_relative * s_abs), options.gyro_scale_prior_relative,
      Eigen::VectorXd::Constant(n, 0.01);
  // Prior rows in the scaled parameters: z_p (identity); kappa's only with steps.
  const int prior_rows = options.use_prior ? (steps ? 6 : 5) : 0;
  Eigen::VectorXd x = x0, r;
  Eigen::MatrixXd j;
  auto evaluate = [&](const Eigen::VectorXd& xx, Eigen::VectorXd* rr, Eigen::MatrixXd* jz) {
    Eigen::VectorXd rd;
    Eigen::MatrixXd jd;
    JointResidualsAndJacobian(v, sig, psi, options.step_sigma_rad, xx, &rd, &jd);
    const int m = static_cast<int>(rd.size());
    rr->setZero(m + prior_rows);
    jz->setZero(m + prior_rows, np);
    rr->head(m) = rd;
    jz->topRows(m) = jd * d.asDiagonal();
    for (int p = 0; p < prior_rows; ++p) {
      (*rr)(m + p) = (xx(p) - x0(p)) / d(p);
      (*jz)(m + p, p) = 1.0;
    }
  };
  // Without steps kappa is unobservable: its normal-equation entry gets a unit pin below.
  evaluate(x, &r, &j);
  JointMultipositionResult out;
  double cost = r.squaredNorm();
  double lambda = 1e-3;
  auto& sum = out.summary;
  for (int it = 0; it < options.max_iterations; ++it) {
    sum.iterations = it + 1;
    Eigen::MatrixXd h = j.transpose() * j;
    if (!steps) h(5, 5) += 1.0;
    const Eigen::VectorXd g = j.transpose() * r;
    bool improved = false;
    for (int tries = 0; tries < 20 && !improved; ++tries) {
      Eigen::MatrixXd a = h;
      a.diagonal().array() += lambda;
      const Eigen::VectorXd dz = -a.ldlt().solve(g);
      Eigen::VectorXd xn = x + d.cwiseProduct(dz);
      Eigen::VectorXd rn;
      Eigen::MatrixXd jn;
      evaluate(xn, &rn, &jn);
      const double cn = rn.squaredNorm();
      if (std::isfinite(cn) && cn <= cost) {
        improved = true;
        x = xn;
        r = rn;
        j = jn;
        const bool small =
            dz.norm() < options.tolerance * (1.0 + x.norm()) || cost - cn < 1e-14 * (1.0 + cost);
        cost = cn;
        lambda = std::max(lambda / 10.0, 1e-12);
        if (small) sum.converged = true;
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) sum.converged = true;  // no descent left: at a minimum within rounding
    if (sum.converged) break;
  }
  sum.chi2 = cost;
  sum.dof = static_cast<int>(r.size()) - (steps ? np : np - 1);
  Eigen::MatrixXd h = j.transpose() * j;
  if (!steps) h(5, 5) += 1.0;
  const Eigen::MatrixXd cov = d.asDiagonal() * h.inverse() * d.asDiagonal();
  out.bias = x.head<2>();
  out.sensitivity = SymS(x);
  out.gyro_scale = x(5);
  out.bias_sigma = cov.diagonal().head<2>().cwiseSqrt();
  out.sensitivity_sigma << std::sqrt(cov(2, 2)), std::sqrt(cov(4, 4)), std::sqrt(cov(3, 3));
  out.gyro_scale_sigma = steps ? std::sqrt(cov(5, 5)) : 0.0;
  out.bias_prior_sigma.setConstant(options.bias_prior_sigma);
  out.sensitivity_prior_sigma.setConstant(options.sensitivity_prior_relative * s_abs);
  for (int i = 0; i < n; ++i) {
    const double th = std::remainder(x(kFixed + i), 2.0 * std::numbers::pi);
    out.theta_rad.push_back(th);
  }
  // Span of the directions: the largest gap on the circle tells how much of it is covered.
  std::vector<double> sorted = out.theta_rad;
  std::sort(sorted.begin(), sorted.end());
  double gap = sorted.front() + 2.0 * std::numbers::pi - sorted.back();
  for (std::size_t i = 1; i < sorted.size(); ++i) gap = std::max(gap, sorted[i] - sorted[i - 1]);
  sum.theta_span_rad = 2.0 * std::numbers::pi - gap;
  // Conditioning (unscaled: raw parameters; scaled: parameters in units of their prior widths).
  Eigen::MatrixXd j_raw = j.leftCols(np) * d.cwiseInverse().asDiagonal();
  if (!steps) {
    Eigen::MatrixXd keep(j.rows(), np - 1);
    keep << j_raw.leftCols(5), j_raw.rightCols(n);
    sum.condition_unscaled = Condition(keep);
    keep << j.leftCols(5), j.rightCols(n);
    sum.condition_scaled = Condition(keep);
  } else {
    sum.condition_unscaled = Condition(j_raw);
    sum.condition_scaled = Condition(j);
  }
  if (n >= 5) {
    const Eigen::MatrixXd jn = NormFitJacobian(v, x);
    sum.condition_norm_fit_unscaled = Condition(jn);
    sum.condition_norm_fit_scaled = Condition(jn * d.head<5>().asDiagonal());
  }
  double ss = 0.0, ss0 = 0.0;
  for (int i = 0; i < n; ++i) {
    const double e = (out.sensitivity.inverse() * (v[i] - out.bias)).norm() - 1.0;
    const double e0 = (s0_inv * (v[i] - options.bias0)).norm() - 1.0;
    ss += e * e;
    ss0 += e0 * e0;
    out.norm_residual_max_g = std::max(out.norm_residual_max_g, std::abs(e));
  }
  out.norm_residual_rms_g = std::sqrt(ss / n);
  out.norm_residual_rms_start_g = std::sqrt(ss0 / n);
  sum.message = fmt::format("{} holds over {:.0f}°, {} iterations, chi2/dof {:.3g}", n,
                            sum.theta_span_rad * 180.0 / std::numbers::pi, sum.iterations,
                            sum.dof > 0 ? sum.chi2 / sum.dof : 0.0);
  if (sum.theta_span_rad < std::numbers::pi / 2.0) {
    sum.message += "; holds spread over less than 90°: the prior dominates (§11)";
  }
  return out;
}

}  // namespace accelpos::calibration
