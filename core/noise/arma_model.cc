#include "core/noise/arma_model.h"

#include <cmath>

#include <fmt/core.h>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace accelpos::noise {

Status ValidateArmaModel(const ArmaModel& m) {
  if (m.p < 0 || m.p > kMaxArmaOrder || m.q < 0 || m.q > kMaxArmaOrder) {
    return InvalidArgument(
        fmt::format("arma: p = {}, q = {} must be in [0, {}]", m.p, m.q, kMaxArmaOrder));
  }
  if (static_cast<int>(m.ar.size()) != m.p) {
    return InvalidArgument(fmt::format("arma: ar has {} coefficients, p = {}", m.ar.size(), m.p));
  }
  if (static_cast<int>(m.ma.size()) != m.q) {
    return InvalidArgument(fmt::format("arma: ma has {} coefficients, q = {}", m.ma.size(), m.q));
  }
  for (size_t i = 0; i < m.ar.size(); ++i) {
    if (!std::isfinite(m.ar[i])) return InvalidArgument(fmt::format("arma: ar[{}] not finite", i));
  }
  for (size_t i = 0; i < m.ma.size(); ++i) {
    if (!std::isfinite(m.ma[i])) return InvalidArgument(fmt::format("arma: ma[{}] not finite", i));
  }
  if (!(m.sigma2 > 0.0) || !std::isfinite(m.sigma2)) {
    return InvalidArgument(fmt::format("arma: sigma2 must be positive, got {}", m.sigma2));
  }
  return Status::Ok();
}

ArmaMatrix SolveDiscreteLyapunov(const ArmaMatrix& f, const ArmaMatrix& q) {
  const auto r = f.rows();
  // vec(P) = (I − F ⊗ F)⁻¹ vec(Q).
  Eigen::MatrixXd a = Eigen::MatrixXd::Identity(r * r, r * r);
  for (Eigen::Index i = 0; i < r; ++i) {
    for (Eigen::Index j = 0; j < r; ++j) {
      a.block(i * r, j * r, r, r) -= f(i, j) * f;
    }
  }
  Eigen::VectorXd vq(r * r);
  for (Eigen::Index j = 0; j < r; ++j) vq.segment(j * r, r) = q.col(j);
  const Eigen::VectorXd vp = a.partialPivLu().solve(vq);
  ArmaMatrix p(r, r);
  for (Eigen::Index j = 0; j < r; ++j) p.col(j) = vp.segment(j * r, r);
  return 0.5 * (p + p.transpose());
}

std::vector<std::complex<double>> CompanionEigenvalues(std::span<const double> c) {
  const auto n = static_cast<Eigen::Index>(c.size());
  std::vector<std::complex<double>> out;
  if (n == 0) return out;
  Eigen::MatrixXd comp = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index i = 0; i < n; ++i) comp(0, i) = c[static_cast<size_t>(i)];
  for (Eigen::Index i = 1; i < n; ++i) comp(i, i - 1) = 1.0;
  Eigen::EigenSolver<Eigen::MatrixXd> es(comp, false);
  for (Eigen::Index i = 0; i < n; ++i) out.push_back(es.eigenvalues()(i));
  return out;
}

ArmaRootsCheck CheckArmaRoots(const ArmaModel& m) {
  ArmaRootsCheck r;
  r.ar_inverse_roots = CompanionEigenvalues(m.ar);
  std::vector<double> neg_ma(m.ma.size());
  for (size_t i = 0; i < m.ma.size(); ++i) neg_ma[i] = -m.ma[i];
  r.ma_inverse_roots = CompanionEigenvalues(neg_ma);
  for (const auto& z : r.ar_inverse_roots)
    r.max_ar_modulus = std::max(r.max_ar_modulus, std::abs(z));
  for (const auto& z : r.ma_inverse_roots)
    r.max_ma_modulus = std::max(r.max_ma_modulus, std::abs(z));
  r.stationary = r.max_ar_modulus < 1.0;
  r.invertible = r.max_ma_modulus < 1.0;
  return r;
}

Result<ArmaStateSpace> ToStateSpace(const ArmaModel& m) {
  ACCELPOS_RETURN_IF_ERROR(ValidateArmaModel(m));
  if (!CheckArmaRoots(m).stationary) {
    return FailedPrecondition("arma: the AR part is not stationary (an inverse root |z| >= 1)");
  }
  ArmaStateSpace ss;
  const int r = std::max(m.p, m.q + 1);
  ss.dim = r;
  ss.f = ArmaMatrix::Zero(r, r);
  for (int i = 0; i < m.p; ++i) ss.f(i, 0) = m.ar[static_cast<size_t>(i)];
  for (int i = 0; i + 1 < r; ++i) ss.f(i, i + 1) = 1.0;
  ss.g = ArmaVector::Zero(r);
  ss.g(0) = 1.0;
  for (int j = 0; j < m.q; ++j) ss.g(j + 1) = m.ma[static_cast<size_t>(j)];
  ss.h = ArmaRowVector::Zero(r);
  ss.h(0) = 1.0;
  ss.sigma2 = m.sigma2;
  ss.q = m.sigma2 * ss.g * ss.g.transpose();
  ss.p0 = SolveDiscreteLyapunov(ss.f, ss.q);
  return ss;
}

double ArmaSpectralDensity(const ArmaModel& m, double f) {
  const std::complex<double> z = std::polar(1.0, -2.0 * M_PI * f);
  std::complex<double> num = 1.0, den = 1.0, zk = 1.0;
  for (int k = 1; k <= std::max(m.p, m.q); ++k) {
    zk *= z;
    if (k <= m.q) num += m.ma[static_cast<size_t>(k - 1)] * zk;
    if (k <= m.p) den -= m.ar[static_cast<size_t>(k - 1)] * zk;
  }
  return m.sigma2 * std::norm(num) / std::norm(den);
}

Result<std::vector<double>> ArmaAutocovariance(const ArmaModel& m, int nlags) {
  if (nlags < 0) return InvalidArgument(fmt::format("nlags must be ≥ 0, got {}", nlags));
  ACCELPOS_ASSIGN_OR_RETURN(ArmaStateSpace ss, ToStateSpace(m));
  std::vector<double> g(static_cast<size_t>(nlags) + 1);
  ArmaMatrix fk_p = ss.p0;
  for (int k = 0; k <= nlags; ++k) {
    g[static_cast<size_t>(k)] = fk_p(0, 0);
    fk_p = ss.f * fk_p;
  }
  return g;
}

std::vector<double> ConstrainStationary(std::span<const double> u) {
  const size_t n = u.size();
  std::vector<double> prev(n, 0.0), cur(n, 0.0);
  for (size_t k = 0; k < n; ++k) {
    const double r = u[k] / std::sqrt(1.0 + u[k] * u[k]);
    for (size_t i = 0; i < k; ++i) cur[i] = prev[i] - r * prev[k - i - 1];
    cur[k] = r;
    prev = cur;
  }
  // statsmodels returns −y[n−1]; with its sign of the recursion that equals Durbin–Levinson's
  // φ here (we use φ_i = φ_i − r φ_{k−i}, φ_kk = r directly).
  return cur;
}

std::vector<double> UnconstrainStationary(std::span<const double> c) {
  const size_t n = c.size();
  std::vector<double> phi(c.begin(), c.end()), r(n, 0.0);
  for (size_t k = n; k-- > 0;) {
    const double kk = phi[k];
    r[k] = kk;
    std::vector<double> lower(k);
    for (size_t i = 0; i < k; ++i) lower[i] = (phi[i] + kk * phi[k - i - 1]) / (1.0 - kk * kk);
    phi.assign(lower.begin(), lower.end());
  }
  std::vector<double> u(n);
  for (size_t k = 0; k < n; ++k) u[k] = r[k] / std::sqrt(1.0 - r[k] * r[k]);
  return u;
}

}  // namespace accelpos::noise
