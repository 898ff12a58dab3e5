#pragma once
// Shared input and output types of the streaming positioning engines (positioning-math.md §3,
// §4, §5). Every engine consumes EngineSample: SI values, a1 axes, already aligned in time
// (the accelerometers delayed by the gyro smoother's latency, §3).

#include <cmath>

#include "core/common/eigen_types.h"
#include "core/common/positioning_result.h"

namespace accelpos::positioning {

using Mat8 = Eigen::Matrix<double, 8, 8>;
using Vec8 = Eigen::Matrix<double, 8, 1>;
using Mat58 = Eigen::Matrix<double, 5, 8>;
using Mat85 = Eigen::Matrix<double, 8, 5>;

struct EngineSample {
  double t_s = 0.0;
  double omega_rad_s = 0.0;       // smoothed gyro (centred Savitzky–Golay), rad/s
  double alpha_rad_s2 = 0.0;      // its time derivative, rad/s²
  double omega_gyro_rad_s = 0.0;  // unsmoothed gyro at the same instant (EKF measurement)
  Vec2 f1_in_a1 = Vec2::Zero();   // specific force of a1, m/s²
  Vec2 f2_in_a1 = Vec2::Zero();   // specific force of a2 rotated into a1's axes, m/s²
  double psi_rad = 0.0;           // gravity angle psi0 + ∫ omega dt (§3)
  bool is_static = false;         // the driver's static flag (information-free sample, §3)
  // The calibration's uncertainty as measurement noise, (m/s²)² added to R's diagonal for the
  // channels dx, dy, sx, sy (EngineRunOptions::calibration_noise; zero: R alone).
  Vec4 calibration_variance = Vec4::Zero();
};

// An engine's current geometry. cov_lr is the 4x4 covariance of [rx, ry, lx, ly] (m²).
struct EngineEstimate {
  bool valid = false;
  Vec2 l_in_a1 = Vec2::Zero();
  Vec2 r_in_a1 = Vec2::Zero();
  Mat4 cov_rl = Mat4::Zero();
  long long samples = 0;  // samples pushed so far
};

// The three distances of §12 and their first-order standard deviations from cov_rl.
struct DistanceTriple {
  double a1_a2 = 0.0, joint_a1 = 0.0, joint_a2 = 0.0;
  double sigma_a1_a2 = 0.0, sigma_joint_a1 = 0.0, sigma_joint_a2 = 0.0;
};

inline DistanceTriple DistancesOf(const EngineEstimate& e) {
  // joint_in_a1 = l/2 − r (A1 − O = r − l/2, A2 − O = r + l/2, §1).
  const Vec2 a1 = e.r_in_a1 - 0.5 * e.l_in_a1;  // A1 − O
  const Vec2 a2 = e.r_in_a1 + 0.5 * e.l_in_a1;  // A2 − O
  DistanceTriple d;
  d.a1_a2 = e.l_in_a1.norm();
  d.joint_a1 = a1.norm();
  d.joint_a2 = a2.norm();
  // Gradients with respect to [rx, ry, lx, ly].
  auto sigma = [&](const Vec4& grad) {
    return std::sqrt(std::max(0.0, grad.dot(e.cov_rl * grad)));
  };
  Vec4 g;
  if (d.a1_a2 > 0.0) {
    g << 0, 0, e.l_in_a1 / d.a1_a2;
    d.sigma_a1_a2 = sigma(g);
  }
  if (d.joint_a1 > 0.0) {
    const Vec2 u = a1 / d.joint_a1;
    g << u, -0.5 * u;
    d.sigma_joint_a1 = sigma(g);
  }
  if (d.joint_a2 > 0.0) {
    const Vec2 u = a2 / d.joint_a2;
    g << u, 0.5 * u;
    d.sigma_joint_a2 = sigma(g);
  }
  return d;
}

// Fills a formats.md result (method, geometry, sigmas) from an estimate.
inline void FillResult(const EngineEstimate& e, PositioningResult* out) {
  out->l_in_a1 = e.l_in_a1;
  out->r_in_a1 = e.r_in_a1;
  out->DeriveFromLR();
  const DistanceTriple d = DistancesOf(e);
  out->sigma.distance_a1_a2_m = d.sigma_a1_a2;
  out->sigma.distance_joint_a1_m = d.sigma_joint_a1;
  out->sigma.distance_joint_a2_m = d.sigma_joint_a2;
}

}  // namespace accelpos::positioning
