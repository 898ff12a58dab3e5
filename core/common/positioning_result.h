#pragma once
// A positioning engine's result (formats.md, "Positioning result (JSON)"). Frame: a1's axes,
// origin at a1. l = A2 - A1; r = midpoint(A1, A2) - joint; joint_in_a1 = l/2 - r.
// With only a1: joint_in_a1 and distance_joint_a1_m alone (has_a2 == false).

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/eigen_types.h"

namespace accelpos {

// One accelerometer besides a1 (formats.md "accelerometers" list, for three or more).
struct AccelPosition {
  std::string name;             // "a2", "a3", ...
  Vec2 p_in_a1 = Vec2::Zero();  // its position, m, a1 axes, origin a1
  double distance_joint_m = 0.0;
  double delta_rad = 0.0;
  bool mirrored = false;
  bool operator==(const AccelPosition&) const = default;
};

struct DistanceSigmas {
  std::optional<double> distance_a1_a2_m;
  std::optional<double> distance_joint_a1_m;
  std::optional<double> distance_joint_a2_m;
  bool operator==(const DistanceSigmas&) const = default;
};

struct PositioningResult {
  std::string method;  // analytic | ekf | ekf-aug | batch-ls | rts | norm
  bool converged = false;
  std::optional<double> converged_after_s;
  bool has_a2 = true;
  Vec2 l_in_a1 = Vec2::Zero();      // m
  Vec2 r_in_a1 = Vec2::Zero();      // m
  Vec2 joint_in_a1 = Vec2::Zero();  // m
  double distance_a1_a2_m = 0.0;
  double distance_joint_a1_m = 0.0;
  double distance_joint_a2_m = 0.0;
  DistanceSigmas sigma;
  std::optional<double> delta_rad;
  std::vector<AccelPosition> accelerometers;        // only with three or more accelerometers
  nlohmann::json extra = nlohmann::json::object();  // engine-specific extras, written as is
  bool operator==(const PositioningResult&) const = default;

  // Fills joint_in_a1 and the three distances from l and r (two or more accelerometers).
  void DeriveFromLR() {
    joint_in_a1 = 0.5 * l_in_a1 - r_in_a1;
    distance_a1_a2_m = l_in_a1.norm();
    distance_joint_a1_m = joint_in_a1.norm();
    distance_joint_a2_m = (l_in_a1 - joint_in_a1).norm();
  }
};

}  // namespace accelpos
