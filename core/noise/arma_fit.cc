#include "core/noise/arma_fit.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include <fmt/core.h>
#include <Eigen/Cholesky>

#include "core/noise/acf.h"
#include "core/noise/arma_likelihood.h"

namespace accelpos::noise {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Scales the polynomial's inverse roots by `factor` (c_i ← c_i·factor^i) until they are
// inside the unit circle with a margin; keeps the HR start feasible for the transform.
void ShrinkIntoUnitCircle(std::vector<double>& c, bool negate_for_roots) {
  constexpr double kMaxModulus = 0.99;
  for (int iter = 0; iter < 200; ++iter) {
    std::vector<double> test = c;
    if (negate_for_roots) {
      for (double& v : test) v = -v;
    }
    double mod = 0.0;
    for (const auto& z : CompanionEigenvalues(test)) mod = std::max(mod, std::abs(z));
    if (mod < kMaxModulus) return;
    double f = 1.0;
    for (double& v : c) {
      f *= 0.95;
      v *= f;
    }
  }
}

// BFGS with central-difference gradients and Armijo backtracking (Nocedal & Wright, Alg. 6.1).
struct BfgsOutcome {
  Eigen::VectorXd u;
  double f = kInf;
  int iterations = 0;
  int evaluations = 0;
  bool converged = false;
  std::string message;
};

BfgsOutcome MinimiseBfgs(const std::function<double(const Eigen::VectorXd&)>& fn, Eigen::VectorXd u,
                         int max_iterations, double gtol) {
  BfgsOutcome out;
  const Eigen::Index n = u.size();
  auto eval = [&](const Eigen::VectorXd& v) {
    ++out.evaluations;
    return fn(v);
  };
  auto gradient = [&](const Eigen::VectorXd& v) {
    Eigen::VectorXd g(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double h = 1e-5 * std::max(1.0, std::abs(v(i)));
      Eigen::VectorXd vp = v, vm = v;
      vp(i) += h;
      vm(i) -= h;
      g(i) = (eval(vp) - eval(vm)) / (2.0 * h);
    }
    return g;
  };
  double f = eval(u);
  if (!std::isfinite(f)) {
    out.message = "objective not finite at the start";
    out.u = u;
    return out;
  }
  Eigen::VectorXd g = gradient(u);
  Eigen::MatrixXd hinv = Eigen::MatrixXd::Identity(n, n);
  bool scaled = false;
  for (int it = 0; it < max_iterations; ++it) {
    out.iterations = it + 1;
    if (g.lpNorm<Eigen::Infinity>() < gtol) {
      out.converged = true;
      out.message = "gradient below tolerance";
      break;
    }
    Eigen::VectorXd d = -hinv * g;
    if (g.dot(d) >= 0) {  // not a descent direction: reset
      hinv.setIdentity();
      d = -g;
    }
    // Keep steps in the unconstrained space moderate (u = ±3 is already |PACF| = 0.95).
    const double dn = d.norm();
    if (dn > 2.0) d *= 2.0 / dn;
    double alpha = 1.0, f_new = kInf;
    Eigen::VectorXd u_new;
    for (int ls = 0; ls < 40; ++ls) {
      u_new = u + alpha * d;
      f_new = eval(u_new);
      if (std::isfinite(f_new) && f_new <= f + 1e-4 * alpha * g.dot(d)) break;
      alpha *= 0.5;
    }
    if (!(f_new <= f)) {
      out.converged = g.lpNorm<Eigen::Infinity>() < 100 * gtol;
      out.message = "line search made no progress";
      break;
    }
    const Eigen::VectorXd g_new = gradient(u_new);
    const Eigen::VectorXd s = u_new - u, y = g_new - g;
    const double sy = s.dot(y);
    if (sy > 1e-300) {
      if (!scaled) {
        hinv *= sy / y.dot(y);
        scaled = true;
      }
      const double rho = 1.0 / sy;
      const Eigen::MatrixXd i_n = Eigen::MatrixXd::Identity(n, n);
      hinv = (i_n - rho * s * y.transpose()) * hinv * (i_n - rho * y * s.transpose()) +
             rho * s * s.transpose();
    }
    const double df = f - f_new;
    u = u_new;
    f = f_new;
    g = g_new;
    if (df < 1e-16 * std::max(1.0, std::abs(f)) && g.lpNorm<Eigen::Infinity>() < 100 * gtol) {
      out.converged = true;
      out.message = "objective change below tolerance";
      break;
    }
  }
  if (out.message.empty()) out.message = "iteration limit";
  out.u = u;
  out.f = f;
  return out;
}

ArmaModel FromUnconstrained(const Eigen::VectorXd& u, int p, int q) {
  ArmaModel m;
  m.p = p;
  m.q = q;
  std::vector<double> ua(u.data(), u.data() + p), um(u.data() + p, u.data() + p + q);
  m.ar = ConstrainStationary(ua);
  m.ma = ConstrainStationary(um);
  for (double& b : m.ma) b = -b;
  m.sigma2 = 1.0;
  return m;
}

Eigen::VectorXd ToUnconstrained(const ArmaModel& m) {
  Eigen::VectorXd u(m.p + m.q);
  const std::vector<double> ua = UnconstrainStationary(m.ar);
  std::vector<double> neg_ma(m.ma.size());
  for (size_t i = 0; i < m.ma.size(); ++i) neg_ma[i] = -m.ma[i];
  const std::vector<double> um = UnconstrainStationary(neg_ma);
  for (int i = 0; i < m.p; ++i) u(i) = ua[static_cast<size_t>(i)];
  for (int j = 0; j < m.q; ++j) u(m.p + j) = um[static_cast<size_t>(j)];
  return u;
}

}  // namespace

Status ArmaFitOptions::Validate() const {
  if (long_ar_order < 0 || long_ar_order > 200) {
    return InvalidArgument(fmt::format("long_ar_order must be in [0, 200], got {}", long_ar_order));
  }
  if (max_iterations < 0) return InvalidArgument("max_iterations must be ≥ 0");
  if (!(gradient_tolerance > 0.0)) return InvalidArgument("gradient_tolerance must be positive");
  return ArmaLikelihoodOptions{steady_state_tolerance}.Validate();
}

double ArmaFit::Criterion(InformationCriterion c) const {
  switch (c) {
    case InformationCriterion::kAic:
      return aic;
    case InformationCriterion::kBic:
      return bic;
    case InformationCriterion::kHqic:
      return hqic;
    case InformationCriterion::kSeedAic:
      return seed_aic;
  }
  return aic;
}

std::vector<std::pair<int, int>> SeedCandidateOrders() {
  std::vector<std::pair<int, int>> c = {{1, 0}, {2, 0}, {3, 0}, {4, 0}, {1, 1}};
  for (int p = 2; p <= 4; ++p) {
    for (int q = 1; q <= p; ++q) c.emplace_back(p, q);
  }
  return c;
}

Result<ArmaModel> HannanRissanen(std::span<const double> x, int p, int q, int long_ar_order) {
  const size_t n = x.size();
  ArmaModel m;
  m.p = p;
  m.q = q;
  m.ar.assign(static_cast<size_t>(p), 0.0);
  m.ma.assign(static_cast<size_t>(q), 0.0);
  const int ar_order = q == 0 ? p : long_ar_order;
  ACCELPOS_ASSIGN_OR_RETURN(std::vector<double> gamma, Autocovariance(x, ar_order, false));
  if (!(gamma[0] > 0)) return InvalidArgument("arma: the series is constant");
  const DurbinLevinsonResult dl = DurbinLevinson(gamma, ar_order);
  if (q == 0) {  // Yule–Walker is the AR start: stationary by construction
    m.ar = dl.phi;
    m.sigma2 = dl.sigma2;
    return m;
  }
  std::vector<double> e(n, 0.0);
  const auto mo = static_cast<size_t>(ar_order);
  for (size_t t = mo; t < n; ++t) {
    double v = x[t];
    for (size_t i = 0; i < mo; ++i) v -= dl.phi[i] * x[t - 1 - i];
    e[t] = v;
  }
  const int k = p + q;
  Eigen::MatrixXd ztz = Eigen::MatrixXd::Zero(k, k);
  Eigen::VectorXd ztx = Eigen::VectorXd::Zero(k);
  Eigen::VectorXd z(k);
  const size_t t0 = mo + static_cast<size_t>(q);
  double xx = 0.0;
  for (size_t t = t0; t < n; ++t) {
    for (int i = 0; i < p; ++i) z(i) = x[t - 1 - static_cast<size_t>(i)];
    for (int j = 0; j < q; ++j) z(p + j) = e[t - 1 - static_cast<size_t>(j)];
    ztz.selfadjointView<Eigen::Lower>().rankUpdate(z);
    ztx += z * x[t];
    xx += x[t] * x[t];
  }
  ztz = ztz.selfadjointView<Eigen::Lower>();
  const Eigen::VectorXd beta = ztz.ldlt().solve(ztx);
  if (!beta.allFinite()) return Internal("arma: Hannan-Rissanen regression is singular");
  for (int i = 0; i < p; ++i) m.ar[static_cast<size_t>(i)] = beta(i);
  for (int j = 0; j < q; ++j) m.ma[static_cast<size_t>(j)] = beta(p + j);
  const double rss = xx - beta.dot(ztx);
  m.sigma2 = std::max(rss / static_cast<double>(n - t0), 1e-300);
  ShrinkIntoUnitCircle(m.ar, false);
  ShrinkIntoUnitCircle(m.ma, true);
  return m;
}

Result<ArmaFit> FitArma(std::span<const double> x_in, int p, int q, const ArmaFitOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (p < 0 || q < 0 || p > kMaxArmaOrder || q > kMaxArmaOrder || p + q == 0) {
    return InvalidArgument(
        fmt::format("arma: order ({}, {}) outside 0..{} or (0,0)", p, q, kMaxArmaOrder));
  }
  const size_t n = x_in.size();
  const int long_ar = options.long_ar_order > 0
                          ? options.long_ar_order
                          : std::min(std::max(20, 2 * (p + q)), static_cast<int>(n / 10));
  if (n < 10 * static_cast<size_t>(p + q + 1) || long_ar < p + q) {
    return InvalidArgument(fmt::format("arma: {} samples are too few for ARMA({},{})", n, p, q));
  }
  ArmaFit fit;
  fit.n = static_cast<int64_t>(n);
  std::vector<double> x(x_in.begin(), x_in.end());
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i]))
      return InvalidArgument(fmt::format("arma: sample {} is not finite", i));
  }
  if (options.demean) {
    long double s = 0;
    for (double v : x) s += v;
    fit.mean = static_cast<double>(s / static_cast<long double>(n));
    for (double& v : x) v -= fit.mean;
  }
  ArmaModel start;
  if (options.start.has_value()) {
    start = *options.start;
    start.sigma2 = 1.0;
    ACCELPOS_RETURN_IF_ERROR(ValidateArmaModel(start));
    const ArmaRootsCheck rc = CheckArmaRoots(start);
    if (start.p != p || start.q != q || !rc.stationary || !rc.invertible) {
      return InvalidArgument(
          fmt::format("arma: start model must be a stationary, invertible ARMA({},{})", p, q));
    }
  } else {
    ACCELPOS_ASSIGN_OR_RETURN(start, HannanRissanen(x, p, q, long_ar));
  }
  const ArmaLikelihoodOptions lopt{options.steady_state_tolerance};
  ACCELPOS_ASSIGN_OR_RETURN(ArmaLikelihood l0, ArmaConcentratedLogLikelihood(x, start, lopt));
  fit.summary.start_loglik = l0.loglik;
  ArmaModel est = start;
  if (options.estimator != ArmaEstimator::kHannanRissanen) {
    const double nd = static_cast<double>(n);
    const bool css = options.estimator == ArmaEstimator::kCss;
    auto objective = [&](const Eigen::VectorXd& u) {
      const ArmaModel m = FromUnconstrained(u, p, q);
      auto l = css ? ArmaCssLogLikelihood(x, m) : ArmaConcentratedLogLikelihood(x, m, lopt);
      return l.ok() ? -l->loglik / nd : kInf;
    };
    const BfgsOutcome bo = MinimiseBfgs(objective, ToUnconstrained(start), options.max_iterations,
                                        options.gradient_tolerance);
    est = FromUnconstrained(bo.u, p, q);
    fit.summary.converged = bo.converged;
    fit.summary.iterations = bo.iterations;
    fit.summary.objective_evaluations = bo.evaluations;
    fit.summary.message = bo.message;
  } else {
    fit.summary.converged = true;
    fit.summary.message = "Hannan-Rissanen estimate";
  }
  ACCELPOS_ASSIGN_OR_RETURN(ArmaLikelihood l, ArmaConcentratedLogLikelihood(x, est, lopt));
  est.sigma2 = l.sigma2_hat;
  fit.model = est;
  fit.loglik = l.loglik;
  const double k = static_cast<double>(p + q + 1), nd = static_cast<double>(n);
  fit.aic = -2.0 * fit.loglik + 2.0 * k;
  fit.bic = -2.0 * fit.loglik + k * std::log(nd);
  fit.hqic = -2.0 * fit.loglik + 2.0 * k * std::log(std::log(nd));
  fit.seed_aic = nd * std::log(est.sigma2) + 2.0 * static_cast<double>(p + q);
  fit.roots = CheckArmaRoots(est);
  return fit;
}

Result<ArmaSelection> SelectArmaOrder(std::span<const double> x,
                                      const std::vector<std::pair<int, int>>& candidates,
                                      InformationCriterion criterion,
                                      const ArmaFitOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (candidates.empty()) return InvalidArgument("arma selection: no candidate orders");
  ArmaSelection sel;
  sel.criterion = criterion;
  for (const auto& [p, q] : candidates) {
    Result<ArmaFit> f = FitArma(x, p, q, options);
    if (!f.ok()) {
      if (f.status().code() == StatusCode::kInvalidArgument &&
          f.status().message().find("not finite") != std::string::npos) {
        return f.status();
      }
      sel.skipped.push_back(fmt::format("ARMA({},{}): {}", p, q, f.status().ToString()));
      continue;
    }
    sel.fits.push_back(std::move(f).value());
  }
  if (sel.fits.empty()) return FailedPrecondition("arma selection: every candidate failed");
  for (size_t i = 1; i < sel.fits.size(); ++i) {
    if (sel.fits[i].Criterion(criterion) < sel.fits[sel.best].Criterion(criterion)) sel.best = i;
  }
  return sel;
}

}  // namespace accelpos::noise
