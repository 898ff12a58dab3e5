#include "tests/core/signal/signal_reference_testing.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <string>

namespace accelpos::signal::testing {

const nlohmann::json& SignalReference() {
  static const nlohmann::json* const kReference = [] {
    const std::string path = std::string(ACCELPOS_SOURCE_DIR) + "/tests/data/reference/signal.json";
    std::ifstream in(path);
    if (!in) {
      std::fprintf(stderr, "cannot open %s\n", path.c_str());
      std::abort();
    }
    auto* j = new nlohmann::json(nlohmann::json::parse(in));
    return j;
  }();
  return *kReference;
}

Eigen::VectorXd ToVector(const nlohmann::json& array) {
  Eigen::VectorXd v(array.size());
  for (size_t i = 0; i < array.size(); ++i)
    v(static_cast<Eigen::Index>(i)) = array[i].get<double>();
  return v;
}

double MaxRelativeError(const Eigen::VectorXd& a, const Eigen::VectorXd& b, double floor) {
  if (a.size() != b.size()) return std::numeric_limits<double>::infinity();
  if (a.size() == 0) return 0.0;
  const double scale = std::max(b.cwiseAbs().maxCoeff(), floor);
  return (a - b).cwiseAbs().maxCoeff() / scale;
}

}  // namespace accelpos::signal::testing
