#include "core/calibration/alignment.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

namespace accelpos::calibration {

Status AlignmentOptions::Validate() const {
  if (!(min_mirror_angle_rad > 0.0 && min_mirror_angle_rad < std::numbers::pi)) {
    return InvalidArgument("min_mirror_angle_rad: must be in (0, pi)");
  }
  return Status::Ok();
}

nlohmann::json AlignmentResult::Details() const {
  return {{"accelerometer", AccelName(accel_index)},
          {"delta_spread_rad", delta_spread_rad},
          {"mirrored_detected", mirrored_detected},
          {"initial_link_angle_rad", initial_link_angle_rad},
          {"holds", holds},
          {"per_hold_delta_rad", per_hold_delta_rad},
          {"warnings", warnings}};
}

namespace {
Vec2 ToG(const AccelCalibration& c, const Vec2& raw) {
  return c.sensitivity_per_g.inverse() * (raw - c.bias);
}
double Wrap(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }
}  // namespace

Result<AlignmentResult> EstimateAlignment(const std::vector<Hold>& holds,
                                          const Calibration& calibration, int accel_index,
                                          const AlignmentOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (accel_index < 1 || accel_index >= kMaxAccelerometers) {
    return InvalidArgument("accel_index: alignment is relative to a1, use 1..7");
  }
  if (!calibration.accelerometers[0] || !calibration.accelerometers[accel_index]) {
    return FailedPrecondition(
        fmt::format("alignment: the calibration lacks a1 or {}", AccelName(accel_index)));
  }
  if (holds.empty()) return FailedPrecondition("alignment: no static period found");
  const auto& c1 = *calibration.accelerometers[0];
  const auto& ck = *calibration.accelerometers[accel_index];
  AlignmentResult r;
  r.accel_index = accel_index;
  r.holds = static_cast<int>(holds.size());
  std::vector<double> th1, thk;
  for (std::size_t j = 0; j < holds.size(); ++j) {
    const Vec2 m1 = holds[j].mean_accel[0], mk = holds[j].mean_accel[accel_index];
    if (!m1.allFinite() || !mk.allFinite()) {
      return FailedPrecondition(
          fmt::format("alignment: a1 or {} absent in hold {}", AccelName(accel_index), j));
    }
    const Vec2 f1 = ToG(c1, m1), fk = ToG(ck, mk);
    th1.push_back(std::atan2(f1.y(), f1.x()));
    thk.push_back(std::atan2(fk.y(), fk.x()));
    if (j == 0) r.initial_link_angle_rad = std::atan2(f1.x(), f1.y());
  }
  // Mirroring: over every pair of holds whose a1 directions differ by more than the
  // threshold (and by less than 180° − threshold, where the turn's sense is ambiguous), the
  // sensor's direction turns the same way as a1's (not mirrored) or the other way (mirrored):
  // sign of sin(Δθ_1)·sin(Δθ_k), summed.
  const double min_sin = std::sin(options.min_mirror_angle_rad);
  double vote = 0.0, largest = 0.0;
  int voters = 0;
  for (std::size_t i = 0; i < th1.size(); ++i) {
    for (std::size_t j = i + 1; j < th1.size(); ++j) {
      const double s1 = std::sin(th1[j] - th1[i]);
      largest = std::max(largest, std::abs(s1));
      if (std::abs(s1) < min_sin) continue;
      vote += s1 * std::sin(thk[j] - thk[i]);
      ++voters;
    }
  }
  if (voters > 0) {
    r.mirrored = vote < 0.0;
    r.mirrored_detected = true;
  } else {
    r.mirrored = ck.mirrored;
    r.warnings.push_back(fmt::format(
        "no two holds differ by {:.0f}°..{:.0f}° (largest |sin| {:.2f}): mirroring not "
        "detected, kept {}",
        options.min_mirror_angle_rad * 180.0 / std::numbers::pi,
        180.0 - options.min_mirror_angle_rad * 180.0 / std::numbers::pi, largest, r.mirrored));
  }
  double sc = 0.0, ss = 0.0;
  for (std::size_t j = 0; j < th1.size(); ++j) {
    const double d = Wrap(r.mirrored ? th1[j] + thk[j] : th1[j] - thk[j]);
    r.per_hold_delta_rad.push_back(d);
    sc += std::cos(d);
    ss += std::sin(d);
  }
  r.delta_rad = std::atan2(ss, sc);
  double var = 0.0;
  for (double d : r.per_hold_delta_rad) var += Wrap(d - r.delta_rad) * Wrap(d - r.delta_rad);
  const double n = static_cast<double>(th1.size());
  r.delta_spread_rad = n > 1 ? std::sqrt(var / (n - 1)) : 0.0;
  r.delta_sigma_rad = r.delta_spread_rad / std::sqrt(n);
  return r;
}

}  // namespace accelpos::calibration
