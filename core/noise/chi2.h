#pragma once
// Special functions for the noise statistics: the regularised incomplete gamma function and
// its inverse (for χ² confidence intervals on Allan variances, positioning-math.md §8), the
// χ² distribution and the normal distribution (CDF and quantile). Written here because core
// may not depend on Boost (developers' guide).

namespace accelpos::noise {

// P(a, x) = γ(a, x) / Γ(a), a > 0, x ≥ 0. Series for x < a + 1, Lentz's continued fraction
// for Q otherwise (Numerical Recipes 3rd ed. §6.2). NaN for invalid arguments.
double RegularizedGammaP(double a, double x);
// Q(a, x) = 1 − P(a, x), computed directly (no cancellation in the upper tail).
double RegularizedGammaQ(double a, double x);
// x with P(a, x) = p, 0 ≤ p ≤ 1. Newton on u = ln x (so tiny quantiles converge), safeguarded
// by bisection on a bracket; the upper tail (p > 1/2) is solved on Q to keep precision.
double InverseRegularizedGammaP(double a, double p);

double Chi2Cdf(double x, double dof);
double Chi2Sf(double x, double dof);
// Quantile of χ²(dof): 2·P⁻¹(dof/2, p). dof may be fractional (equivalent degrees of
// freedom of overlapping Allan variances are).
double Chi2Quantile(double p, double dof);

double NormalCdf(double z);
double NormalSf(double z);
// Acklam's rational approximation (relative error 1.15e-9) refined by one Halley step on
// erfc, giving full double precision over (0, 1); ±inf at 0 and 1, NaN outside.
double NormalQuantile(double p);

}  // namespace accelpos::noise
