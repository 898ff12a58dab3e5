#include "core/noise/allan_coefficients.h"

#include <array>
#include <cmath>

#include <fmt/core.h>
#include <Eigen/Cholesky>

#include "core/noise/chi2.h"
#include "core/noise/nnls.h"

namespace accelpos::noise {
namespace {

const double kBiasFactor = std::sqrt(2.0 * std::log(2.0) / M_PI);  // 0.664

// Term j of the IEEE model as a multiple of its squared coefficient.
double Basis(int j, double tau) {
  switch (j) {
    case 0:
      return 3.0 / (tau * tau);
    case 1:
      return 1.0 / tau;
    case 2:
      return kBiasFactor * kBiasFactor;
    case 3:
      return tau / 3.0;
    default:
      return 0.5 * tau * tau;
  }
}

Status CheckConfidence(double c) {
  if (!(c > 0.0 && c < 1.0)) {
    return InvalidArgument(fmt::format("confidence must be in (0, 1), got {}", c));
  }
  return Status::Ok();
}

Status CheckAllan(const AllanResult& allan) {
  if (allan.points.size() < 3) {
    return InvalidArgument(
        fmt::format("allan: need at least 3 points, got {}", allan.points.size()));
  }
  for (size_t i = 0; i < allan.points.size(); ++i) {
    const AllanPoint& p = allan.points[i];
    if (!(p.tau_s > 0) || !(p.avar > 0) || !(p.edf > 0) || !std::isfinite(p.avar)) {
      return InvalidArgument(fmt::format("allan point {}: tau, avar and edf must be positive", i));
    }
  }
  return Status::Ok();
}

// Relative χ² interval factors [lo, hi] on a deviation with edf degrees of freedom.
std::pair<double, double> DeviationFactors(double edf, double confidence) {
  const double alpha = 1.0 - confidence;
  return {std::sqrt(edf / Chi2Quantile(1.0 - 0.5 * alpha, edf)),
          std::sqrt(edf / Chi2Quantile(0.5 * alpha, edf))};
}

CoefficientEstimate* Slot(IeeeFit& fit, int j) {
  std::array<CoefficientEstimate*, 5> s = {&fit.q, &fit.n, &fit.b, &fit.k, &fit.r};
  return s[static_cast<size_t>(j)];
}

}  // namespace

double IeeeModelAvar(const IeeeNoiseCoefficients& c, double tau) {
  const std::array<double, 5> v = {c.quantization_q_rad, c.angle_random_walk_n_rad_per_sqrt_s,
                                   c.bias_instability_b_rad_s,
                                   c.rate_random_walk_k_rad_per_s_sqrt_s, c.rate_ramp_r_rad_s2};
  double s = 0.0;
  for (int j = 0; j < 5; ++j)
    s += v[static_cast<size_t>(j)] * v[static_cast<size_t>(j)] * Basis(j, tau);
  return s;
}

IeeeNoiseCoefficients IeeeFit::Coefficients() const {
  IeeeNoiseCoefficients c;
  c.quantization_q_rad = q.value;
  c.angle_random_walk_n_rad_per_sqrt_s = n.value;
  c.bias_instability_b_rad_s = b.value;
  c.rate_random_walk_k_rad_per_s_sqrt_s = k.value;
  c.rate_ramp_r_rad_s2 = r.value;
  return c;
}

Status SlopeLineOptions::Validate() const {
  if (!(slope_tolerance > 0.0 && slope_tolerance < 0.25)) {
    return InvalidArgument(
        fmt::format("slope_tolerance must be in (0, 0.25), got {}", slope_tolerance));
  }
  if (!(local_slope_half_width_decades > 0.0)) {
    return InvalidArgument("local_slope_half_width_decades must be positive");
  }
  return CheckConfidence(confidence);
}

Status IeeeNnlsOptions::Validate() const {
  if (reweight_passes < 0 || reweight_passes > 20) {
    return InvalidArgument(
        fmt::format("reweight_passes must be in [0, 20], got {}", reweight_passes));
  }
  return CheckConfidence(confidence);
}

Result<IeeeFit> FitIeeeSlopeLines(const AllanResult& allan, const SlopeLineOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(CheckAllan(allan));
  const auto& pts = allan.points;
  const std::vector<double> slopes = LocalAdevSlopes(pts, options.local_slope_half_width_decades);
  IeeeFit fit;
  fit.summary.method = "slope_lines";
  constexpr std::array<double, 5> kSlope = {-1.0, -0.5, 0.0, 0.5, 1.0};
  const std::array<double, 5> kReadTau = {std::sqrt(3.0), 1.0, 0.0, 3.0, std::sqrt(2.0)};
  for (int j = 0; j < 5; ++j) {
    CoefficientEstimate& est = *Slot(fit, j);
    double sw = 0.0, swc = 0.0, best_edf = 0.0, min_adev = 0.0;
    for (size_t i = 0; i < pts.size(); ++i) {
      if (std::abs(slopes[i] - kSlope[static_cast<size_t>(j)]) > options.slope_tolerance) continue;
      const double c =
          std::log(pts[i].adev) - kSlope[static_cast<size_t>(j)] * std::log(pts[i].tau_s);
      // var(ln ADEV) ≈ 1/(2 edf): weight by edf.
      sw += pts[i].edf;
      swc += pts[i].edf * c;
      if (est.n_points == 0) est.tau_min_s = pts[i].tau_s;
      est.tau_max_s = pts[i].tau_s;
      if (j == 2 && (est.n_points == 0 || pts[i].adev < min_adev)) {
        min_adev = pts[i].adev;
        best_edf = pts[i].edf;
      } else if (j != 2) {
        best_edf = std::max(best_edf, pts[i].edf);
      }
      ++est.n_points;
    }
    if (est.n_points == 0) continue;
    est.present = true;
    est.value = j == 2 ? min_adev / kBiasFactor
                       : std::exp(swc / sw) * std::pow(kReadTau[static_cast<size_t>(j)],
                                                       kSlope[static_cast<size_t>(j)]);
    const auto [flo, fhi] = DeviationFactors(best_edf, options.confidence);
    est.lo = est.value * flo;
    est.hi = est.value * fhi;
  }
  fit.summary.ok = true;
  fit.summary.message = "read-offs on fixed-slope lines";
  return fit;
}

Result<IeeeFit> FitIeeeNnls(const AllanResult& allan, const IeeeNnlsOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(CheckAllan(allan));
  const auto& pts = allan.points;
  const auto rows = static_cast<Eigen::Index>(pts.size());
  Eigen::MatrixXd a(rows, 5);
  Eigen::VectorXd b(rows), scale(5);
  // Iteratively reweighted: the first pass weights by the measured σ²_i, later passes by the
  // fitted model's σ² (measured values in the weights bias the fit towards low points).
  Eigen::VectorXd weight_avar(rows);
  for (Eigen::Index i = 0; i < rows; ++i) weight_avar(i) = pts[static_cast<size_t>(i)].avar;
  NnlsResult sol;
  for (int pass = 0; pass <= options.reweight_passes; ++pass) {
    for (Eigen::Index i = 0; i < rows; ++i) {
      const AllanPoint& p = pts[static_cast<size_t>(i)];
      const double sd = weight_avar(i) * std::sqrt(2.0 / p.edf);
      for (int j = 0; j < 5; ++j) a(i, j) = Basis(j, p.tau_s) / sd;
      b(i) = p.avar / sd;
    }
    // Column scaling: the basis spans many decades of τ; NNLS on unit-norm columns.
    scale = a.colwise().norm().transpose();
    for (int j = 0; j < 5; ++j) a.col(j) /= scale(j);
    ACCELPOS_ASSIGN_OR_RETURN(sol, SolveNnls(a, b));
    bool positive = true;
    for (Eigen::Index i = 0; i < rows; ++i) {
      double model = 0.0;
      for (int j = 0; j < 5; ++j)
        model += sol.x(j) / scale(j) * Basis(j, pts[static_cast<size_t>(i)].tau_s);
      positive &= model > 0.0;
      weight_avar(i) = model;
    }
    if (!positive) break;  // keep this pass's solution; the model cannot weight the next
  }
  IeeeFit fit;
  fit.summary.method = "nnls";
  fit.summary.chi2 = sol.summary.residual_norm * sol.summary.residual_norm;
  int active = 0;
  for (int j = 0; j < 5; ++j) active += sol.passive(j) ? 1 : 0;
  fit.summary.dof = static_cast<int>(rows) - active;
  // Covariance of the active (scaled) unknowns.
  Eigen::MatrixXd ap(rows, active);
  std::vector<int> idx;
  for (int j = 0; j < 5; ++j) {
    if (sol.passive(j)) {
      ap.col(static_cast<Eigen::Index>(idx.size())) = a.col(j);
      idx.push_back(j);
    }
  }
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(active, active);
  if (active > 0) {
    cov = (ap.transpose() * ap).ldlt().solve(Eigen::MatrixXd::Identity(active, active));
  }
  const double z = NormalQuantile(0.5 + 0.5 * options.confidence);
  for (size_t k = 0; k < idx.size(); ++k) {
    const int j = idx[k];
    CoefficientEstimate& est = *Slot(fit, j);
    const double c2 = sol.x(j) / scale(j);  // squared coefficient
    const double sd_c2 =
        std::sqrt(std::max(0.0, cov(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(k)))) /
        scale(j);
    est.present = true;
    est.value = std::sqrt(c2);
    est.lo = std::sqrt(std::max(0.0, c2 - z * sd_c2));
    est.hi = std::sqrt(c2 + z * sd_c2);
    est.n_points = static_cast<int>(rows);
    est.tau_min_s = pts.front().tau_s;
    est.tau_max_s = pts.back().tau_s;
  }
  fit.summary.ok = sol.summary.converged;
  fit.summary.message =
      fmt::format("NNLS {} iterations, {} active terms, chi2 {:.4g} / {} dof",
                  sol.summary.iterations, active, fit.summary.chi2, fit.summary.dof);
  return fit;
}

}  // namespace accelpos::noise
