#pragma once
// The analytic two-moment solution of positioning-math.md §4 (the seed's Eq. 2-8 … 2-19),
// in the null-vector form that stays valid when the sensors lie along a1's x axis (ly = 0).
//
// At two moments with known gyro rates w1, w2 (alpha unknown at both), the difference
// d = f2_in_a1 − f1 = alpha J l − w² l (§3) gives lx·dx + ly·dy = −w²|l|² at each, so l is
// orthogonal to u = (dx1 w2² − dx2 w1², dy1 w2² − dy2 w1²) and
//   l = c (−uy, ux),  c = (uy dx_i − ux dy_i) / (w_i² |u|²)   for either moment i;
//   alpha_i = (lx dy_i − ly dx_i) / |l|²                         (Eq. 2-15)
// and with v = s_i − g (sin psi_i, cos psi_i) (our r = midpoint − joint, §1):
//   rx = (−w_i² vx + alpha_i vy) / (alpha_i² + w_i⁴),
//   ry = (−alpha_i vx − w_i² vy) / (alpha_i² + w_i⁴)             (Eq. 2-18, 2-19).
// Degenerate cases: u = 0 (the same (w², alpha) at both moments, which includes
// w1 = w2 = 0) and w1 = w2 = 0. Note that w1² = w2² alone is NOT degenerate in this form
// when alpha1 != alpha2 (u is then (alpha1 − alpha2) w² J l); the flag for a small
// |w1² − w2²| is reported because the noise amplification grows there in practice.

#include <string>

#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos {

// One moment: the gyro rate and the difference and mean of the two accelerometers'
// specific forces in a1's axes (m/s²), and the link angle (rad) for the gravity term.
struct TwoMomentSample {
  double omega_rad_s = 0.0;
  Vec2 d_mps2 = Vec2::Zero();  // f2_in_a1 − f1
  Vec2 s_mps2 = Vec2::Zero();  // (f1 + f2_in_a1) / 2
  double psi_rad = 0.0;
};

struct TwoMomentOptions {
  double gravity_mps2 = 9.80665;
  // Ill-conditioning flags (the result is still computed): |w1² − w2²| and |u| below these,
  // in (rad/s)² and (m/s²)(rad/s)², and the smaller |alpha² + w⁴| below its threshold.
  double min_omega2_difference = 1e-3;
  double min_u_norm = 1e-6;
  double min_excitation = 1e-6;  // alpha² + w⁴, (rad/s²)²
  Status Validate() const;
};

struct TwoMomentSummary {
  bool ill_conditioned = false;
  double omega2_difference = 0.0;  // |w1² − w2²|
  double u_norm = 0.0;
  std::string message;
};

struct TwoMomentResult {
  Vec2 l_in_a1 = Vec2::Zero();
  Vec2 r_in_a1 = Vec2::Zero();  // from moment 1 (Eq. 2-18, 2-19)
  Vec2 r_in_a1_moment2 = Vec2::Zero();
  double alpha1_rad_s2 = 0.0;
  double alpha2_rad_s2 = 0.0;
  Vec2 joint_in_a1() const { return 0.5 * l_in_a1 - r_in_a1; }
  TwoMomentSummary summary;
};

// Fails (kFailedPrecondition) only when no solution exists numerically: u = 0, both rates 0,
// or a non-finite input. Near-degenerate pairs come back with summary.ill_conditioned.
Result<TwoMomentResult> SolveTwoMoment(const TwoMomentSample& m1, const TwoMomentSample& m2,
                                       const TwoMomentOptions& options = {});

// A moment in the form §3's relations take once gravity is removed:
//   d = (−w² I + alpha J) l,   v = s − g (sin psi, cos psi) = (−w² I + alpha J) r.
// They are linear in (w², alpha, d, v) with l and r constant, so the difference of two moments
// satisfies them too, with w² and alpha the differences (w² may then be negative), and a
// constant offset in d or v (an accelerometer bias residue, a gravity-angle offset) cancels in
// it. SolveTwoMoment is this solver on two plain moments.
struct LinearMoment {
  double omega2_rad2_s2 = 0.0;  // w² (a difference of two: any sign)
  Vec2 d_mps2 = Vec2::Zero();
  Vec2 v_mps2 = Vec2::Zero();
  static LinearMoment Of(const TwoMomentSample& m, double gravity_mps2);
  LinearMoment operator-(const LinearMoment& o) const {
    return {omega2_rad2_s2 - o.omega2_rad2_s2, d_mps2 - o.d_mps2, v_mps2 - o.v_mps2};
  }
  LinearMoment operator+(const LinearMoment& o) const {
    return {omega2_rad2_s2 + o.omega2_rad2_s2, d_mps2 + o.d_mps2, v_mps2 + o.v_mps2};
  }
};

// The null-vector solution above with w_i² for ω_i² (signed), c taken from the moment with the
// larger |w²|; the same failures and flags (both w² = 0: "both rates are 0").
Result<TwoMomentResult> SolveLinearMoments(const LinearMoment& m1, const LinearMoment& m2,
                                           const TwoMomentOptions& options = {});

}  // namespace accelpos
