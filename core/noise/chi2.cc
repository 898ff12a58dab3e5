#include "core/noise/chi2.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace accelpos::noise {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kTiny = 1e-300;  // Lentz's guard against a zero denominator
constexpr int kMaxTerms = 100000;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

// ln of x^a e^-x / Γ(a), the common prefactor of the series and the continued fraction.
double LogPrefactor(double a, double x) { return a * std::log(x) - x - std::lgamma(a); }

double GammaPSeries(double a, double x) {
  double ap = a, term = 1.0 / a, sum = term;
  for (int n = 0; n < kMaxTerms; ++n) {
    ap += 1.0;
    term *= x / ap;
    sum += term;
    if (std::abs(term) < std::abs(sum) * kEps) break;
  }
  return sum * std::exp(LogPrefactor(a, x));
}

double GammaQContinuedFraction(double a, double x) {
  double b = x + 1.0 - a, c = 1.0 / kTiny, d = 1.0 / b, h = d;
  for (int i = 1; i < kMaxTerms; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < kEps) break;
  }
  return std::exp(LogPrefactor(a, x)) * h;
}

}  // namespace

double RegularizedGammaP(double a, double x) {
  if (!(a > 0.0) || !(x >= 0.0)) return kNaN;
  if (x == 0.0) return 0.0;
  if (std::isinf(x)) return 1.0;
  return x < a + 1.0 ? GammaPSeries(a, x) : 1.0 - GammaQContinuedFraction(a, x);
}

double RegularizedGammaQ(double a, double x) {
  if (!(a > 0.0) || !(x >= 0.0)) return kNaN;
  if (x == 0.0) return 1.0;
  if (std::isinf(x)) return 0.0;
  return x < a + 1.0 ? 1.0 - GammaPSeries(a, x) : GammaQContinuedFraction(a, x);
}

double InverseRegularizedGammaP(double a, double p) {
  if (!(a > 0.0) || !(p >= 0.0 && p <= 1.0)) return kNaN;
  if (p == 0.0) return 0.0;
  if (p == 1.0) return std::numeric_limits<double>::infinity();
  const bool upper = p > 0.5;
  const double target = upper ? 1.0 - p : p;
  // F(u) increases with u = ln x: P − p in the lower tail, (1 − p) − Q in the upper one.
  auto residual = [&](double u) {
    const double x = std::exp(u);
    return upper ? target - RegularizedGammaQ(a, x) : RegularizedGammaP(a, x) - target;
  };
  // Starting value: Wilson–Hilferty for a > 1, the small-a form of NR's invgammp otherwise.
  double x0;
  if (a > 1.0) {
    const double z = NormalQuantile(p);
    const double t = 1.0 - 1.0 / (9.0 * a) + z / (3.0 * std::sqrt(a));
    x0 = a * t * t * t;
    if (!(x0 > 0.0)) x0 = a * 1e-3;
  } else {
    const double t = 1.0 - a * (0.253 + a * 0.12);
    x0 = p < t ? std::pow(p / t, 1.0 / a) : 1.0 - std::log1p(-(p - t) / (1.0 - t));
    if (!(x0 > 0.0)) x0 = std::exp(std::log(p * std::tgamma(a + 1.0)) / a);
  }
  double u = std::log(std::max(x0, 1e-300));
  // Bracket in u.
  double lo = u - 1.0, hi = u + 1.0;
  for (int i = 0; i < 200 && residual(lo) > 0.0; ++i) lo -= (u - lo) + 1.0;
  for (int i = 0; i < 200 && residual(hi) < 0.0; ++i) hi += (hi - u) + 1.0;
  for (int iter = 0; iter < 200; ++iter) {
    const double f = residual(u);
    if (f == 0.0) break;
    if (f < 0.0)
      lo = u;
    else
      hi = u;
    const double x = std::exp(u);
    // dF/du = x · density = exp(a ln x − x − lnΓ(a)).
    const double dfdu = std::exp(LogPrefactor(a, x));
    double next = u - f / dfdu;
    if (!(next > lo && next < hi) || !std::isfinite(next)) next = 0.5 * (lo + hi);
    if (std::abs(next - u) < 1e-15 * std::max(1.0, std::abs(u))) {
      u = next;
      break;
    }
    u = next;
    if (hi - lo < 1e-15 * std::max(1.0, std::abs(u))) break;
  }
  return std::exp(u);
}

double Chi2Cdf(double x, double dof) {
  return x <= 0 ? 0.0 : RegularizedGammaP(0.5 * dof, 0.5 * x);
}
double Chi2Sf(double x, double dof) { return x <= 0 ? 1.0 : RegularizedGammaQ(0.5 * dof, 0.5 * x); }
double Chi2Quantile(double p, double dof) { return 2.0 * InverseRegularizedGammaP(0.5 * dof, p); }

double NormalCdf(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }
double NormalSf(double z) { return 0.5 * std::erfc(z / std::sqrt(2.0)); }

double NormalQuantile(double p) {
  if (!(p >= 0.0 && p <= 1.0)) return kNaN;
  if (p == 0.0) return -std::numeric_limits<double>::infinity();
  if (p == 1.0) return std::numeric_limits<double>::infinity();
  // P. J. Acklam, "An algorithm for computing the inverse normal cumulative distribution
  // function" (2003): coefficients of the central and tail rational approximations.
  static constexpr double a[] = {-3.969683028665376e+01, 2.209460984245205e+02,
                                 -2.759285104469687e+02, 1.383577518672690e+02,
                                 -3.066479806614716e+01, 2.506628277459239e+00};
  static constexpr double b[] = {-5.447609879822406e+01, 1.615858368580409e+02,
                                 -1.556989798598866e+02, 6.680131188771972e+01,
                                 -1.328068155288572e+01};
  static constexpr double c[] = {-7.784894002430293e-03, -3.223964580411365e-01,
                                 -2.400758277161838e+00, -2.549732539343734e+00,
                                 4.374664141464968e+00,  2.938163982698783e+00};
  static constexpr double d[] = {7.784695709041462e-03, 3.224671290700398e-01,
                                 2.445134137142996e+00, 3.754408661907416e+00};
  constexpr double kLow = 0.02425;
  double x;
  if (p < kLow || p > 1.0 - kLow) {
    const double q = std::sqrt(-2.0 * std::log(p < kLow ? p : 1.0 - p));
    x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
    if (p > 1.0 - kLow) x = -x;
  } else {
    const double q = p - 0.5, r = q * q;
    x = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
  }
  // Halley refinement; the tail residual is taken on the side where it has no cancellation.
  const double e = x < 0 ? NormalCdf(x) - p : (1.0 - p) - NormalSf(x);
  const double u = e * std::sqrt(2.0 * M_PI) * std::exp(0.5 * x * x);
  return x - u / (1.0 + 0.5 * x * u);
}

}  // namespace accelpos::noise
