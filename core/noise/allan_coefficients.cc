#include "core/noise/allan_coefficients.h"

#include <array>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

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
  if (band_limit == WhiteNoiseBandLimit::kFixed &&
      !(white_noise_corner_hz > 0.0 && std::isfinite(white_noise_corner_hz))) {
    return InvalidArgument(
        fmt::format("white_noise_corner_hz must be positive with a fixed band limit, got {}",
                    white_noise_corner_hz));
  }
  if (!(band_limit_min_deviance_drop >= 0.0)) {
    return InvalidArgument(fmt::format("band_limit_min_deviance_drop must be ≥ 0, got {}",
                                       band_limit_min_deviance_drop));
  }
  for (size_t k = 0; k < sinusoid_hz.size(); ++k) {
    if (!(sinusoid_hz[k] > 0.0) || !std::isfinite(sinusoid_hz[k])) {
      return InvalidArgument(
          fmt::format("sinusoid_hz[{}] must be positive, got {}", k, sinusoid_hz[k]));
    }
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

namespace {

// The NNLS design: the five IEEE terms, the band-limited white term (φ = 0: plain N²/τ) and
// the sinusoids, each as a multiple of its squared coefficient at cluster size m.
struct TermModel {
  double tau0 = 0.0;
  double phi = 0.0;
  std::vector<double> sinusoid_hz;
  int Terms() const { return 5 + static_cast<int>(sinusoid_hz.size()); }
  double WhiteFactor(double phi_value, int64_t m) const {
    if (phi_value <= 0.0) return 1.0;
    const double md = static_cast<double>(m);
    const double pm = std::pow(phi_value, md);
    return 1.0 - phi_value * (1.0 - pm) * (3.0 - pm) / (md * (1.0 - phi_value * phi_value));
  }
  double Basis(int j, int64_t m) const {
    const double tau = static_cast<double>(m) * tau0;
    if (j == 1) return WhiteFactor(phi, m) / tau;
    if (j < 5) return ::accelpos::noise::Basis(j, tau);
    const double f = sinusoid_hz[static_cast<size_t>(j - 5)];
    const double s_tau = std::sin(M_PI * f * tau);
    const double d = static_cast<double>(m) * std::sin(M_PI * f * tau0);
    return s_tau * s_tau * s_tau * s_tau / (d * d);
  }
};

struct LinearSolve {
  NnlsResult sol;
  Eigen::MatrixXd a;      // rows weighted by 1/sd, columns by 1/scale
  Eigen::VectorXd scale;  // column norms
  Eigen::VectorXd sd;     // per-point standard deviation of the AVAR estimate (model-based)
  Eigen::VectorXd model;  // fitted AVAR
  Eigen::VectorXd edf;    // the edf the last solve weighted with
  double deviance = std::numeric_limits<double>::infinity();
  bool positive = false;
};

// Iteratively reweighted NNLS at fixed φ. With weights edf/(2μ²) from the model μ this is
// Fisher scoring for the χ² (gamma, identity-link) likelihood of the AVAR estimates,
// edf·σ̂²/σ² ~ χ²(edf); the deviance Σ edf (y/μ − ln(y/μ) − 1) is the profile criterion.
//
// The edf of each point is that of the noise the model says dominates there (overlapping
// estimator; SP 1065 Table 5), not the AllanResult's, whose types come from the measured
// local slope: at the long-τ end a slow wave gives slope −1, "white PM" and an edf of ~N/2 at
// m = N/4, a weight that swamps every other point. The first pass, before there is a model,
// takes the smallest edf of the power-law types. Non-overlapping results keep their K − 1.
Result<LinearSolve> SolveAtPhi(const AllanResult& allan, const TermModel& tm, int reweight_passes) {
  const std::vector<AllanPoint>& pts = allan.points;
  const auto rows = static_cast<Eigen::Index>(pts.size());
  const int cols = tm.Terms();
  const bool overlapping = allan.summary.estimator == AllanEstimator::kOverlapping;
  const int64_t n_phase = allan.summary.n_samples + 1;
  auto type_edf = [&](int64_t m, PowerLawNoise type) {
    return std::max(1.0, OverlappingAvarEdf(n_phase, m, type));
  };
  Eigen::VectorXd edf(rows);
  for (Eigen::Index i = 0; i < rows; ++i) {
    const AllanPoint& p = pts[static_cast<size_t>(i)];
    edf(i) = p.edf;
    if (!overlapping) continue;
    for (PowerLawNoise type : {PowerLawNoise::kWhitePm, PowerLawNoise::kWhiteFm,
                               PowerLawNoise::kFlickerFm, PowerLawNoise::kRandomWalkFm}) {
      edf(i) = std::min(edf(i), type_edf(p.m, type));
    }
  }
  LinearSolve ls;
  ls.a.resize(rows, cols);
  ls.sd.resize(rows);
  ls.model.resize(rows);
  Eigen::VectorXd b(rows);
  // First pass weighted by the measured σ²_i, later passes by the fitted model's (measured
  // values in the weights bias the fit towards low points).
  Eigen::VectorXd weight_avar(rows);
  for (Eigen::Index i = 0; i < rows; ++i) weight_avar(i) = pts[static_cast<size_t>(i)].avar;
  for (int pass = 0; pass <= reweight_passes; ++pass) {
    for (Eigen::Index i = 0; i < rows; ++i) {
      const AllanPoint& p = pts[static_cast<size_t>(i)];
      ls.sd(i) = weight_avar(i) * std::sqrt(2.0 / edf(i));
      for (int j = 0; j < cols; ++j) ls.a(i, j) = tm.Basis(j, p.m) / ls.sd(i);
      b(i) = p.avar / ls.sd(i);
    }
    // Column scaling: the basis spans many decades of τ; NNLS on unit-norm columns.
    ls.scale = ls.a.colwise().norm().transpose();
    for (int j = 0; j < cols; ++j) {
      if (ls.scale(j) > 0.0) {
        ls.a.col(j) /= ls.scale(j);
      } else {
        ls.scale(j) = 1.0;  // an all-zero column (a sinusoid term at its zeros) stays zero
      }
    }
    ACCELPOS_ASSIGN_OR_RETURN(ls.sol, SolveNnls(ls.a, b));
    ls.positive = true;
    ls.edf = edf;
    for (Eigen::Index i = 0; i < rows; ++i) {
      const int64_t m = pts[static_cast<size_t>(i)].m;
      double model = 0.0, dominant = -1.0;
      int dominant_term = 1;
      for (int j = 0; j < cols; ++j) {
        const double part = ls.sol.x(j) / ls.scale(j) * tm.Basis(j, m);
        model += part;
        if (part > dominant) {
          dominant = part;
          dominant_term = j;
        }
      }
      ls.positive &= model > 0.0;
      ls.model(i) = model;
      if (overlapping) {
        // Q: white PM; N and the sinusoids (a deterministic term: white FM is the closest
        // power law for its short-τ hump): white FM; B: flicker FM; K and R: random-walk FM.
        constexpr std::array<PowerLawNoise, 5> kType = {
            PowerLawNoise::kWhitePm, PowerLawNoise::kWhiteFm, PowerLawNoise::kFlickerFm,
            PowerLawNoise::kRandomWalkFm, PowerLawNoise::kRandomWalkFm};
        edf(i) = type_edf(m, dominant_term < 5 ? kType[static_cast<size_t>(dominant_term)]
                                               : PowerLawNoise::kWhiteFm);
      }
    }
    if (!ls.positive) break;  // keep this pass's solution; the model cannot weight the next
    weight_avar = ls.model;
  }
  if (ls.positive) {
    ls.deviance = 0.0;
    for (Eigen::Index i = 0; i < rows; ++i) {
      const double ratio = pts[static_cast<size_t>(i)].avar / ls.model(i);
      ls.deviance += ls.edf(i) * (ratio - std::log(ratio) - 1.0);
    }
  }
  return ls;
}

}  // namespace

double FittedModelAvar(const IeeeFit& fit, int64_t m) {
  TermModel tm;
  tm.tau0 = fit.tau0_s;
  if (fit.white_noise_corner_hz > 0.0) {
    tm.phi = std::exp(-2.0 * M_PI * fit.white_noise_corner_hz * fit.tau0_s);
  }
  for (const SinusoidTerm& s : fit.sinusoids) tm.sinusoid_hz.push_back(s.frequency_hz);
  const IeeeNoiseCoefficients c = fit.Coefficients();
  const std::array<double, 5> v = {c.quantization_q_rad, c.angle_random_walk_n_rad_per_sqrt_s,
                                   c.bias_instability_b_rad_s,
                                   c.rate_random_walk_k_rad_per_s_sqrt_s, c.rate_ramp_r_rad_s2};
  double s = 0.0;
  for (int j = 0; j < 5; ++j)
    s += v[static_cast<size_t>(j)] * v[static_cast<size_t>(j)] * tm.Basis(j, m);
  for (size_t k = 0; k < fit.sinusoids.size(); ++k) {
    const double amp = fit.sinusoids[k].amplitude_rad_s;
    s += amp * amp * tm.Basis(5 + static_cast<int>(k), m);
  }
  return s;
}

Result<IeeeFit> FitIeeeNnls(const AllanResult& allan, const IeeeNnlsOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(CheckAllan(allan));
  const auto& pts = allan.points;
  TermModel tm;
  tm.tau0 = pts.front().tau_s / static_cast<double>(std::max<int64_t>(pts.front().m, 1));
  for (size_t k = 0; k < options.sinusoid_hz.size(); ++k) {
    const double f = options.sinusoid_hz[k];
    // At f τ0 = 1/2 the sampled sinusoid is at Nyquist, beyond it aliased: refuse both.
    if (!(f * tm.tau0 < 0.5)) {
      return InvalidArgument(fmt::format(
          "sinusoid_hz[{}] = {} Hz is not below the Nyquist frequency {} Hz", k, f, 0.5 / tm.tau0));
    }
    tm.sinusoid_hz.push_back(f);
  }
  if (options.band_limit == WhiteNoiseBandLimit::kFixed) {
    tm.phi = std::exp(-2.0 * M_PI * options.white_noise_corner_hz * tm.tau0);
  }
  ACCELPOS_ASSIGN_OR_RETURN(LinearSolve ls, SolveAtPhi(allan, tm, options.reweight_passes));
  bool phi_estimated = false;
  if (options.band_limit == WhiteNoiseBandLimit::kEstimate) {
    // Profile the deviance over φ: a coarse grid (the deviance need not be unimodal over
    // [0, 1) when other terms switch on and off), then golden section around the best node.
    const LinearSolve plain = ls;  // φ = 0
    constexpr int kGrid = 50;
    constexpr double kPhiMax = 0.98;  // corner ≥ 0.003/τ0: slower poles look like other terms
    int best = 0;
    std::vector<LinearSolve> grid;
    for (int g = 0; g <= kGrid; ++g) {
      tm.phi = kPhiMax * g / kGrid;
      ACCELPOS_ASSIGN_OR_RETURN(LinearSolve t, SolveAtPhi(allan, tm, options.reweight_passes));
      if (t.deviance < ls.deviance) {
        ls = std::move(t);
        best = g;
      }
    }
    if (best > 0) {
      double lo = kPhiMax * (best - 1) / kGrid, hi = kPhiMax * std::min(best + 1, kGrid) / kGrid;
      const double ratio = 0.5 * (std::sqrt(5.0) - 1.0);
      auto eval = [&](double phi) -> Result<LinearSolve> {
        TermModel t = tm;
        t.phi = phi;
        return SolveAtPhi(allan, t, options.reweight_passes);
      };
      double x1 = hi - ratio * (hi - lo), x2 = lo + ratio * (hi - lo);
      ACCELPOS_ASSIGN_OR_RETURN(LinearSolve f1, eval(x1));
      ACCELPOS_ASSIGN_OR_RETURN(LinearSolve f2, eval(x2));
      for (int it = 0; it < 40 && hi - lo > 1e-7; ++it) {
        if (f1.deviance < f2.deviance) {
          hi = x2;
          x2 = x1;
          f2 = std::move(f1);
          x1 = hi - ratio * (hi - lo);
          ACCELPOS_ASSIGN_OR_RETURN(f1, eval(x1));
        } else {
          lo = x1;
          x1 = x2;
          f1 = std::move(f2);
          x2 = lo + ratio * (hi - lo);
          ACCELPOS_ASSIGN_OR_RETURN(f2, eval(x2));
        }
      }
      const bool first = f1.deviance < f2.deviance;
      LinearSolve& refined = first ? f1 : f2;
      if (refined.deviance < ls.deviance) {
        ls = std::move(refined);
        tm.phi = first ? x1 : x2;
      } else {
        tm.phi = kPhiMax * best / kGrid;
      }
      phi_estimated = true;
    } else {
      tm.phi = 0.0;
    }
    // Keep the band limit only when the data demand it (a likelihood-ratio test): for small φ
    // the correction is ≈ −(3φ/(1−φ²)) N²τ0/τ², collinear with the Q term 3Q²/τ², so on
    // white noise a spurious (φ, Q) pair that cancels lowers the deviance by chance.
    if (phi_estimated && plain.positive &&
        plain.deviance - ls.deviance < options.band_limit_min_deviance_drop) {
      ls = plain;
      tm.phi = 0.0;
      phi_estimated = false;
    }
  }
  const auto rows = static_cast<Eigen::Index>(pts.size());
  const int cols = tm.Terms();
  const NnlsResult& sol = ls.sol;
  IeeeFit fit;
  fit.summary.method = "nnls";
  fit.tau0_s = tm.tau0;
  fit.summary.chi2 = sol.summary.residual_norm * sol.summary.residual_norm;
  std::vector<int> idx;
  for (int j = 0; j < cols; ++j) {
    if (sol.passive(j)) idx.push_back(j);
  }
  const auto active = static_cast<Eigen::Index>(idx.size());
  const bool with_phi = phi_estimated && sol.passive(1);
  const Eigen::Index unknowns = active + (with_phi ? 1 : 0);
  fit.summary.dof = static_cast<int>(rows - unknowns);
  // Covariance of the active (scaled) unknowns and φ: J = [A_active, ∂μ/∂φ / sd].
  Eigen::MatrixXd jac(rows, unknowns);
  for (Eigen::Index k = 0; k < active; ++k) jac.col(k) = ls.a.col(idx[static_cast<size_t>(k)]);
  if (with_phi) {
    const double n2 = sol.x(1) / ls.scale(1);
    const double h = 1e-6;
    for (Eigen::Index i = 0; i < rows; ++i) {
      const AllanPoint& p = pts[static_cast<size_t>(i)];
      const double tau = static_cast<double>(p.m) * tm.tau0;
      const double d =
          (tm.WhiteFactor(tm.phi + h, p.m) - tm.WhiteFactor(std::max(0.0, tm.phi - h), p.m)) /
          (tm.phi + h - std::max(0.0, tm.phi - h));
      jac(i, active) = n2 * d / tau / ls.sd(i);
    }
  }
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(unknowns, unknowns);
  if (unknowns > 0) {
    cov = (jac.transpose() * jac).ldlt().solve(Eigen::MatrixXd::Identity(unknowns, unknowns));
  }
  const double z = NormalQuantile(0.5 + 0.5 * options.confidence);
  for (size_t k = 0; k < tm.sinusoid_hz.size(); ++k) {
    SinusoidTerm st;
    st.frequency_hz = tm.sinusoid_hz[k];
    const double a2 =
        sol.x(5 + static_cast<Eigen::Index>(k)) / ls.scale(5 + static_cast<Eigen::Index>(k));
    st.present = a2 > 0.0;
    st.amplitude_rad_s = std::sqrt(std::max(0.0, a2));
    fit.sinusoids.push_back(st);
  }
  for (size_t k = 0; k < idx.size(); ++k) {
    const int j = idx[k];
    if (j >= 5) continue;
    CoefficientEstimate& est = *Slot(fit, j);
    const double c2 = sol.x(j) / ls.scale(j);  // squared coefficient
    const auto kk = static_cast<Eigen::Index>(k);
    const double sd_c2 = std::sqrt(std::max(0.0, cov(kk, kk))) / ls.scale(j);
    est.present = true;
    est.value = std::sqrt(c2);
    est.lo = std::sqrt(std::max(0.0, c2 - z * sd_c2));
    est.hi = std::sqrt(c2 + z * sd_c2);
    est.n_points = static_cast<int>(rows);
    est.tau_min_s = pts.front().tau_s;
    est.tau_max_s = pts.back().tau_s;
  }
  if (tm.phi > 0.0 && sol.passive(1)) {
    auto corner = [&](double phi) { return -std::log(phi) / (2.0 * M_PI * tm.tau0); };
    fit.white_noise_corner_hz = corner(tm.phi);
    if (with_phi) {
      const double sd_phi = std::sqrt(std::max(0.0, cov(active, active)));
      // A larger φ is a lower corner.
      fit.white_noise_corner_lo_hz = corner(std::min(tm.phi + z * sd_phi, 1.0 - 1e-12));
      fit.white_noise_corner_hi_hz =
          tm.phi - z * sd_phi > 0.0 ? corner(tm.phi - z * sd_phi) : 0.5 / tm.tau0;
    } else {
      fit.white_noise_corner_lo_hz = fit.white_noise_corner_hi_hz = fit.white_noise_corner_hz;
    }
  }
  fit.summary.ok = sol.summary.converged && ls.positive;
  fit.summary.message =
      fmt::format("NNLS {} iterations, {} active terms, chi2 {:.4g} / {} dof, deviance {:.4g}{}",
                  sol.summary.iterations, active, fit.summary.chi2, fit.summary.dof, ls.deviance,
                  fit.white_noise_corner_hz > 0.0
                      ? fmt::format(", white-noise corner {:.4g} Hz", fit.white_noise_corner_hz)
                      : std::string());
  return fit;
}

}  // namespace accelpos::noise
