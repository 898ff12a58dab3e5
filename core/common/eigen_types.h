#pragma once
// Fixed-size Eigen typedefs used across accelpos (style.md: one header, GTSAM's Matrix9).
#include <cmath>

#include <Eigen/Core>
#include <Eigen/LU>  // determinant() and inverse() of the fixed-size matrices

namespace accelpos {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Vec5 = Eigen::Matrix<double, 5, 1>;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
using Mat5 = Eigen::Matrix<double, 5, 5>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat56 = Eigen::Matrix<double, 5, 6>;
using Mat65 = Eigen::Matrix<double, 6, 5>;

// Rotation by angle a (counter-clockwise), positioning-math.md §1.
inline Mat2 Rotation2(double a_rad) {
  Mat2 r;
  const double c = std::cos(a_rad), s = std::sin(a_rad);
  r << c, -s, s, c;
  return r;
}

// J = [[0,-1],[1,0]], the 90° rotation of positioning-math.md §1.
inline Mat2 J90() {
  Mat2 j;
  j << 0, -1, 1, 0;
  return j;
}

}  // namespace accelpos
