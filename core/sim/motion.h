#pragma once
// Link-angle motion primitives for the simulator (scenarios.md "Motion"): static holds,
// minimum-jerk (quintic) moves and tapered sums of sinusoids (swings: 1–3, random
// excitation: 6–12). psi(t), omega = dpsi/dt and alpha = domega/dt are evaluated from the
// analytic derivatives, and every primitive starts and ends at rest with omega = alpha = 0
// (the quintic shape and taper have zero first and second derivatives at both ends), so the
// concatenation is twice continuously differentiable.

#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/status.h"
#include "core/sim/rng.h"

namespace accelpos::sim {

struct MotionState {
  double psi_rad = 0.0;
  double omega_rad_s = 0.0;
  double alpha_rad_s2 = 0.0;
};

struct Sinusoid {
  double amplitude_rad = 0.0;
  double angular_frequency_rad_s = 0.0;
  double phase_rad = 0.0;
};

inline constexpr int kMaxSinusoids = 12;

enum class SegmentKind { kHold, kMinJerk, kOscillation };
const char* SegmentKindName(SegmentKind kind);

// One piece of the motion on [t0_s, t0_s + duration_s].
struct MotionSegment {
  SegmentKind kind = SegmentKind::kHold;
  double t0_s = 0.0;
  double duration_s = 0.0;
  double psi0_rad = 0.0;   // angle at the start (and base of an oscillation)
  double delta_rad = 0.0;  // kMinJerk: angle moved (psi1 = psi0 + delta)
  double taper_s = 0.0;    // kOscillation: length of each quintic ramp
  int sinusoid_count = 0;  // kOscillation
  std::array<Sinusoid, kMaxSinusoids> sinusoids{};

  double t1_s() const { return t0_s + duration_s; }
  double psi1_rad() const { return psi0_rad + (kind == SegmentKind::kMinJerk ? delta_rad : 0.0); }
  // Local evaluation, t_s absolute and clamped to the segment.
  MotionState Evaluate(double t_s) const;
};

// A sequence of contiguous segments starting at t = 0. Beyond the end the link holds the
// final angle; before 0 it holds the first.
class MotionProfile {
 public:
  explicit MotionProfile(double psi_start_rad = 0.0) : psi_end_rad_(psi_start_rad) {}

  void AddHold(double duration_s);
  // Quintic minimum-jerk move by delta_rad over duration_s.
  void AddMinJerkMove(double delta_rad, double duration_s);
  // Minimum-jerk move by delta_rad whose peak rate is peak_rate_rad_s (> 0): the duration is
  // 1.875 |delta| / peak (the quintic's peak velocity is 15/8 of the mean).
  void AddMinJerkMoveAtPeakRate(double delta_rad, double peak_rate_rad_s);
  // Sum of sinusoids about the current angle, multiplied by a quintic taper of taper_s at
  // both ends (so it starts and ends at rest at the current angle). The amplitudes are then
  // scaled so that max |omega| equals peak_rate_rad_s and max |psi - base| does not exceed
  // max_excursion_rad. Returns the scale applied.
  double AddOscillation(const std::vector<Sinusoid>& sinusoids, double duration_s, double taper_s,
                        double peak_rate_rad_s, double max_excursion_rad);

  double duration_s() const { return segments_.empty() ? 0.0 : segments_.back().t1_s(); }
  double psi_end_rad() const { return psi_end_rad_; }
  const std::vector<MotionSegment>& segments() const { return segments_; }

  // Evaluation at any t. `cursor` (optional) remembers the segment of the last call, so a
  // stream of increasing times costs O(1) per call.
  MotionState Evaluate(double t_s, std::size_t* cursor = nullptr) const;

  // Total time of kHold segments (the static time).
  double StaticTime() const;
  // max |omega| sampled on a grid of step_s (a check, not used by evaluation).
  double PeakRateOnGrid(double step_s) const;

  // [{"kind", "t0_s", "t1_s", "psi0_rad", "psi1_rad"}...] for truth.json.
  nlohmann::json SegmentsJson() const;

 private:
  std::vector<MotionSegment> segments_;
  double psi_end_rad_ = 0.0;
};

// Draws `count` sinusoids with frequencies uniform in [f_lo_hz, f_hi_hz], phases uniform and
// rate contributions of comparable size (amplitude ∝ U(0.3, 1) / f); the overall scale is
// left to AddOscillation.
std::vector<Sinusoid> DrawSinusoids(SimRng& rng, int count, double f_lo_hz, double f_hi_hz);

// The quintic minimum-jerk shape s(x) = 10x³ − 15x⁴ + 6x⁵ on [0, 1] and its derivatives
// with respect to x.
struct QuinticShape {
  double s, ds, d2s;
};
QuinticShape Quintic(double x);

}  // namespace accelpos::sim
