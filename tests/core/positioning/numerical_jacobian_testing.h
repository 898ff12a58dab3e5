#pragma once
// Central-difference Jacobian for the positioning tests: J(i, j) = (f(x + h e_j) − f(x − h e_j))
// / (2 h_j), h_j = step · max(1, |x_j|). Truncation error O(h²·f'''), rounding O(eps·|f|/h).
#include <algorithm>
#include <cmath>

#include <Eigen/Core>

namespace accelpos::positioning::testing {

template <int M, int N, typename F>
Eigen::Matrix<double, M, N> NumericalJacobian(const F& f, const Eigen::Matrix<double, N, 1>& x,
                                              double step = 1e-6) {
  Eigen::Matrix<double, M, N> j;
  for (int c = 0; c < N; ++c) {
    const double h = step * std::max(1.0, std::abs(x[c]));
    Eigen::Matrix<double, N, 1> xp = x, xm = x;
    xp[c] += h;
    xm[c] -= h;
    j.col(c) = (f(xp) - f(xm)) / (2.0 * h);
  }
  return j;
}

}  // namespace accelpos::positioning::testing
