#pragma once
// Frame alignment between accelerometer k and a1 from static holds (positioning-math.md §1,
// §2): in a hold both read only gravity; with theta_i = atan2(f_iy, f_ix) in each sensor's
// axes, delta = theta_1 − theta_k (Eq. 2-1), or delta = theta_1 + theta_k when k is mounted
// face down (f_k = M R(−delta) f_1 turns the reading the other way). Mirroring is detected
// from two holds whose a1 directions differ by more than min_mirror_angle_rad (20°, §1):
// the directions turn the same way (not mirrored) or opposite ways (mirrored).
// delta is the circular mean over all holds, with the circular spread. The initial link
// angle is psi0 = atan2(f1x, f1y) of the first hold.

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/calibration.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct AlignmentOptions {
  double min_mirror_angle_rad = 20.0 * 3.141592653589793 / 180.0;
  Status Validate() const;
};

struct AlignmentResult {
  int accel_index = 1;
  double delta_rad = 0.0;
  double delta_spread_rad = 0.0;  // circular standard deviation over the holds
  double delta_sigma_rad = 0.0;   // spread / sqrt(holds)
  bool mirrored = false;
  bool mirrored_detected = false;  // false: no two holds far enough apart (assumed not)
  double initial_link_angle_rad = 0.0;
  int holds = 0;
  std::vector<double> per_hold_delta_rad;
  std::vector<std::string> warnings;
  nlohmann::json Details() const;
};

// The calibration converts each hold's mean reading (biases and S of a1 and k).
Result<AlignmentResult> EstimateAlignment(const std::vector<Hold>& holds,
                                          const Calibration& calibration, int accel_index,
                                          const AlignmentOptions& options);

}  // namespace accelpos::calibration
