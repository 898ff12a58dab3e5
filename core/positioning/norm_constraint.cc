#include "core/positioning/norm_constraint.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include <fmt/format.h>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "core/common/sensor_model.h"
#include "core/io/recording_csv.h"
#include "core/positioning/batch_channels.h"

namespace accelpos::positioning {
namespace {

constexpr const char* kJob = "norm positioning";

// The used samples: first the dynamic ones (time order), then, only when biases are
// estimated, every static_row_stride-th static one. omega² and alpha are shared.
struct Rows {
  std::vector<double> w2, alpha;
  std::array<std::vector<double>, kMaxAccelerometers> fx, fy;  // sensor axes
  std::size_t dynamic = 0;                                     // rows [0, dynamic)
  std::size_t size() const { return w2.size(); }
  void Push(double w2_value, double alpha_value, const BatchStretch& st, Eigen::Index i,
            const ChannelSet& use) {
    w2.push_back(w2_value);
    alpha.push_back(alpha_value);
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!use.accel[k]) continue;
      fx[k].push_back(st.fx_sensor[k][i]);
      fy[k].push_back(st.fy_sensor[k][i]);
    }
  }
};

double HuberWeight(double u, double k) { return u <= k ? 1.0 : k / u; }
double HuberLoss(double u, double k) { return u <= k ? 0.5 * u * u : k * (u - 0.5 * k); }

Mat2 KMatrix(double w2, double alpha) {
  Mat2 k;  // alpha J − omega² I (§1)
  k << -w2, -alpha, alpha, -w2;
  return k;
}

using Row4 = Eigen::Matrix<double, 1, 4>;

// One accelerometer's problem in x = (rx, ry, bx, by) over the rows, preallocated buffers.
// Without bias estimation the bias columns are zero and the b block of every normal matrix
// is the identity, so steps never move b (fixed at 0).
class SensorProblem {
 public:
  SensorProblem(const Rows& rows, int k, double alpha_sign, double g, bool with_bias,
                const NormConstraintOptions& o)
      : rows_(rows), k_(k), sign_(alpha_sign), g_(g), with_bias_(with_bias), opt_(o) {
    n_ = with_bias ? rows.size() : rows.dynamic;
    e_.resize(n_);
    j_.resize(n_);
    w_.resize(n_);
    scratch_.resize(n_);
  }
  std::size_t size() const { return n_; }
  bool with_bias() const { return with_bias_; }
  Vec2 F(std::size_t i) const { return Vec2(rows_.fx[k_][i], rows_.fy[k_][i]); }
  double Alpha(std::size_t i) const { return sign_ * rows_.alpha[i]; }
  double W2(std::size_t i) const { return rows_.w2[i]; }
  double g() const { return g_; }

  void Evaluate(const Vec4& x) {
    Row4 jac;
    for (std::size_t i = 0; i < n_; ++i) {
      e_[i] = NormConstraintResidual(F(i), W2(i), Alpha(i), x.head<2>(), x.tail<2>(), g_, &jac);
      if (!with_bias_) jac.tail<2>().setZero();
      j_[i] = jac;
    }
  }
  void EvaluateResidualsOnly(const Vec4& x) {
    for (std::size_t i = 0; i < n_; ++i) {
      scratch_[i] =
          NormConstraintResidual(F(i), W2(i), Alpha(i), x.head<2>(), x.tail<2>(), g_, nullptr);
    }
  }
  // 1.4826 × median |e| (about 0: the residuals' expectation is 0).
  double RobustScale(const std::vector<double>& e) {
    for (std::size_t i = 0; i < n_; ++i) w_[i] = std::abs(e[i]);
    std::nth_element(w_.begin(), w_.begin() + n_ / 2, w_.end());
    return std::max(1.4826 * w_[n_ / 2], 1e-9 * g_);
  }
  void Weights(double scale) {
    for (std::size_t i = 0; i < n_; ++i) {
      w_[i] = HuberWeight(std::abs(e_[i]) / scale, opt_.huber_k);
    }
  }
  // Weight of the bias prior in units of the residuals: scale² / σ_b² per parameter.
  double PriorWeight(double scale) const {
    return scale * scale / (opt_.accel_bias_prior_sigma_mps2 * opt_.accel_bias_prior_sigma_mps2);
  }
  // Σ s² ρ(e/s) + prior at x, the robust cost used for step acceptance and to compare starts.
  double RobustCost(const Vec4& x, double scale) {
    EvaluateResidualsOnly(x);
    double c = 0.0;
    for (double e : scratch_) c += scale * scale * HuberLoss(std::abs(e) / scale, opt_.huber_k);
    if (with_bias_) c += 0.5 * PriorWeight(scale) * x.tail<2>().squaredNorm();
    return c;
  }
  // Adds the prior (or the identity that pins b) to a normal matrix and gradient.
  void AddBiasBlock(double scale, const Vec4& x, Mat4* h, Vec4* grad) const {
    if (with_bias_) {
      const double pw = PriorWeight(scale);
      h->bottomRightCorner<2, 2>() += pw * Mat2::Identity();
      grad->tail<2>() += pw * x.tail<2>();
    } else {
      h->bottomRightCorner<2, 2>() = Mat2::Identity();
      grad->tail<2>().setZero();
    }
  }

  std::vector<double> e_, w_, scratch_;
  std::vector<Row4> j_;

 private:
  const Rows& rows_;
  int k_;
  double sign_;
  double g_;
  bool with_bias_;
  std::size_t n_ = 0;
  const NormConstraintOptions& opt_;
};

struct LmOutcome {
  Vec4 x = Vec4::Zero();
  int iterations = 0;
  bool converged = false;
  double scale = 0.0;
};

// Levenberg–Marquardt on the Huber loss Σ s² ρ(e/s), s the MAD scale of the current
// residuals. The Gauss–Newton Hessian of ρ counts only the inliers (ρ'' = 0 beyond k): with
// the IRLS matrix Σ w JᵀJ instead, the steps were too short and converged only linearly (a
// ratio of ~0.3 per iteration on the thesis data).
LmOutcome LevenbergMarquardt(SensorProblem& p, Vec4 x, const NormConstraintOptions& o) {
  LmOutcome out;
  double lambda = 1e-4;
  for (int it = 0; it < o.max_iterations; ++it) {
    p.Evaluate(x);
    out.scale = p.RobustScale(p.e_);
    p.Weights(out.scale);
    Mat4 h = Mat4::Zero();
    Vec4 grad = Vec4::Zero();
    double cost = 0.0;
    for (std::size_t i = 0; i < p.size(); ++i) {
      const Row4& j = p.j_[i];
      if (p.w_[i] == 1.0) h.noalias() += j.transpose() * j;
      grad.noalias() += p.w_[i] * p.e_[i] * j.transpose();  // s ψ(e/s) Jᵀ
      cost += out.scale * out.scale * HuberLoss(std::abs(p.e_[i]) / out.scale, o.huber_k);
    }
    if (p.with_bias()) cost += 0.5 * p.PriorWeight(out.scale) * x.tail<2>().squaredNorm();
    p.AddBiasBlock(out.scale, x, &h, &grad);
    out.iterations = it + 1;
    bool accepted = false;
    Vec4 step = Vec4::Zero();
    for (int tries = 0; tries < 12; ++tries) {
      Mat4 damped = h;
      damped.diagonal() *= 1.0 + lambda;
      step = -damped.ldlt().solve(grad);
      if (!step.allFinite()) break;
      if (p.RobustCost(x + step, out.scale) <= cost) {
        accepted = true;
        lambda = std::max(lambda / 10.0, 1e-12);
        break;
      }
      lambda *= 10.0;
    }
    if (!accepted) {  // no descent from here: a minimum to rounding
      out.converged = true;
      break;
    }
    x += step;
    if (step.norm() <= o.step_tolerance * std::max(1.0, x.head<2>().norm())) {
      out.converged = true;
      break;
    }
  }
  out.x = x;
  return out;
}

struct PolishOutcome {
  Vec4 x = Vec4::Zero();
  Mat4 covariance = Mat4::Zero();  // sandwich A⁻¹ B A⁻¹, before the autocorrelation factor
  double sigma2 = 0.0;             // Huber-weighted residual variance
  int iterations = 0;
  bool converged = true;
};

// Gauss–Newton on the errors-in-variables corrected estimating equation (header comment)
//   Σ [ s ψ(e_i/s) J_iᵀ − w_i v P⊥_i r ] (+ prior) = 0,  e_i ← e_i − v |P⊥_i J r|² / (2g),
// with A = Σ (ψ'_i J_iᵀJ_i − w_i v P⊥_i) (+ prior). With v = 0 it only evaluates the
// covariance at x. Covariance: Huber's sandwich A⁻¹ (Σ (s ψ_i)² J_iᵀJ_i + prior) A⁻¹ (robust
// to heavy tails such as the ADC step).
PolishOutcome CorrectedGaussNewton(SensorProblem& p, Vec4 x, double v,
                                   const NormConstraintOptions& o) {
  PolishOutcome out;
  const int max_it = v > 0.0 ? o.max_eiv_iterations : 0;
  out.converged = v <= 0.0;
  bool done = false;
  for (int it = 0;; ++it) {
    p.Evaluate(x);
    const Vec2 r = x.head<2>(), b = x.tail<2>();
    const double scale = p.RobustScale(p.e_);
    p.Weights(scale);
    Mat4 a = Mat4::Zero(), bm = Mat4::Zero();
    Vec4 grad = Vec4::Zero();
    double ss = 0.0, ws = 0.0;
    for (std::size_t i = 0; i < p.size(); ++i) {
      const Row4& j = p.j_[i];
      double e = p.e_[i];
      Mat2 c = Mat2::Zero();
      if (v > 0.0) {
        // û from the residual vector u = f − b − K r; P⊥ = I − ûûᵀ.
        const Vec2 u = p.F(i) - b - KMatrix(p.W2(i), p.Alpha(i)) * r;
        const double nu = u.norm();
        if (nu > 0.0) {
          const Vec2 uh = u / nu;
          c = v * (Mat2::Identity() - uh * uh.transpose());
          const Vec2 jr = J90() * r;
          const double perp = jr.squaredNorm() - std::pow(uh.dot(jr), 2);
          e -= v * perp / (2.0 * p.g());  // E[e] at the truth (second order in alpha's noise)
          p.e_[i] = e;
        }
      }
      const double w = p.w_[i];
      const double psi = w * e;  // s ψ(e/s)
      const Mat4 jtj = j.transpose() * j;
      if (w == 1.0) a.noalias() += jtj;
      a.topLeftCorner<2, 2>() -= w * c;
      bm.noalias() += psi * psi * jtj;
      grad.noalias() += psi * j.transpose();
      grad.head<2>() -= w * c * r;
      ss += w * e * e;
      ws += w;
    }
    p.AddBiasBlock(scale, x, &a, &grad);
    if (p.with_bias()) {
      bm.bottomRightCorner<2, 2>() += p.PriorWeight(scale) * scale * scale * Mat2::Identity();
    } else {
      bm.bottomRightCorner<2, 2>().setZero();
    }
    const Mat4 a_inv = a.inverse();
    out.covariance = a_inv * bm * a_inv.transpose();
    out.sigma2 = ss / std::max(ws - (p.with_bias() ? 4.0 : 2.0), 1.0);
    out.x = x;
    if (done || it >= max_it) break;  // the last pass evaluated the covariance at x
    const Vec4 step = -a.ldlt().solve(grad);
    if (!step.allFinite()) break;
    x += step;
    out.iterations = it + 1;
    if (step.norm() <= o.step_tolerance * std::max(1.0, x.head<2>().norm())) {
      done = true;
      out.converged = true;
    }
  }
  return out;
}

// Kåsa's algebraic circle fit, linear in z = (rx, ry, |r|²): |f|² − 2 (Kᵀf)·r + q²|r|² = g²
// (bias 0; dynamic rows only).
std::optional<Vec2> AlgebraicStart(const SensorProblem& p, std::size_t n) {
  Mat3 ata = Mat3::Zero();
  Vec3 atb = Vec3::Zero();
  const double g2 = p.g() * p.g();
  for (std::size_t i = 0; i < n; ++i) {
    const Mat2 k = KMatrix(p.W2(i), p.Alpha(i));
    const Vec2 f = p.F(i);
    const Vec2 ktf = k.transpose() * f;
    const double q2 = p.W2(i) * p.W2(i) + p.Alpha(i) * p.Alpha(i);
    const Vec3 a(-2.0 * ktf.x(), -2.0 * ktf.y(), q2);
    ata.noalias() += a * a.transpose();
    atb.noalias() += a * (g2 - f.squaredNorm());
  }
  Eigen::LDLT<Mat3> ldlt(ata);
  if (ldlt.info() != Eigen::Success) return std::nullopt;
  const Vec3 z = ldlt.solve(atb);
  if (!z.allFinite()) return std::nullopt;
  return Vec2(z.x(), z.y());
}

// r reflected across the q²-weighted principal line of the circle centres K⁻¹ f.
Vec2 ReflectedStart(const SensorProblem& p, std::size_t n, const Vec2& r) {
  Vec2 mean = Vec2::Zero();
  double wsum = 0.0;
  auto centre = [&](std::size_t i, double* q2) {
    *q2 = p.W2(i) * p.W2(i) + p.Alpha(i) * p.Alpha(i);
    return Vec2(KMatrix(p.W2(i), p.Alpha(i)).transpose() * p.F(i) / *q2);  // K⁻¹ = Kᵀ/q²
  };
  for (std::size_t i = 0; i < n; ++i) {
    double q2 = 0.0;
    mean += centre(i, &q2) * q2;
    wsum += q2;
  }
  mean /= wsum;
  Mat2 scatter = Mat2::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    double q2 = 0.0;
    const Vec2 c = centre(i, &q2) - mean;
    scatter.noalias() += q2 * c * c.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Mat2> eig(scatter);
  const Vec2 d = eig.eigenvectors().col(1);  // largest eigenvalue last
  return mean + (2.0 * d * d.transpose() - Mat2::Identity()) * (r - mean);
}

double NormSigma(const Vec2& v, const Mat2& c) {
  const double n = v.norm();
  if (n <= 0.0) return std::sqrt(std::max(0.0, c.trace()));
  const Vec2 u = v / n;
  return std::sqrt(std::max(0.0, u.dot(c * u)));
}

// Fits one sensor from both starts and keeps the better one.
NormSensorFit FitSensor(const Rows& rows, int k, double alpha_sign, double g, double alpha_var,
                        int max_lag, const NormConstraintOptions& o) {
  SensorProblem p(rows, k, alpha_sign, g, o.estimate_accel_bias, o);
  NormSensorFit fit;
  fit.name = AccelName(k);
  fit.initial_guess = AlgebraicStart(p, rows.dynamic).value_or(Vec2::Zero());
  Vec4 x0 = Vec4::Zero();
  x0.head<2>() = fit.initial_guess;
  LmOutcome best = LevenbergMarquardt(p, x0, o);
  if (o.try_reflected_start) {
    Vec4 x1 = Vec4::Zero();
    x1.head<2>() = ReflectedStart(p, rows.dynamic, fit.initial_guess);
    if ((x1 - x0).norm() > 1e-3) {
      const LmOutcome other = LevenbergMarquardt(p, x1, o);
      const double scale = best.scale;
      const double cost_best = p.RobustCost(best.x, scale);
      const double cost_other = p.RobustCost(other.x, scale);
      const bool distinct = (other.x.head<2>() - best.x.head<2>()).norm() >
                            1e-3 * std::max(1.0, best.x.head<2>().norm());
      if (distinct) {
        // Within 5 %: the data cannot tell the two apart well (header: collinear centres).
        fit.ambiguous = std::min(cost_best, cost_other) > 0.95 * std::max(cost_best, cost_other);
        const Vec2 r_best = best.x.head<2>(), r_other = other.x.head<2>();
        fit.second_minimum = cost_other < cost_best ? r_best : r_other;
      }
      if (distinct && cost_other < cost_best) {
        best = other;
        fit.reflected_start_won = true;
      }
    }
  }
  const double v = o.errors_in_variables_correction ? alpha_var : 0.0;
  const PolishOutcome pol = CorrectedGaussNewton(p, best.x, v, o);
  fit.r_in_sensor = pol.x.head<2>();
  if (o.estimate_accel_bias) fit.bias_mps2 = pol.x.tail<2>();
  fit.lm_iterations = best.iterations;
  fit.eiv_iterations = pol.iterations;
  fit.converged = best.converged && pol.converged;
  fit.residual_rms_mps2 = std::sqrt(pol.sigma2);
  // Time-ordered (dynamic) residuals only: the static rows are subsampled.
  p.e_.resize(rows.dynamic);
  fit.autocorrelation_time = IntegratedAutocorrelationTime(p.e_, max_lag);
  const Mat4 cov = fit.autocorrelation_time * pol.covariance;
  fit.covariance = 0.5 * (cov.topLeftCorner<2, 2>() + cov.topLeftCorner<2, 2>().transpose());
  if (o.estimate_accel_bias) fit.bias_covariance = cov.bottomRightCorner<2, 2>();
  return fit;
}

bool SmallEnough(double sigma, double value) {  // §12's uncertainty rule
  return sigma <= std::max(0.01 * value, 0.002);
}

}  // namespace

double NormConstraintResidual(const Vec2& f, double w2, double alpha, const Vec2& r,
                              const Vec2& bias, double g,
                              Eigen::Matrix<double, 1, 4>* d_residual_d_r_bias) {
  const Mat2 k = KMatrix(w2, alpha);
  const Vec2 u = f - bias - k * r;
  const double n = u.norm();
  if (d_residual_d_r_bias != nullptr) {
    if (n > 0.0) {
      const Eigen::RowVector2d uh = (u / n).transpose();
      d_residual_d_r_bias->head<2>() = -uh * k;
      d_residual_d_r_bias->tail<2>() = -uh;
    } else {
      d_residual_d_r_bias->setZero();
    }
  }
  return n - g;
}

double NormConstraintResidual(const Vec2& f, double w2, double alpha, const Vec2& r, double g,
                              Eigen::RowVector2d* d_residual_d_r) {
  Eigen::Matrix<double, 1, 4> j;
  const double e = NormConstraintResidual(f, w2, alpha, r, Vec2::Zero(), g,
                                          d_residual_d_r != nullptr ? &j : nullptr);
  if (d_residual_d_r != nullptr) *d_residual_d_r = j.head<2>();
  return e;
}

Status NormConstraintOptions::Validate() const {
  if (!(sg_window_s > 0.0)) return InvalidArgument("norm: sg_window_s must be positive");
  if (sg_order < 2) return InvalidArgument("norm: sg_order must be at least 2");
  if (!(min_sample_excitation_rad2_s2 >= 0.0)) {
    return InvalidArgument("norm: min_sample_excitation_rad2_s2 must be >= 0");
  }
  if (!(min_excitation_rad2_s3 >= 0.0)) {
    return InvalidArgument("norm: min_excitation_rad2_s3 must be >= 0");
  }
  if (!(initial_static_s > 0.0)) return InvalidArgument("norm: initial_static_s must be > 0");
  if (!(huber_k > 0.0)) return InvalidArgument("norm: huber_k must be positive");
  if (max_iterations < 1) return InvalidArgument("norm: max_iterations must be >= 1");
  if (max_eiv_iterations < 1) return InvalidArgument("norm: max_eiv_iterations must be >= 1");
  if (!(step_tolerance > 0.0)) return InvalidArgument("norm: step_tolerance must be positive");
  if (!(accel_bias_prior_sigma_mps2 > 0.0)) {
    return InvalidArgument("norm: accel_bias_prior_sigma_mps2 must be positive");
  }
  if (static_row_stride < 1) return InvalidArgument("norm: static_row_stride must be >= 1");
  if (window_begin_s && window_end_s && !(*window_end_s > *window_begin_s)) {
    return InvalidArgument("norm: window_end_s must be after window_begin_s");
  }
  return Status::Ok();
}

std::string NormConstraintSummary::BriefReport() const {
  std::string s =
      fmt::format("norm: {} samples in {} stretch(es), excitation {:.1f}, {}", samples_used,
                  stretches, excitation, converged ? "fits converged" : "fits NOT converged");
  for (const NormSensorFit& f : sensors) {
    s += fmt::format("; {} |r| {:.4f} m ({}+{} it, rms {:.3g} m/s²{}{})", f.name,
                     f.r_in_sensor.norm(), f.lm_iterations, f.eiv_iterations, f.residual_rms_mps2,
                     f.reflected_start_won ? ", reflected start" : "",
                     f.ambiguous ? ", AMBIGUOUS" : "");
  }
  if (delta_from_data_rad)
    s += fmt::format("; a2 delta from data {:.5f} rad", *delta_from_data_rad);
  return s;
}

Result<NormConstraintResult> SolveNormConstraint(const Recording& recording,
                                                 const Calibration& calibration,
                                                 const NormConstraintOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const ChannelSet& have = recording.header.channels;
  ChannelSet need;
  need.gyro = true;
  need.accel[0] = true;
  ACCELPOS_RETURN_IF_ERROR(RequireChannels(have, need, kJob));
  ChannelSet use = need;
  for (int k = 1; k < kMaxAccelerometers; ++k) use.accel[k] = have.accel[k];
  ACCELPOS_ASSIGN_OR_RETURN(const SensorConverter conv,
                            SensorConverter::Create(calibration, recording.header.units, use));
  BatchChannelOptions bo;
  bo.sg_window_s = options.sg_window_s;
  bo.sg_order = options.sg_order;
  bo.initial_static_s = options.initial_static_s;
  bo.smooth_accelerometers = options.smooth_accelerometers;
  ACCELPOS_ASSIGN_OR_RETURN(const BatchChannels ch,
                            PrepareBatchChannels(recording, conv, use, bo, kJob));

  // Dynamic samples inside the window.
  Rows rows;
  NormConstraintResult out;
  NormConstraintSummary& sum = out.summary;
  sum.noise_measured = ch.noise_measured;
  sum.omega_noise_variance = ch.omega_noise_variance;
  sum.alpha_noise_variance = ch.alpha_noise_variance;
  sum.stretches = static_cast<int>(ch.stretches.size());
  std::size_t total = 0;
  for (const BatchStretch& st : ch.stretches) total += st.t_s.size();
  rows.w2.reserve(total);
  rows.alpha.reserve(total);
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!use.accel[k]) continue;
    rows.fx[k].reserve(total);
    rows.fy[k].reserve(total);
  }
  // Two passes: the dynamic rows (time order), then the static ones for the biases.
  for (int pass = 0; pass < (options.estimate_accel_bias ? 2 : 1); ++pass) {
    long long static_count = 0;
    for (const BatchStretch& st : ch.stretches) {
      for (Eigen::Index i = 0; i < st.t_s.size(); ++i) {
        const double t = st.t_s[i];
        if (options.window_begin_s && t < *options.window_begin_s) continue;
        if (options.window_end_s && t >= *options.window_end_s) continue;
        const double w2 = st.omega_sq[i], a = st.alpha_rad_s2[i];
        const double q2 = w2 * w2 + a * a;
        const bool dynamic =
            q2 >= options.min_sample_excitation_rad2_s2 * options.min_sample_excitation_rad2_s2;
        if (pass == 0 && dynamic) {
          rows.Push(w2, a, st, i, use);
          sum.excitation += q2 * ch.dt_s;
        } else if (pass == 1 && !dynamic && static_count++ % options.static_row_stride == 0) {
          rows.Push(w2, a, st, i, use);
        }
      }
    }
    if (pass == 0) rows.dynamic = rows.size();
  }
  sum.samples_used = static_cast<int>(rows.dynamic);
  sum.static_rows_used = static_cast<int>(rows.size() - rows.dynamic);
  if (rows.dynamic < 100 || sum.excitation < options.min_excitation_rad2_s3) {
    return FailedPrecondition(fmt::format(
        "{}: insufficient excitation (E = {:.3g} rad²/s³ over {} samples with sqrt(omega^4 + "
        "alpha^2) >= {}; needs E >= {} and >= 100 samples)",
        kJob, sum.excitation, rows.dynamic, options.min_sample_excitation_rad2_s2,
        options.min_excitation_rad2_s3));
  }

  // One fit per accelerometer (each is independent of delta and psi).
  const int max_lag = 2 * ch.window_samples;
  std::array<Mat2, kMaxAccelerometers> to_a1{};
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!use.accel[k]) continue;
    to_a1[k] = conv.SensorToA1(k);
    const bool mirrored = calibration.accelerometers[k] && calibration.accelerometers[k]->mirrored;
    sum.sensors.push_back(FitSensor(rows, k, mirrored ? -1.0 : 1.0, ch.gravity_mps2,
                                    ch.alpha_noise_variance, max_lag, options));
  }
  sum.converged = std::all_of(sum.sensors.begin(), sum.sensors.end(),
                              [](const NormSensorFit& f) { return f.converged; });
  const NormSensorFit& fit1 = sum.sensors[0];

  PositioningResult& r = out.result;
  r.method = "norm";
  const Vec2 p1 = fit1.r_in_sensor;  // a1's axes are the body frame: T_1 = I
  if (!use.accel[1]) {
    r.has_a2 = false;
    r.joint_in_a1 = -p1;
    r.distance_joint_a1_m = p1.norm();
    r.sigma.distance_joint_a1_m = NormSigma(p1, fit1.covariance);
    r.converged = sum.converged && SmallEnough(*r.sigma.distance_joint_a1_m, p1.norm());
  } else {
    const NormSensorFit& fit2 = sum.sensors[1];
    const AccelCalibration* cal2 =
        calibration.accelerometers[1] ? &*calibration.accelerometers[1] : nullptr;
    const bool mirrored2 = cal2 != nullptr && cal2->mirrored;
    // a2's delta from the gravity residuals: u1 = R(delta) M^m u2 on every used sample.
    {
      const Vec2 b1 = fit1.bias_mps2.value_or(Vec2::Zero());
      const Vec2 b2 = fit2.bias_mps2.value_or(Vec2::Zero());
      const double s2 = mirrored2 ? -1.0 : 1.0;
      double sdot = 0.0, scross = 0.0;
      for (std::size_t i = 0; i < rows.size(); ++i) {
        const Vec2 f1(rows.fx[0][i], rows.fy[0][i]), f2(rows.fx[1][i], rows.fy[1][i]);
        const Vec2 u1 = f1 - b1 - KMatrix(rows.w2[i], rows.alpha[i]) * p1;
        Vec2 u2 = f2 - b2 - KMatrix(rows.w2[i], s2 * rows.alpha[i]) * fit2.r_in_sensor;
        if (mirrored2) u2.y() = -u2.y();
        sdot += u2.dot(u1);
        scross += u2.x() * u1.y() - u2.y() * u1.x();
      }
      sum.delta_from_data_rad = std::atan2(scross, sdot);
    }
    const double delta2 = options.use_estimated_delta ? *sum.delta_from_data_rad
                                                      : (cal2 != nullptr ? cal2->delta_rad : 0.0);
    const Mat2 t2 = options.use_estimated_delta ? SensorToA1Matrix(delta2, mirrored2) : to_a1[1];
    const Vec2 p2 = t2 * fit2.r_in_sensor;
    const Mat2 c1 = fit1.covariance;
    const Mat2 c2 = t2 * fit2.covariance * t2.transpose();
    r.l_in_a1 = p2 - p1;
    r.r_in_a1 = 0.5 * (p1 + p2);
    r.DeriveFromLR();
    r.delta_rad = delta2;
    Mat2 cl = c1 + c2;
    if (!options.use_estimated_delta && cal2 != nullptr && cal2->delta_sigma_rad) {
      const Vec2 dp2 = J90() * p2;  // d(R(delta) v)/d delta = J R(delta) v
      cl += std::pow(*cal2->delta_sigma_rad, 2) * dp2 * dp2.transpose();
    }
    r.sigma.distance_a1_a2_m = NormSigma(r.l_in_a1, cl);
    r.sigma.distance_joint_a1_m = NormSigma(p1, c1);
    r.sigma.distance_joint_a2_m = NormSigma(p2, c2);
    r.converged = sum.converged && SmallEnough(*r.sigma.distance_a1_a2_m, r.distance_a1_a2_m) &&
                  SmallEnough(*r.sigma.distance_joint_a1_m, r.distance_joint_a1_m) &&
                  SmallEnough(*r.sigma.distance_joint_a2_m, r.distance_joint_a2_m);
    for (int k = 2; k < kMaxAccelerometers; ++k) {
      if (!use.accel[k]) continue;
      const auto it = std::find_if(sum.sensors.begin(), sum.sensors.end(),
                                   [&](const NormSensorFit& f) { return f.name == AccelName(k); });
      AccelPosition a;
      a.name = AccelName(k);
      const Vec2 pk = to_a1[k] * it->r_in_sensor;
      a.p_in_a1 = pk - p1;
      a.distance_joint_m = pk.norm();
      a.delta_rad = calibration.accelerometers[k]->delta_rad;
      a.mirrored = calibration.accelerometers[k]->mirrored;
      if (r.accelerometers.empty()) {  // formats.md: the list holds every one besides a1
        AccelPosition a2;
        a2.name = "a2";
        a2.p_in_a1 = r.l_in_a1;
        a2.distance_joint_m = r.distance_joint_a2_m;
        a2.delta_rad = delta2;
        a2.mirrored = mirrored2;
        r.accelerometers.push_back(a2);
      }
      r.accelerometers.push_back(a);
    }
  }
  nlohmann::json extra = nlohmann::json::object();
  extra["excitation"] = sum.excitation;
  extra["samples_used"] = sum.samples_used;
  if (sum.delta_from_data_rad) extra["delta_from_data_rad"] = *sum.delta_from_data_rad;
  r.extra = std::move(extra);
  sum.message = sum.BriefReport();
  if (!ch.noise_measured) sum.message += "; no initial static span: errors-in-variables off";
  for (const NormSensorFit& f : sum.sensors) {
    if (f.ambiguous) {
      sum.message += fmt::format(
          "; {}: a second minimum fits within 5 % (mirror across the line "
          "of circle centres): more varied motion needed",
          f.name);
    }
  }
  return out;
}

}  // namespace accelpos::positioning
