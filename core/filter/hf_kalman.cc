#include "core/filter/hf_kalman.h"

#include <cmath>
#include <complex>
#include <vector>

#include <fmt/format.h>
#include <Eigen/Dense>

#include "core/noise/arma_model.h"
#include "core/signal/fft.h"

namespace accelpos::filter {

using Mat =
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxHfStateDim, kMaxHfStateDim>;
using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxHfStateDim, 1>;

Status HfModelOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(noise::ValidateArmaModel(arma));
  if (!(q_s >= 0.0) || !std::isfinite(q_s)) return InvalidArgument("q_s: must be finite, >= 0");
  if (!(measurement_variance >= 0.0) || !std::isfinite(measurement_variance)) {
    return InvalidArgument("measurement_variance: must be finite, >= 0");
  }
  if (max_riccati_iterations < 1) return InvalidArgument("max_riccati_iterations: must be >= 1");
  if (!(riccati_tolerance > 0.0)) return InvalidArgument("riccati_tolerance: must be > 0");
  return Status::Ok();
}

Result<HfKalmanFilter> HfKalmanFilter::Create(const HfModelOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_ASSIGN_OR_RETURN(noise::ArmaStateSpace ss, noise::ToStateSpace(options.arma));
  const int r = ss.dim;
  const int n = 1 + r;
  Mat f = Mat::Zero(n, n), q = Mat::Zero(n, n), p = Mat::Zero(n, n);
  Vec h = Vec::Zero(n);
  f(0, 0) = 1.0;
  f.block(1, 1, r, r) = ss.f;
  q(0, 0) = options.q_s;
  q.block(1, 1, r, r) = ss.q;
  h(0) = 1.0;
  h(1) = 1.0;  // H_arma = [1, 0, ...]
  // Start: the scalar random walk in white noise of the ARMA variance + R, and the ARMA
  // state's stationary covariance.
  const double v = ss.p0(0, 0) + options.measurement_variance;
  const double qs = options.q_s;
  p(0, 0) = 0.5 * (qs + std::sqrt(qs * qs + 4.0 * qs * v));
  p.block(1, 1, r, r) = ss.p0;
  Vec k = Vec::Zero(n), k_prev = Vec::Constant(n, 1e300);
  HfKalmanSummary summary;
  summary.state_dim = n;
  for (int it = 0; it < options.max_riccati_iterations; ++it) {
    const Mat pp = f * p * f.transpose() + q;  // predicted covariance
    const Vec ph = pp * h;
    const double s = h.dot(ph) + options.measurement_variance;
    if (!(s > 0.0)) return FailedPrecondition("innovation variance is 0: set R or an ARMA sigma2");
    k = ph / s;
    p = pp - k * ph.transpose();
    p = 0.5 * (p + p.transpose());
    summary.riccati_iterations = it + 1;
    const double scale = std::max(k.cwiseAbs().maxCoeff(), 1e-300);
    if ((k - k_prev).cwiseAbs().maxCoeff() <= options.riccati_tolerance * scale) {
      summary.converged = true;
      break;
    }
    k_prev = k;
  }
  HfKalmanFilter filter;
  filter.dim_ = n;
  for (int i = 0; i < n; ++i) {
    filter.k_[i] = k(i);
    for (int j = 0; j < n; ++j) filter.f_[i][j] = f(i, j);
  }
  summary.gain_s = k(0);
  summary.message =
      fmt::format("steady-state gain after {} Riccati iterations{}", summary.riccati_iterations,
                  summary.converged ? "" : " (not converged)");
  filter.summary_ = summary;
  return filter;
}

Result<Eigen::VectorXd> HfWiener(const Eigen::Ref<const Eigen::VectorXd>& y,
                                 const HfModelOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const Eigen::Index n = y.size();
  if (n < 2) return InvalidArgument("y: needs at least 2 samples");
  int l = 1;
  while (l < 2 * n) l *= 2;
  ACCELPOS_ASSIGN_OR_RETURN(signal::Fft fft, signal::Fft::Create(l));
  std::vector<std::complex<double>> buf(l, 0.0);
  for (Eigen::Index i = 0; i < n; ++i) buf[i] = y(i);
  fft.Forward(buf.data(), buf.data());
  constexpr double kTwoPi = 6.283185307179586;
  for (int j = 0; j < l; ++j) {
    const double fc = (j <= l / 2 ? j : j - l) / static_cast<double>(l);  // cycles/sample
    const double noise =
        noise::ArmaSpectralDensity(options.arma, fc) + options.measurement_variance;
    const double d = 2.0 - 2.0 * std::cos(kTwoPi * fc);  // |1 − e^{−i2πf}|²
    // S_s/(S_s + S_n) = q/(q + d·S_n); at DC (d = 0) the random walk dominates: gain 1.
    const double denom = options.q_s + d * noise;
    const double g = denom > 0.0 ? options.q_s / denom : 0.0;
    buf[j] *= g;
  }
  fft.Inverse(buf.data(), buf.data());
  Eigen::VectorXd out(n);
  for (Eigen::Index i = 0; i < n; ++i) out(i) = buf[i].real();
  return out;
}

}  // namespace accelpos::filter
