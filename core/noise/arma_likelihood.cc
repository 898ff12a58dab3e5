#include "core/noise/arma_likelihood.h"

#include <cmath>

#include <fmt/core.h>

#include "core/noise/arma_model.h"

namespace accelpos::noise {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;

Status CheckSeries(std::span<const double> x) {
  if (x.size() < 2) return InvalidArgument(fmt::format("arma: need ≥ 2 samples, got {}", x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i]))
      return InvalidArgument(fmt::format("arma: sample {} is not finite", i));
  }
  return Status::Ok();
}

// Fixed-gain part of the filter from sample t0 on: Σ v², v_t = x_t − a_0,
// a ← F a + K v. Written as a_i ← (φ_i − K_i) a_0 + K_i x_t + a_{i+1} so that the loop-carried
// dependency is one multiply-add per sample (the K_i x_t + a_{i+1} part is off the chain).
template <int R>
double SteadyStateSum(std::span<const double> x, size_t t0, const double* phi, const double* kg,
                      const double* st_in) {
  double c[R], kk[R], st[R + 1];
  for (int i = 0; i < R; ++i) {
    c[i] = phi[i] - kg[i];
    kk[i] = kg[i];
    st[i] = st_in[i];
  }
  st[R] = 0.0;
  double s0 = 0.0, s1 = 0.0;
  size_t t = t0;
  const size_t n = x.size();
  for (; t + 2 <= n; t += 2) {
    const double v0 = x[t] - st[0];
    s0 += v0 * v0;
    double a0 = st[0];
    for (int i = 0; i < R; ++i) st[i] = c[i] * a0 + (kk[i] * x[t] + st[i + 1]);
    const double v1 = x[t + 1] - st[0];
    s1 += v1 * v1;
    a0 = st[0];
    for (int i = 0; i < R; ++i) st[i] = c[i] * a0 + (kk[i] * x[t + 1] + st[i + 1]);
  }
  for (; t < n; ++t) {
    const double v = x[t] - st[0];
    s0 += v * v;
    const double a0 = st[0];
    for (int i = 0; i < R; ++i) st[i] = c[i] * a0 + (kk[i] * x[t] + st[i + 1]);
  }
  return s0 + s1;
}

// Kalman filter with σ² = 1: fills sum_log_f, sum_v2_over_f, steady_state_from.
Result<ArmaLikelihood> RunFilter(std::span<const double> x, const ArmaModel& model_in,
                                 const ArmaLikelihoodOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(CheckSeries(x));
  ArmaModel model = model_in;
  model.sigma2 = 1.0;
  ACCELPOS_ASSIGN_OR_RETURN(ArmaStateSpace ss, ToStateSpace(model));
  const int r = ss.dim;
  ArmaLikelihood out;
  out.n = static_cast<int64_t>(x.size());
  ArmaVector a = ArmaVector::Zero(r);
  ArmaMatrix p = ss.p0;
  ArmaVector k(r);
  double slf = 0.0, sv2 = 0.0;
  size_t t = 0;
  const size_t n = x.size();
  for (; t < n; ++t) {
    const double v = x[t] - a(0);
    const double f = p(0, 0);
    if (!(f > 0.0)) return Internal(fmt::format("arma: prediction variance {} at sample {}", f, t));
    slf += std::log(f);
    sv2 += v * v / f;
    k = ss.f * p.col(0) / f;
    a = ss.f * a + k * v;
    const ArmaMatrix p_next = ss.f * p * ss.f.transpose() + ss.q - f * k * k.transpose();
    const double change = (p_next - p).cwiseAbs().maxCoeff();
    p = p_next;
    if (options.steady_state_tolerance > 0.0 &&
        change <= options.steady_state_tolerance * p.cwiseAbs().maxCoeff()) {
      ++t;
      break;
    }
  }
  if (t < n) {
    out.steady_state_from = static_cast<int64_t>(t);
    const double f = p(0, 0);
    k = ss.f * p.col(0) / f;
    double phi[kMaxArmaStateDim] = {0, 0, 0, 0, 0};
    double kg[kMaxArmaStateDim] = {0, 0, 0, 0, 0};
    double st[kMaxArmaStateDim] = {0, 0, 0, 0, 0};
    for (int i = 0; i < r; ++i) {
      phi[i] = ss.f(i, 0);
      kg[i] = k(i);
      st[i] = a(i);
    }
    const double inv_f = 1.0 / f;
    double sv2_ss = 0.0;
    switch (r) {
      case 1:
        sv2_ss = SteadyStateSum<1>(x, t, phi, kg, st);
        break;
      case 2:
        sv2_ss = SteadyStateSum<2>(x, t, phi, kg, st);
        break;
      case 3:
        sv2_ss = SteadyStateSum<3>(x, t, phi, kg, st);
        break;
      case 4:
        sv2_ss = SteadyStateSum<4>(x, t, phi, kg, st);
        break;
      default:
        sv2_ss = SteadyStateSum<5>(x, t, phi, kg, st);
        break;
    }
    slf += static_cast<double>(n - static_cast<size_t>(out.steady_state_from)) * std::log(f);
    sv2 += sv2_ss * inv_f;
  }
  out.sum_log_f = slf;
  out.sum_v2_over_f = sv2;
  out.sigma2_hat = sv2 / static_cast<double>(n);
  return out;
}

}  // namespace

Status ArmaLikelihoodOptions::Validate() const {
  if (!(steady_state_tolerance >= 0.0 && steady_state_tolerance < 1e-3)) {
    return InvalidArgument(
        fmt::format("steady_state_tolerance must be in [0, 1e-3), got {}", steady_state_tolerance));
  }
  return Status::Ok();
}

Result<ArmaLikelihood> ArmaExactLogLikelihood(std::span<const double> x, const ArmaModel& model,
                                              const ArmaLikelihoodOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(ValidateArmaModel(model));
  ACCELPOS_ASSIGN_OR_RETURN(ArmaLikelihood l, RunFilter(x, model, options));
  const double n = static_cast<double>(l.n);
  l.loglik = -0.5 * (n * kLog2Pi + n * std::log(model.sigma2) + l.sum_log_f +
                     l.sum_v2_over_f / model.sigma2);
  return l;
}

Result<ArmaLikelihood> ArmaConcentratedLogLikelihood(std::span<const double> x,
                                                     const ArmaModel& model,
                                                     const ArmaLikelihoodOptions& options) {
  ArmaModel m = model;
  m.sigma2 = 1.0;
  ACCELPOS_RETURN_IF_ERROR(ValidateArmaModel(m));
  ACCELPOS_ASSIGN_OR_RETURN(ArmaLikelihood l, RunFilter(x, m, options));
  const double n = static_cast<double>(l.n);
  l.loglik = -0.5 * (n * (kLog2Pi + 1.0 + std::log(l.sigma2_hat)) + l.sum_log_f);
  return l;
}

Result<ArmaLikelihood> ArmaCssLogLikelihood(std::span<const double> x, const ArmaModel& model) {
  ArmaModel m = model;
  m.sigma2 = 1.0;
  ACCELPOS_RETURN_IF_ERROR(ValidateArmaModel(m));
  ACCELPOS_RETURN_IF_ERROR(CheckSeries(x));
  const size_t p = static_cast<size_t>(model.p), q = static_cast<size_t>(model.q);
  if (x.size() <= p + 1) return InvalidArgument("arma css: series shorter than p + 2");
  double e_hist[kMaxArmaOrder] = {0, 0, 0, 0};  // e_{n−1}, e_{n−2}, ...
  double ss = 0.0;
  for (size_t t = p; t < x.size(); ++t) {
    double e = x[t];
    for (size_t i = 0; i < p; ++i) e -= model.ar[i] * x[t - 1 - i];
    for (size_t j = 0; j < q; ++j) e -= model.ma[j] * e_hist[j];
    for (size_t j = q; j-- > 1;) e_hist[j] = e_hist[j - 1];
    if (q > 0) e_hist[0] = e;
    ss += e * e;
  }
  ArmaLikelihood l;
  l.n = static_cast<int64_t>(x.size());
  const double neff = static_cast<double>(x.size() - p);
  l.sigma2_hat = ss / neff;
  l.sum_v2_over_f = ss;
  l.loglik = -0.5 * neff * (kLog2Pi + std::log(l.sigma2_hat) + 1.0);
  return l;
}

}  // namespace accelpos::noise
