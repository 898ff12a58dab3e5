#include "core/noise/nnls.h"

#include <cmath>

#include <fmt/core.h>
#include <Eigen/QR>

namespace accelpos::noise {
namespace {

// Least squares on the passive columns only; the other entries are zero.
Eigen::VectorXd SolvePassive(const Eigen::MatrixXd& a, const Eigen::VectorXd& b,
                             const Eigen::Array<bool, Eigen::Dynamic, 1>& passive) {
  const Eigen::Index n = a.cols();
  std::vector<Eigen::Index> idx;
  for (Eigen::Index j = 0; j < n; ++j) {
    if (passive(j)) idx.push_back(j);
  }
  Eigen::MatrixXd ap(a.rows(), static_cast<Eigen::Index>(idx.size()));
  for (size_t k = 0; k < idx.size(); ++k) ap.col(static_cast<Eigen::Index>(k)) = a.col(idx[k]);
  const Eigen::VectorXd zp = ap.colPivHouseholderQr().solve(b);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
  for (size_t k = 0; k < idx.size(); ++k) z(idx[k]) = zp(static_cast<Eigen::Index>(k));
  return z;
}

}  // namespace

Result<NnlsResult> SolveNnls(const Eigen::MatrixXd& a, const Eigen::VectorXd& b,
                             int max_iterations) {
  if (a.rows() != b.size()) {
    return InvalidArgument(fmt::format("nnls: A has {} rows but b has {}", a.rows(), b.size()));
  }
  if (!a.allFinite() || !b.allFinite()) return InvalidArgument("nnls: A or b not finite");
  const Eigen::Index n = a.cols();
  if (max_iterations <= 0) max_iterations = static_cast<int>(3 * n + 10);
  NnlsResult r;
  r.x = Eigen::VectorXd::Zero(n);
  r.passive = Eigen::Array<bool, Eigen::Dynamic, 1>::Constant(n, false);
  // Dual-feasibility tolerance scaled to the problem (Lawson–Hanson use a similar bound).
  const double tol = 10.0 * std::numeric_limits<double>::epsilon() * a.norm() *
                     std::max(1.0, b.norm()) * static_cast<double>(std::max(a.rows(), n));
  int iter = 0;
  while (iter < max_iterations) {
    const Eigen::VectorXd w = a.transpose() * (b - a * r.x);
    Eigen::Index t = -1;
    double w_max = tol;
    for (Eigen::Index j = 0; j < n; ++j) {
      if (!r.passive(j) && w(j) > w_max) {
        w_max = w(j);
        t = j;
      }
    }
    if (t < 0) {
      r.summary.converged = true;
      break;
    }
    r.passive(t) = true;
    // Inner loop: step back towards the feasible region until the passive solution is > 0.
    while (iter++ < max_iterations) {
      const Eigen::VectorXd z = SolvePassive(a, b, r.passive);
      bool feasible = true;
      for (Eigen::Index j = 0; j < n; ++j) feasible &= !r.passive(j) || z(j) > 0.0;
      if (feasible) {
        r.x = z;
        break;
      }
      double alpha = 1.0;
      for (Eigen::Index j = 0; j < n; ++j) {
        if (r.passive(j) && z(j) <= 0.0) alpha = std::min(alpha, r.x(j) / (r.x(j) - z(j)));
      }
      r.x += alpha * (z - r.x);
      for (Eigen::Index j = 0; j < n; ++j) {
        if (r.passive(j) && r.x(j) <= tol) {
          r.passive(j) = false;
          r.x(j) = 0.0;
        }
      }
    }
  }
  r.summary.iterations = iter;
  r.summary.residual_norm = (a * r.x - b).norm();
  return r;
}

}  // namespace accelpos::noise
