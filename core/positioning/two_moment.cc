#include "core/positioning/two_moment.h"

#include <cmath>

#include <fmt/format.h>

namespace accelpos {

namespace {

bool Finite(const LinearMoment& m) {
  return std::isfinite(m.omega2_rad2_s2) && m.d_mps2.allFinite() && m.v_mps2.allFinite();
}

// Eq. 2-18, 2-19: solves alpha J r − w² r = v for r.
Vec2 RFromMoment(const LinearMoment& m, double alpha) {
  const double w2 = m.omega2_rad2_s2;
  const Vec2& v = m.v_mps2;
  const double den = alpha * alpha + w2 * w2;
  return Vec2((-w2 * v.x() + alpha * v.y()) / den, (-alpha * v.x() - w2 * v.y()) / den);
}

}  // namespace

Status TwoMomentOptions::Validate() const {
  if (!(gravity_mps2 > 0.0) || !std::isfinite(gravity_mps2)) {
    return InvalidArgument("gravity_mps2: must be positive and finite");
  }
  if (!(min_omega2_difference >= 0.0) || !(min_u_norm >= 0.0) || !(min_excitation >= 0.0)) {
    return InvalidArgument("min_omega2_difference, min_u_norm, min_excitation: must be >= 0");
  }
  return Status::Ok();
}

LinearMoment LinearMoment::Of(const TwoMomentSample& m, double gravity_mps2) {
  return {m.omega_rad_s * m.omega_rad_s, m.d_mps2,
          m.s_mps2 - gravity_mps2 * Vec2(std::sin(m.psi_rad), std::cos(m.psi_rad))};
}

Result<TwoMomentResult> SolveTwoMoment(const TwoMomentSample& m1, const TwoMomentSample& m2,
                                       const TwoMomentOptions& options) {
  // SolveLinearMoments validates the options first and refuses the non-finite moments a
  // non-finite psi or omega gives, as this function did itself.
  return SolveLinearMoments(LinearMoment::Of(m1, options.gravity_mps2),
                            LinearMoment::Of(m2, options.gravity_mps2), options);
}

Result<TwoMomentResult> SolveLinearMoments(const LinearMoment& m1, const LinearMoment& m2,
                                           const TwoMomentOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (!Finite(m1) || !Finite(m2)) return InvalidArgument("two-moment: non-finite input");
  const double w1 = m1.omega2_rad2_s2, w2 = m2.omega2_rad2_s2;
  // positioning-math.md §4: l ⟂ u.
  const Vec2 u = m1.d_mps2 * w2 - m2.d_mps2 * w1;
  const double u2 = u.squaredNorm();
  TwoMomentResult out;
  out.summary.omega2_difference = std::abs(w1 - w2);
  out.summary.u_norm = std::sqrt(u2);
  if (!(u2 > 0.0)) return FailedPrecondition("two-moment: u = 0 (the two moments coincide)");
  if (!(w1 != 0.0) && !(w2 != 0.0)) return FailedPrecondition("two-moment: both rates are 0");
  // c from the moment with the larger |w²| (either is exact; the larger divides less noise).
  const bool first = std::abs(w1) >= std::abs(w2);
  const LinearMoment& mc = first ? m1 : m2;
  const double wc = first ? w1 : w2;
  const double c = (u.y() * mc.d_mps2.x() - u.x() * mc.d_mps2.y()) / (wc * u2);
  out.l_in_a1 = c * Vec2(-u.y(), u.x());
  const double l2 = out.l_in_a1.squaredNorm();
  if (!(l2 > 0.0)) return FailedPrecondition("two-moment: l = 0 (no difference signal)");
  // Eq. 2-15 at each moment.
  const Vec2& l = out.l_in_a1;
  out.alpha1_rad_s2 = (l.x() * m1.d_mps2.y() - l.y() * m1.d_mps2.x()) / l2;
  out.alpha2_rad_s2 = (l.x() * m2.d_mps2.y() - l.y() * m2.d_mps2.x()) / l2;
  const double e1 = out.alpha1_rad_s2 * out.alpha1_rad_s2 + w1 * w1;
  const double e2 = out.alpha2_rad_s2 * out.alpha2_rad_s2 + w2 * w2;
  if (!(e1 > 0.0) || !(e2 > 0.0)) {
    return FailedPrecondition("two-moment: no rotational excitation at one moment");
  }
  out.r_in_a1 = RFromMoment(m1, out.alpha1_rad_s2);
  out.r_in_a1_moment2 = RFromMoment(m2, out.alpha2_rad_s2);
  TwoMomentSummary& s = out.summary;
  if (s.omega2_difference < options.min_omega2_difference) {
    s.ill_conditioned = true;
    s.message += fmt::format("|w1^2 - w2^2| = {:.3g} < {:.3g}; ", s.omega2_difference,
                             options.min_omega2_difference);
  }
  if (s.u_norm < options.min_u_norm) {
    s.ill_conditioned = true;
    s.message += fmt::format("|u| = {:.3g} < {:.3g}; ", s.u_norm, options.min_u_norm);
  }
  if (std::min(e1, e2) < options.min_excitation) {
    s.ill_conditioned = true;
    s.message +=
        fmt::format("alpha^2 + w^4 = {:.3g} < {:.3g}; ", std::min(e1, e2), options.min_excitation);
  }
  if (s.message.empty()) s.message = "ok";
  return out;
}

}  // namespace accelpos
