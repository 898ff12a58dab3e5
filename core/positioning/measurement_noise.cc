#include "core/positioning/measurement_noise.h"

#include <string>

#include <Eigen/Cholesky>

namespace accelpos::positioning {

Status ValidateMeasurementNoise(const Mat5& r, double r_floor, const char* engine) {
  const std::string e(engine);
  if (!(r_floor >= 0.0)) return InvalidArgument(e + ": r_floor must be >= 0");
  if (!r.allFinite()) return InvalidArgument(e + ": r must be finite");
  Eigen::LDLT<Mat5> ldlt(r + r_floor * Mat5::Identity());
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0)) {
    return InvalidArgument(e + ": r (+ r_floor) must be positive definite");
  }
  return Status::Ok();
}

Mat5 RegularisedMeasurementNoise(const Mat5& r, double r_floor) {
  return 0.5 * (r + r.transpose()) + r_floor * Mat5::Identity();
}

Mat5 WhiteningOf(const Mat5& r) {
  const Eigen::LLT<Mat5> llt(r);
  Mat5 w = Mat5::Identity();
  llt.matrixL().solveInPlace(w);
  return w;
}

}  // namespace accelpos::positioning
