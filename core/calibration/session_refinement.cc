#include "core/calibration/session_refinement.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <fmt/format.h>
#include <Eigen/Dense>

#include "core/common/sensor_model.h"

namespace accelpos::calibration {

namespace {

// Scaling of the nuisance angles (no prior): about one hold's direction noise.
constexpr double kPsiScaleRad = 0.01;

double MeanAbsDiagonal(const Mat2& s) { return 0.5 * (std::abs(s(0, 0)) + std::abs(s(1, 1))); }

Mat2 SymS(double xx, double xy, double yy) {
  Mat2 s;
  s << xx, xy, xy, yy;
  return s;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

nlohmann::json ParamJson(const RefinedParameter& p) {
  return {{"name", p.name},
          {"unit", p.unit},
          {"prior", p.prior},
          {"refined", p.refined},
          {"change", p.change()},
          {"prior_sigma", p.prior_sigma},
          {"posterior_sigma", p.posterior_sigma},
          {"prior_dominated", p.prior_dominated}};
}

// Noise weights that do not depend on the parameters (fixed for the whole solve).
struct Weights {
  // [hold][accel slot] per-axis sigma, raw units
  std::vector<std::vector<Vec2>> accel_sigma;
  std::vector<double> step_sigma_rad;  // per step (0: unusable)
  std::vector<double> gyro_mean_sigma;
  double q_arw_rad2_per_s = 0.0;
};

Weights MakeWeights(const SessionRefinementInput& in, const Calibration& prior,
                    const SessionRefinementOptions& opt, const RefinementLayout& lay) {
  Weights w;
  const double q_adc = opt.adc_lsb * opt.adc_lsb / 12.0;
  for (const Hold& h : in.holds) {
    std::vector<Vec2> row;
    for (int k : lay.accels) {
      Vec2 q = Vec2::Constant(q_adc);
      if (opt.dithered_quantisation && opt.adc_lsb > 0.0) {
        // The mean of a reading quantised with step D under Gaussian noise sigma errs by at
        // most (D/π)·exp(−2π²σ²/D²) (the first Fourier term of the staircase; Widrow &
        // Kollár, "Quantization Noise", ch. 4), a fixed error per hold: rms over the
        // reading's position between codes is that over √2. sigma from the hold's variance
        // less the quantisation's own D²/12; never above the uniform D/√12.
        const double d = opt.adc_lsb;
        for (int a = 0; a < 2; ++a) {
          const double sigma2 = std::max(0.0, h.var_accel[k](a) - q_adc);
          const double amp =
              d / std::numbers::pi *
              std::exp(-2.0 * std::numbers::pi * std::numbers::pi * sigma2 / (d * d));
          q(a) = std::min(q_adc, 0.5 * amp * amp);
        }
      }
      const Vec2 var = h.var_accel[k] / std::max(1.0, h.accel_effective_samples) + q;
      row.emplace_back(var.cwiseMax(1e-24).cwiseSqrt());
    }
    w.accel_sigma.push_back(std::move(row));
  }
  if (!lay.gyro) return w;
  const double s = prior.gyro->sensitivity_per_rad_s;
  std::vector<double> q;
  for (const Hold& h : in.holds) {
    const double n_eff = std::max(1.0, h.gyro_effective_samples);
    // var(∫ over T) = var(mean over the hold) · T_hold · T for white noise (rad²/s here).
    q.push_back(h.var_gyro / n_eff * (h.t_end_s - h.t_begin_s) / (s * s));
    const double var_mean = h.var_gyro / n_eff + q_adc / n_eff +
                            opt.gyro_mean_sigma_floor_v * opt.gyro_mean_sigma_floor_v *
                                (s / kNominalGyroVPerRadS) * (s / kNominalGyroVPerRadS);
    w.gyro_mean_sigma.push_back(std::sqrt(std::max(var_mean, 1e-30)));
  }
  w.q_arw_rad2_per_s = Median(q);
  for (const GyroStep& st : in.steps) {
    const double var = w.q_arw_rad2_per_s * std::max(0.0, st.weight_sq_integral_s) +
                       opt.step_sigma_floor_rad * opt.step_sigma_floor_rad;
    w.step_sigma_rad.push_back(st.usable ? std::sqrt(var) : 0.0);
  }
  return w;
}

void Residuals(const SessionRefinementInput& in, const Calibration& prior,
               const SessionRefinementOptions& opt, const RefinementLayout& lay, const Weights& w,
               double t_ref, const Eigen::VectorXd& x, Eigen::VectorXd* r, Eigen::MatrixXd* jac) {
  const int n = lay.holds;
  const int na = static_cast<int>(lay.accels.size());
  int rows = 2 * na * n;
  const bool use_steps = lay.gyro && !in.steps.empty();
  const bool use_means = lay.gyro && opt.use_gyro_hold_means;
  if (use_steps) rows += n - 1;
  if (use_means) rows += n;
  r->setZero(rows);
  jac->setZero(rows, lay.size);
  int row = 0;
  const Mat2 jm = J90();
  for (int j = 0; j < n; ++j) {
    const Hold& h = in.holds[static_cast<std::size_t>(j)];
    const double psi = x(lay.psi0 + j);
    const Vec2 u(std::sin(psi), std::cos(psi)), du(std::cos(psi), -std::sin(psi));
    for (int i = 0; i < na; ++i, row += 2) {
      const int k = lay.accels[static_cast<std::size_t>(i)];
      const int b = lay.AccelBlock(i);
      const Mat2 s = SymS(x(b + 2), x(b + 3), x(b + 4));
      const double delta = i == 0 ? 0.0 : x(b + 5);
      const bool mirrored = i > 0 && prior.accelerometers[k]->mirrored;
      // a1 axes -> sensor axes: M^m R(−delta) (positioning-math.md §1).
      Mat2 a = Rotation2(-delta);
      if (mirrored) a.row(1) *= -1.0;
      const Vec2 wv = a * u;
      const Vec2 inv =
          w.accel_sigma[static_cast<std::size_t>(j)][static_cast<std::size_t>(i)].cwiseInverse();
      const Vec2 e = h.mean_accel[k] - x.segment<2>(b) - s * wv;
      r->segment<2>(row) = e.cwiseProduct(inv);
      (*jac)(row, b) = -inv.x();
      (*jac)(row + 1, b + 1) = -inv.y();
      (*jac)(row, b + 2) = -wv.x() * inv.x();
      (*jac)(row, b + 3) = -wv.y() * inv.x();
      (*jac)(row + 1, b + 3) = -wv.x() * inv.y();
      (*jac)(row + 1, b + 4) = -wv.y() * inv.y();
      if (i > 0) {
        // d R(−delta) / d delta = −J R(−delta); the mirror acts after the rotation.
        Mat2 da = -jm * Rotation2(-delta);
        if (mirrored) da.row(1) *= -1.0;
        jac->block<2, 1>(row, b + 5) = -(s * (da * u)).cwiseProduct(inv);
      }
      jac->block<2, 1>(row, lay.psi0 + j) = -(s * (a * du)).cwiseProduct(inv);
    }
  }
  if (use_steps) {
    const double o = x(lay.gyro_offset), od = lay.drift ? x(lay.gyro_drift) : 0.0;
    const double sc = x(lay.gyro_scale);
    for (int j = 0; j + 1 < n; ++j, ++row) {
      const GyroStep& st = in.steps[static_cast<std::size_t>(j)];
      const double sig = w.step_sigma_rad[static_cast<std::size_t>(j)];
      if (!(sig > 0.0)) continue;  // unusable step: an all-zero row
      const double t = st.weight_integral_s;
      const double d = st.time_moment_s2 - t_ref * st.weight_integral_s;
      const double pred = (st.raw_integral - o * t - od * d) / sc;
      (*r)(row) = (x(lay.psi0 + j + 1) - x(lay.psi0 + j) - pred) / sig;
      (*jac)(row, lay.psi0 + j + 1) = 1.0 / sig;
      (*jac)(row, lay.psi0 + j) = -1.0 / sig;
      (*jac)(row, lay.gyro_offset) = t / (sc * sig);
      if (lay.drift) (*jac)(row, lay.gyro_drift) = d / (sc * sig);
      (*jac)(row, lay.gyro_scale) = pred / (sc * sig);
    }
  }
  if (use_means) {
    for (int j = 0; j < n; ++j, ++row) {
      const Hold& h = in.holds[static_cast<std::size_t>(j)];
      const double sig = w.gyro_mean_sigma[static_cast<std::size_t>(j)];
      const double dt = h.t_mid_s() - t_ref;
      const double pred = x(lay.gyro_offset) + (lay.drift ? x(lay.gyro_drift) * dt : 0.0);
      (*r)(row) = (h.mean_gyro - pred) / sig;
      (*jac)(row, lay.gyro_offset) = -1.0 / sig;
      if (lay.drift) (*jac)(row, lay.gyro_drift) = -dt / sig;
    }
  }
}

Result<RefinementLayout> MakeLayout(const SessionRefinementInput& in, const Calibration& prior,
                                    const SessionRefinementOptions& opt) {
  RefinementLayout lay;
  lay.holds = static_cast<int>(in.holds.size());
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!prior.accelerometers[k]) continue;
    bool finite = true;
    for (const Hold& h : in.holds) finite = finite && h.mean_accel[k].allFinite();
    if (finite) lay.accels.push_back(k);
  }
  if (lay.accels.empty() || lay.accels.front() != 0) {
    return FailedPrecondition(
        "session refinement: a1 must be in the calibration and in every hold (it defines the "
        "link frame)");
  }
  int p = 0;
  for (std::size_t i = 0; i < lay.accels.size(); ++i) {
    lay.accels_offset.push_back(p);
    p += i == 0 ? 5 : 6;
  }
  lay.gyro = prior.gyro.has_value();
  if (lay.gyro) {
    for (const Hold& h : in.holds) {
      if (!std::isfinite(h.mean_gyro)) lay.gyro = false;
    }
  }
  if (lay.gyro) {
    lay.gyro_offset = p++;
    lay.drift = opt.estimate_gyro_drift;
    if (lay.drift) lay.gyro_drift = p++;
    lay.gyro_scale = p++;
  }
  lay.psi0 = p;
  lay.size = p + lay.holds;
  return lay;
}

}  // namespace

void GyroMomentAccumulator::Add(double t_s, double raw, double max_dt_s) {
  if (!started_) {
    moments_ = GyroMoments{};
    moments_.t_begin_s = moments_.t_end_s = t_s;
    started_ = true;
  } else {
    const double dt = t_s - last_t_s_;
    if (!(dt > 0.0) || dt > max_dt_s) moments_.usable = false;
    const double u0 = last_t_s_ - moments_.t_begin_s, u1 = t_s - moments_.t_begin_s;
    moments_.m0 += 0.5 * (raw + last_raw_) * dt;
    moments_.m1 += 0.5 * (raw * u1 + last_raw_ * u0) * dt;
    moments_.t_end_s = t_s;
  }
  last_t_s_ = t_s;
  last_raw_ = raw;
}

GyroStep MakeGyroStep(const GyroMoments& a, const GyroMoments& between, const GyroMoments& b) {
  GyroStep st;
  st.t_begin_s = a.t_begin_s;
  st.t_end_s = b.t_end_s;
  st.usable = a.usable && between.usable && b.usable;
  const double ta = a.duration_s(), tm = between.duration_s(), tb = b.duration_s();
  // Ramp up over a: w = u / Ta. A zero-length hold contributes nothing.
  if (ta > 0.0) {
    st.raw_integral += a.m1 / ta;
    st.weight_integral_s += 0.5 * ta;
    st.time_moment_s2 += a.t_begin_s * ta / 2.0 + ta * ta / 3.0;
    st.weight_sq_integral_s += ta / 3.0;
  }
  st.raw_integral += between.m0;
  st.weight_integral_s += tm;
  st.time_moment_s2 += (between.t_begin_s + 0.5 * tm) * tm;
  st.weight_sq_integral_s += tm;
  // Ramp down over b: w = 1 − u / Tb.
  if (tb > 0.0) {
    st.raw_integral += b.m0 - b.m1 / tb;
    st.weight_integral_s += 0.5 * tb;
    st.time_moment_s2 += b.t_begin_s * tb / 2.0 + tb * tb / 6.0;
    st.weight_sq_integral_s += tb / 3.0;
  }
  return st;
}

Status SessionRefinementOptions::Validate() const {
  for (const auto& [name, v] :
       {std::pair<const char*, double>{"bias_prior_sigma_v", bias_prior_sigma_v},
        {"sensitivity_prior_relative", sensitivity_prior_relative},
        {"gyro_offset_prior_sigma_v", gyro_offset_prior_sigma_v},
        {"gyro_drift_prior_sigma_v_per_s", gyro_drift_prior_sigma_v_per_s},
        {"gyro_scale_prior_relative", gyro_scale_prior_relative},
        {"delta_prior_sigma_rad", delta_prior_sigma_rad},
        {"step_sigma_floor_rad", step_sigma_floor_rad}}) {
    if (!(v > 0.0) || !std::isfinite(v)) {
      return InvalidArgument(fmt::format("session refinement: {} must be > 0 and finite", name));
    }
  }
  if (!(adc_lsb >= 0.0)) return InvalidArgument("session refinement: adc_lsb must be >= 0");
  if (!(gyro_mean_sigma_floor_v >= 0.0)) {
    return InvalidArgument("session refinement: gyro_mean_sigma_floor_v must be >= 0");
  }
  if (min_holds < 2) return InvalidArgument("session refinement: min_holds must be >= 2");
  if (!(min_spread_rad >= 0.0)) {
    return InvalidArgument("session refinement: min_spread_rad must be >= 0");
  }
  if (!(prior_dominated_ratio > 0.0 && prior_dominated_ratio <= 1.0)) {
    return InvalidArgument("session refinement: prior_dominated_ratio must be in (0, 1]");
  }
  if (max_iterations < 1) return InvalidArgument("session refinement: max_iterations >= 1");
  return Status::Ok();
}

void RefinementResiduals(const SessionRefinementInput& input, const Calibration& prior,
                         const SessionRefinementOptions& options, const RefinementLayout& layout,
                         double t_ref_s, const Eigen::VectorXd& x, Eigen::VectorXd* r,
                         Eigen::MatrixXd* j) {
  const Weights w = MakeWeights(input, prior, options, layout);
  Residuals(input, prior, options, layout, w, t_ref_s, x, r, j);
}

Result<RefinementProblem> MakeRefinementProblem(const SessionRefinementInput& in,
                                                const Calibration& prior,
                                                const SessionRefinementOptions& opt) {
  const int n = static_cast<int>(in.holds.size());
  if (n < 1) return FailedPrecondition("session refinement: no hold");
  ACCELPOS_ASSIGN_OR_RETURN(const RefinementLayout lay, MakeLayout(in, prior, opt));
  for (int k : lay.accels) {
    if (!(std::abs(prior.accelerometers[k]->sensitivity_per_g.determinant()) > 0.0)) {
      return InvalidArgument(
          fmt::format("session refinement: {} sensitivity_per_g is singular", AccelName(k)));
    }
  }
  double t_ref = 0.0;
  for (const Hold& h : in.holds) t_ref += h.t_mid_s() / n;

  // Starting point = prior; scales = prior widths.
  Eigen::VectorXd x0(lay.size), d(lay.size);
  for (std::size_t i = 0; i < lay.accels.size(); ++i) {
    const AccelCalibration& a = *prior.accelerometers[lay.accels[i]];
    const int b = lay.AccelBlock(static_cast<int>(i));
    const Mat2& s = a.sensitivity_per_g;
    const double s_abs = MeanAbsDiagonal(s);
    x0.segment<2>(b) = a.bias;
    x0(b + 2) = s(0, 0);
    x0(b + 3) = 0.5 * (s(0, 1) + s(1, 0));
    x0(b + 4) = s(1, 1);
    d.segment<2>(b).setConstant(opt.bias_prior_sigma_v / kNominalAccelVPerG * s_abs);
    d.segment<3>(b + 2).setConstant(opt.sensitivity_prior_relative * s_abs);
    if (i > 0) {
      x0(b + 5) = a.delta_rad;
      d(b + 5) = opt.delta_prior_sigma_rad;
    }
  }
  if (lay.gyro) {
    const GyroCalibration& gc = *prior.gyro;
    const double s_abs = std::abs(gc.sensitivity_per_rad_s);
    x0(lay.gyro_offset) = gc.offset + gc.offset_drift_per_s * t_ref;
    d(lay.gyro_offset) = opt.gyro_offset_prior_sigma_v / kNominalGyroVPerRadS * s_abs;
    if (lay.drift) {
      x0(lay.gyro_drift) = gc.offset_drift_per_s;
      d(lay.gyro_drift) = opt.gyro_drift_prior_sigma_v_per_s / kNominalGyroVPerRadS * s_abs;
    }
    x0(lay.gyro_scale) = gc.sensitivity_per_rad_s;
    d(lay.gyro_scale) = opt.gyro_scale_prior_relative * s_abs;
  }
  // Starting gravity angles from a1 with the prior (§2: psi = atan2(f1x, f1y)), unwrapped
  // along the gyro's steps so that no step residual starts 2π off.
  {
    const AccelCalibration& a1 = *prior.accelerometers[0];
    const Mat2 s_inv = a1.sensitivity_per_g.inverse();
    double prev = 0.0;
    for (int j = 0; j < n; ++j) {
      const Vec2 f = s_inv * (in.holds[static_cast<std::size_t>(j)].mean_accel[0] - a1.bias);
      double psi = std::atan2(f.x(), f.y());
      if (j > 0) {
        double pred = prev;
        if (lay.gyro && !in.steps.empty() && in.steps[j - 1].usable) {
          const GyroStep& st = in.steps[static_cast<std::size_t>(j - 1)];
          pred +=
              (st.raw_integral - x0(lay.gyro_offset) * st.weight_integral_s) / x0(lay.gyro_scale);
        }
        psi = pred + std::remainder(psi - pred, 2.0 * std::numbers::pi);
      }
      x0(lay.psi0 + j) = psi;
      d(lay.psi0 + j) = kPsiScaleRad;
      prev = psi;
    }
  }
  RefinementProblem problem;
  problem.layout = lay;
  problem.t_ref_s = t_ref;
  problem.x_prior = std::move(x0);
  problem.scale = std::move(d);
  problem.prior_rows = lay.psi0;
  return problem;
}

void FillRefinementResult(const SessionRefinementInput& in, const Calibration& prior,
                          const SessionRefinementOptions& opt, const RefinementProblem& problem,
                          const Eigen::VectorXd& x, const Eigen::MatrixXd& cov,
                          SessionRefinementResult* result) {
  SessionRefinementResult& out = *result;
  auto& sum = out.summary;
  const RefinementLayout& lay = problem.layout;
  const Eigen::VectorXd& x0 = problem.x_prior;
  const Eigen::VectorXd& d = problem.scale;
  const double t_ref = problem.t_ref_s;
  const int n = lay.holds;
  out.psi_rad.clear();
  out.parameters.clear();
  double psi_min = x(lay.psi0), psi_max = x(lay.psi0);
  for (int j = 0; j < n; ++j) {
    const double psi = x(lay.psi0 + j);
    out.psi_rad.push_back(psi);
    psi_min = std::min(psi_min, psi);
    psi_max = std::max(psi_max, psi);
    if (j > 0) sum.max_step_rad = std::max(sum.max_step_rad, std::abs(psi - x(lay.psi0 + j - 1)));
  }
  sum.hold_angle_spread_rad = psi_max - psi_min;
  out.t_ref_s = t_ref;

  // Report per parameter.
  const std::string raw = RawUnitsName(prior.raw_units);
  auto add = [&](std::string name, std::string unit, int p, double value, double prior_value,
                 double post_sigma) {
    RefinedParameter rp;
    rp.name = std::move(name);
    rp.unit = std::move(unit);
    rp.prior = prior_value;
    rp.refined = value;
    rp.prior_sigma = d(p);
    rp.posterior_sigma = post_sigma;
    rp.prior_dominated = post_sigma > opt.prior_dominated_ratio * d(p);
    out.parameters.push_back(std::move(rp));
  };
  auto sd = [&](int p) { return std::sqrt(std::max(0.0, cov(p, p))); };
  for (std::size_t i = 0; i < lay.accels.size(); ++i) {
    const std::string k = AccelName(lay.accels[i]);
    const int b = lay.AccelBlock(static_cast<int>(i));
    const char* names[] = {"bias_x",         "bias_y",         "sensitivity_xx",
                           "sensitivity_xy", "sensitivity_yy", "delta_rad"};
    for (int c = 0; c < (i == 0 ? 5 : 6); ++c) {
      const std::string unit = c < 2 ? raw : (c < 5 ? raw + "/g" : std::string("rad"));
      add(k + "." + names[c], unit, b + c, x(b + c), x0(b + c), sd(b + c));
    }
  }
  if (lay.gyro) {
    add("gyro.offset_at_t_ref", raw, lay.gyro_offset, x(lay.gyro_offset), x0(lay.gyro_offset),
        sd(lay.gyro_offset));
    if (lay.drift) {
      add("gyro.offset_drift_per_s", raw + "/s", lay.gyro_drift, x(lay.gyro_drift),
          x0(lay.gyro_drift), sd(lay.gyro_drift));
    }
    add("gyro.sensitivity_per_rad_s", raw + "/(rad/s)", lay.gyro_scale, x(lay.gyro_scale),
        x0(lay.gyro_scale), sd(lay.gyro_scale));
  }
  for (const auto& p : out.parameters) {
    if (p.prior_dominated) {
      sum.warnings.push_back(
          fmt::format("{}: prior dominates (posterior sigma {:.3g} vs prior {:.3g})", p.name,
                      p.posterior_sigma, p.prior_sigma));
    }
  }
  if (lay.gyro && in.steps.empty()) {
    sum.warnings.emplace_back("no gyro steps: the gyro scale keeps its prior");
  }
  if (n < opt.good_holds || sum.hold_angle_spread_rad < opt.good_spread_rad) {
    sum.warnings.push_back(
        fmt::format("{} holds over {:.0f} degrees: below §11's {} over {:.0f} for a data-dominated "
                    "accelerometer fit (see the posterior sigmas)",
                    n, sum.hold_angle_spread_rad * 180.0 / std::numbers::pi, opt.good_holds,
                    opt.good_spread_rad * 180.0 / std::numbers::pi));
  }
  const bool weak = n < opt.min_holds || sum.hold_angle_spread_rad < opt.min_spread_rad;
  sum.accepted = sum.converged && (!weak || opt.accept_weak);
  if (weak) {
    sum.warnings.push_back(fmt::format(
        "{} holds over {:.0f} degrees (need {} over {:.0f}): {}", n,
        sum.hold_angle_spread_rad * 180.0 / std::numbers::pi, opt.min_holds,
        opt.min_spread_rad * 180.0 / std::numbers::pi,
        opt.accept_weak ? "accepted anyway (accept_weak)" : "the stored calibration is kept"));
  }

  // The calibration: the prior, with every refined component replaced when accepted.
  out.calibration = prior;
  if (sum.accepted) {
    Provenance prov;
    prov.method = "session-refinement";
    for (const Hold& hh : in.holds) prov.samples += hh.samples;
    prov.details = {{"holds", n},
                    {"hold_angle_spread_rad", sum.hold_angle_spread_rad},
                    {"iterations", sum.iterations},
                    {"residual_rms", sum.residual_rms}};
    for (std::size_t i = 0; i < lay.accels.size(); ++i) {
      AccelCalibration& a = *out.calibration.accelerometers[lay.accels[i]];
      const int b = lay.AccelBlock(static_cast<int>(i));
      a.bias = x.segment<2>(b);
      a.bias_sigma = Vec2(sd(b), sd(b + 1));
      a.bias_provenance = prov;
      a.sensitivity_per_g = SymS(x(b + 2), x(b + 3), x(b + 4));
      a.sensitivity_sigma = SymS(sd(b + 2), sd(b + 3), sd(b + 4));
      a.sensitivity_provenance = prov;
      if (i > 0) {
        a.delta_rad = x(b + 5);
        a.delta_sigma_rad = sd(b + 5);
        a.alignment_provenance = prov;
      }
    }
    if (lay.gyro) {
      GyroCalibration& gc = *out.calibration.gyro;
      const double drift = lay.drift ? x(lay.gyro_drift) : gc.offset_drift_per_s;
      gc.offset = x(lay.gyro_offset) - drift * t_ref;  // the model's offset is at t = 0
      gc.offset_drift_per_s = drift;
      gc.offset_sigma = sd(lay.gyro_offset);
      gc.offset_provenance = prov;
      gc.sensitivity_per_rad_s = x(lay.gyro_scale);
      gc.sensitivity_sigma = sd(lay.gyro_scale);
      gc.sensitivity_provenance = prov;
    }
  }
  sum.message = fmt::format(
      "{} holds over {:.0f} deg, {} steps, {} iterations, residual rms {:.3g} (readings {:.3g}, "
      "steps {:.3g}, gyro means {:.3g}), chi2/dof {:.3g}{}",
      n, sum.hold_angle_spread_rad * 180.0 / std::numbers::pi, sum.steps_used, sum.iterations,
      sum.residual_rms, sum.residual_rms_accel, sum.residual_rms_steps, sum.residual_rms_gyro_means,
      sum.dof > 0 ? sum.chi2 / sum.dof : 0.0,
      sum.accepted ? "" : "; NOT applied (stored calibration kept)");
}

Result<SessionRefinementResult> RefineSession(const SessionRefinementInput& in,
                                              const Calibration& prior,
                                              const SessionRefinementOptions& opt) {
  ACCELPOS_RETURN_IF_ERROR(opt.Validate());
  const int n = static_cast<int>(in.holds.size());
  if (n < 2) {
    return FailedPrecondition(fmt::format(
        "session refinement: {} static hold(s) found; at least 2 are needed (and {} spread "
        "over more than {:.0f} degrees to refine the accelerometers)",
        n, opt.min_holds, opt.min_spread_rad * 180.0 / std::numbers::pi));
  }
  if (!in.steps.empty() && static_cast<int>(in.steps.size()) != n - 1) {
    return InvalidArgument(fmt::format("session refinement: {} gyro steps for {} holds (need {})",
                                       in.steps.size(), n, n - 1));
  }
  for (int j = 0; j < n; ++j) {
    const Hold& h = in.holds[static_cast<std::size_t>(j)];
    if (!(h.t_end_s >= h.t_begin_s) || (j > 0 && h.t_begin_s < in.holds[j - 1].t_end_s)) {
      return InvalidArgument(fmt::format("session refinement: hold {} is not in time order", j));
    }
  }
  if (prior.gyro && !(std::abs(prior.gyro->sensitivity_per_rad_s) > 0.0)) {
    return InvalidArgument("session refinement: gyro sensitivity_per_rad_s is 0");
  }
  ACCELPOS_ASSIGN_OR_RETURN(const RefinementProblem problem, MakeRefinementProblem(in, prior, opt));
  const RefinementLayout& lay = problem.layout;
  const double t_ref = problem.t_ref_s;
  const Eigen::VectorXd& x0 = problem.x_prior;
  const Eigen::VectorXd& d = problem.scale;
  const Weights w = MakeWeights(in, prior, opt, lay);
  const int prior_rows = lay.psi0;  // every non-nuisance parameter has a prior
  auto evaluate = [&](const Eigen::VectorXd& x, Eigen::VectorXd* r, Eigen::MatrixXd* jz,
                      int* data_rows) {
    Eigen::VectorXd rd;
    Eigen::MatrixXd jd;
    Residuals(in, prior, opt, lay, w, t_ref, x, &rd, &jd);
    const int m = static_cast<int>(rd.size());
    *data_rows = m;
    r->setZero(m + prior_rows);
    jz->setZero(m + prior_rows, lay.size);
    r->head(m) = rd;
    jz->topRows(m) = jd * d.asDiagonal();
    for (int p = 0; p < prior_rows; ++p) {
      (*r)(m + p) = (x(p) - x0(p)) / d(p);
      (*jz)(m + p, p) = 1.0;
    }
  };
  SessionRefinementResult out;
  auto& sum = out.summary;
  Eigen::VectorXd x = x0, r;
  Eigen::MatrixXd jz;
  int data_rows = 0;
  evaluate(x, &r, &jz, &data_rows);
  double cost = r.squaredNorm();
  double lambda = 1e-3;
  for (int it = 0; it < opt.max_iterations; ++it) {
    sum.iterations = it + 1;
    const Eigen::MatrixXd h = jz.transpose() * jz;
    const Eigen::VectorXd g = jz.transpose() * r;
    bool improved = false;
    for (int tries = 0; tries < 30 && !improved; ++tries) {
      Eigen::MatrixXd a = h;
      a.diagonal() += lambda * (h.diagonal().array() + 1e-12).matrix();
      const Eigen::VectorXd dz = -a.ldlt().solve(g);
      const Eigen::VectorXd xn = x + d.cwiseProduct(dz);
      Eigen::VectorXd rn;
      Eigen::MatrixXd jn;
      int m = 0;
      evaluate(xn, &rn, &jn, &m);
      const double cn = rn.squaredNorm();
      if (std::isfinite(cn) && cn <= cost) {
        improved = true;
        const bool small = dz.norm() < opt.tolerance * (1.0 + (x - x0).cwiseQuotient(d).norm()) ||
                           cost - cn < 1e-14 * (1.0 + cost);
        x = xn;
        r = rn;
        jz = jn;
        cost = cn;
        lambda = std::max(lambda / 10.0, 1e-12);
        if (small) sum.converged = true;
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) sum.converged = true;  // no descent left: a minimum within rounding
    if (sum.converged) break;
  }
  if (!sum.converged) {
    sum.warnings.push_back(fmt::format("not converged after {} iterations", opt.max_iterations));
  }
  // Posterior covariance from the inverse normal matrix (scaled), mapped back to raw units.
  const Eigen::MatrixXd h = jz.transpose() * jz;
  const Eigen::MatrixXd cov = d.asDiagonal() *
                              h.ldlt().solve(Eigen::MatrixXd::Identity(lay.size, lay.size)) *
                              d.asDiagonal();
  sum.holds = n;
  sum.chi2 = cost;
  sum.dof = static_cast<int>(r.size()) - lay.size;
  int data_nonzero = 0;
  double data_ss = 0.0;
  for (int i = 0; i < data_rows; ++i) {
    if (jz.row(i).squaredNorm() == 0.0) continue;  // unusable step rows
    ++data_nonzero;
    data_ss += r(i) * r(i);
  }
  sum.residual_rms = data_nonzero > 0 ? std::sqrt(data_ss / data_nonzero) : 0.0;
  {
    // Row order of Residuals(): readings, then steps, then gyro hold means.
    const int accel_rows = 2 * static_cast<int>(lay.accels.size()) * n;
    const int step_rows = lay.gyro && !in.steps.empty() ? n - 1 : 0;
    auto rms = [&](int from, int count) {
      double ss = 0.0;
      int used = 0;
      for (int i = from; i < from + count; ++i) {
        if (jz.row(i).squaredNorm() == 0.0) continue;
        ss += r(i) * r(i);
        ++used;
      }
      return used > 0 ? std::sqrt(ss / used) : 0.0;
    };
    sum.residual_rms_accel = rms(0, accel_rows);
    sum.residual_rms_steps = rms(accel_rows, step_rows);
    sum.residual_rms_gyro_means = rms(accel_rows + step_rows, data_rows - accel_rows - step_rows);
  }
  if (lay.gyro && !in.steps.empty()) {
    for (const auto& st : in.steps) sum.steps_used += st.usable ? 1 : 0;
  }
  FillRefinementResult(in, prior, opt, problem, x, cov, &out);
  return out;
}

nlohmann::json SessionRefinementResult::ReportJson() const {
  nlohmann::json params = nlohmann::json::array();
  for (const auto& p : parameters) params.push_back(ParamJson(p));
  return {{"refinement",
           {{"accepted", summary.accepted},
            {"converged", summary.converged},
            {"holds", summary.holds},
            {"steps_used", summary.steps_used},
            {"hold_angle_spread_rad", summary.hold_angle_spread_rad},
            {"max_step_rad", summary.max_step_rad},
            {"iterations", summary.iterations},
            {"residual_rms", summary.residual_rms},
            {"residual_rms_accel", summary.residual_rms_accel},
            {"residual_rms_steps", summary.residual_rms_steps},
            {"residual_rms_gyro_means", summary.residual_rms_gyro_means},
            {"chi2", summary.chi2},
            {"dof", summary.dof},
            {"t_ref_s", t_ref_s},
            {"message", summary.message},
            {"warnings", summary.warnings},
            {"parameters", params}}}};
}

std::string SessionRefinementResult::ReportText() const {
  std::string s = "calibration refinement: " + summary.message + "\n";
  s += fmt::format("  {:<28} {:>14} {:>14} {:>12} {:>11} {:>11}\n", "parameter", "prior", "refined",
                   "change", "prior sd", "post sd");
  for (const auto& p : parameters) {
    s += fmt::format("  {:<28} {:>14.7g} {:>14.7g} {:>12.4g} {:>11.4g} {:>11.4g}{}\n", p.name,
                     p.prior, p.refined, p.change(), p.prior_sigma, p.posterior_sigma,
                     p.prior_dominated ? "  (prior dominates)" : "");
  }
  for (const auto& w : summary.warnings) s += "  warning: " + w + "\n";
  return s;
}

std::vector<int> ScreenHolds(const std::vector<Hold>& holds, double max_gyro_variance_ratio,
                             std::vector<std::string>* reasons) {
  std::vector<int> keep;
  double v_min = std::numeric_limits<double>::infinity();
  for (const Hold& h : holds) {
    if (std::isfinite(h.var_gyro)) v_min = std::min(v_min, h.var_gyro);
  }
  for (std::size_t j = 0; j < holds.size(); ++j) {
    const Hold& h = holds[j];
    if (std::isfinite(v_min) && std::isfinite(h.var_gyro) &&
        h.var_gyro > max_gyro_variance_ratio * v_min) {
      if (reasons) {
        reasons->push_back(fmt::format(
            "hold at {:.2f}-{:.2f} s: gyro variance {:.3g} is {:.1f}x the quietest hold's (the "
            "link was moving)",
            h.t_begin_s, h.t_end_s, h.var_gyro, v_min > 0.0 ? h.var_gyro / v_min : 0.0));
      }
      continue;
    }
    keep.push_back(static_cast<int>(j));
  }
  return keep;
}

Result<std::vector<Hold>> TrimHolds(const std::vector<Sample>& samples, const ChannelSet& channels,
                                    const std::vector<Hold>& holds, double max_gyro_variance_ratio,
                                    double min_duration_s, double adc_lsb,
                                    std::vector<std::string>* reasons) {
  if (!channels.gyro) return holds;
  double v_min = std::numeric_limits<double>::infinity();
  for (const Hold& h : holds) v_min = std::min(v_min, h.var_gyro);
  // Still means no trend either: a slow move at a nearly constant rate has a quiet gyro but a
  // turning reading. The means of a1's first and last thirds must agree within kTrendSigmas
  // of their noise (the ADC error is the same in both thirds at the same angle and cancels).
  constexpr double kTrendSigmas = 5.0;
  // Reference noise of a1's mean: the quietest hold's variance per axis (floored at the
  // ADC's worst case, step²/4, as the static detector does) and its fraction of effective
  // samples; the hold's own variance would include the trend it is meant to detect.
  Vec2 v_ref = Vec2::Constant(std::numeric_limits<double>::infinity());
  double eff_fraction = 1.0;
  if (channels.accel[0]) {
    double best = std::numeric_limits<double>::infinity();
    for (const Hold& h : holds) {
      v_ref = v_ref.cwiseMin(h.var_accel[0]);
      const double v = h.var_accel[0].sum();
      if (v < best && h.samples > 0) {
        best = v;
        eff_fraction = h.accel_effective_samples / static_cast<double>(h.samples);
      }
    }
    v_ref = v_ref.cwiseMax(Vec2::Constant(0.25 * adc_lsb * adc_lsb));
  }
  // Motion score: > 1 when the hold moves (by its gyro variance or by a1's trend).
  auto score = [&](const Hold& h) {
    double trend = 0.0;
    if (channels.accel[0] && h.samples >= 30) {
      const std::int64_t third = h.samples / 3;
      Vec2 first = Vec2::Zero(), last = Vec2::Zero();
      for (std::int64_t i = 0; i < third; ++i) {
        first += samples[static_cast<std::size_t>(h.begin_index + i)].accel[0];
        last += samples[static_cast<std::size_t>(h.end_index - i)].accel[0];
      }
      const Vec2 diff = (last - first) / static_cast<double>(third);
      const double n_eff = std::max(1.0, eff_fraction * static_cast<double>(third));
      const Vec2 sd = (2.0 * v_ref / n_eff).cwiseMax(1e-30).cwiseSqrt();
      trend = diff.cwiseAbs().cwiseQuotient(sd).maxCoeff() / kTrendSigmas;
    }
    const double gyro = v_min > 0.0 ? h.var_gyro / (max_gyro_variance_ratio * v_min) : 0.0;
    return std::max(trend, gyro);
  };
  auto moving = [&](const Hold& h) { return score(h) > 1.0; };
  std::vector<Hold> out;
  for (const Hold& h0 : holds) {
    Hold h = h0;
    while (moving(h) && h.t_end_s - h.t_begin_s >= min_duration_s) {
      const std::int64_t cut = std::max<std::int64_t>(1, h.samples / 10);
      ACCELPOS_ASSIGN_OR_RETURN(auto cand, HoldsFromRanges(samples, channels,
                                                           {{h.begin_index + cut, h.end_index},
                                                            {h.begin_index, h.end_index - cut}}));
      // Cut the end that moves more: keep the candidate with the lower motion score.
      h = score(cand[0]) <= score(cand[1]) ? cand[0] : cand[1];
    }
    if (h.t_end_s - h.t_begin_s < min_duration_s) {
      if (reasons) {
        reasons->push_back(fmt::format(
            "hold at {:.2f}-{:.2f} s dropped: the gyro never settles to the quietest hold's "
            "noise (the link was moving)",
            h0.t_begin_s, h0.t_end_s));
      }
      continue;
    }
    if (reasons && h.samples != h0.samples) {
      reasons->push_back(fmt::format("hold at {:.2f}-{:.2f} s trimmed to {:.2f}-{:.2f} s",
                                     h0.t_begin_s, h0.t_end_s, h.t_begin_s, h.t_end_s));
    }
    out.push_back(h);
  }
  return out;
}

Status RecordingRefinementOptions::Validate() const {
  if (!(max_gyro_variance_ratio >= 1.0)) {
    return InvalidArgument("max_gyro_variance_ratio: must be >= 1");
  }
  ACCELPOS_RETURN_IF_ERROR(holds.Validate());
  ACCELPOS_RETURN_IF_ERROR(refinement.Validate());
  if (adc_lsb && !(*adc_lsb >= 0.0)) return InvalidArgument("adc_lsb: must be >= 0");
  return Status::Ok();
}

double DefaultAdcLsb(RawUnits units) {
  switch (units) {
    case RawUnits::kVolts:
      return 20.0 / 16384.0;
    case RawUnits::kCounts:
      return 1.0;
    case RawUnits::kSi:
      return 0.0;
  }
  return 0.0;
}

Result<RecordingRefinementResult> RefineCalibrationFromRecording(
    const Recording& recording, const Calibration& calibration,
    const RecordingRefinementOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const ChannelSet& ch = recording.header.channels;
  if (!ch.accel[0]) return FailedPrecondition("session refinement: the recording has no a1");
  if (calibration.raw_units != recording.header.units) {
    return FailedPrecondition(fmt::format(
        "session refinement: calibration raw_units '{}' do not match the recording's '{}'",
        RawUnitsName(calibration.raw_units), RawUnitsName(recording.header.units)));
  }
  const auto& samples = recording.samples;
  RecordingRefinementResult out;
  const double lsb = options.adc_lsb.value_or(DefaultAdcLsb(recording.header.units));
  HoldOptions hold_options = options.holds;
  // The detector's noise floor (its step²/4 rule) needs the ADC step too, unless given.
  if (hold_options.detector.accel_adc_step <= 0.0) hold_options.detector.accel_adc_step = lsb;
  if (hold_options.detector.gyro_adc_step <= 0.0) hold_options.detector.gyro_adc_step = lsb;
  ACCELPOS_ASSIGN_OR_RETURN(const std::vector<Hold> found, FindHolds(samples, ch, hold_options));
  ACCELPOS_ASSIGN_OR_RETURN(out.holds,
                            TrimHolds(samples, ch, found, options.max_gyro_variance_ratio,
                                      options.holds.min_duration_s, lsb, &out.rejected_holds));
  SessionRefinementInput in;
  in.holds = out.holds;
  if (ch.gyro && in.holds.size() >= 2) {
    const double mean_dt =
        (samples.back().t_s - samples.front().t_s) / static_cast<double>(samples.size() - 1);
    // formats.md: time steps up to 3x the median are jitter; larger ones are gaps.
    auto moments = [&](std::int64_t b, std::int64_t e) {
      GyroMomentAccumulator acc;
      for (std::int64_t i = b; i <= e; ++i) {
        const Sample& smp = samples[static_cast<std::size_t>(i)];
        acc.Add(smp.t_s, smp.gyro, 3.0 * mean_dt);
      }
      return acc.Take();
    };
    for (std::size_t j = 0; j + 1 < in.holds.size(); ++j) {
      const Hold& a = in.holds[j];
      const Hold& b = in.holds[j + 1];
      in.steps.push_back(MakeGyroStep(moments(a.begin_index, a.end_index),
                                      moments(a.end_index, b.begin_index),
                                      moments(b.begin_index, b.end_index)));
    }
  }
  out.steps = in.steps;
  SessionRefinementOptions ro = options.refinement;
  ro.adc_lsb = lsb;
  out.options_used = ro;
  ACCELPOS_ASSIGN_OR_RETURN(out.refinement, RefineSession(in, calibration, ro));
  for (const auto& why : out.rejected_holds) out.refinement.summary.warnings.push_back(why);
  return out;
}

}  // namespace accelpos::calibration
