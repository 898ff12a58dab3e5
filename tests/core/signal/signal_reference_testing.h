#pragma once
// Shared fixture for the signal tests: tests/data/reference/signal.json, written by
// scripts/reference/signal_reference.py with SciPy 1.10 (loaded once per process).

#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace accelpos::signal::testing {

// Aborts the test binary (gtest fatal failure is not available here) if the file is
// missing or malformed: the reference data is part of the repository.
const nlohmann::json& SignalReference();

Eigen::VectorXd ToVector(const nlohmann::json& array);

// max_k |a_k − b_k| / max(max_k |b_k|, floor): a relative error that is not blown up by
// the zero crossings of a filtered signal.
double MaxRelativeError(const Eigen::VectorXd& a, const Eigen::VectorXd& b, double floor = 1e-300);

}  // namespace accelpos::signal::testing
