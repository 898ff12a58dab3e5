#pragma once
// Non-negative least squares, min ||A x − b||₂ subject to x ≥ 0: Lawson & Hanson,
// "Solving Least Squares Problems" (1974), Algorithm NNLS (ch. 23). Small dense problems
// (the five IEEE noise terms); the passive-set solves use column-pivoting QR.

#include <Eigen/Core>

#include "core/common/status.h"

namespace accelpos::noise {

struct NnlsSummary {
  bool converged = false;
  int iterations = 0;
  double residual_norm = 0.0;
};

struct NnlsResult {
  Eigen::VectorXd x;
  Eigen::Array<bool, Eigen::Dynamic, 1> passive;  // x_j > 0 (in the passive set)
  NnlsSummary summary;
};

Result<NnlsResult> SolveNnls(const Eigen::MatrixXd& a, const Eigen::VectorXd& b,
                             int max_iterations = 0 /* 0: 3·columns */);

}  // namespace accelpos::noise
