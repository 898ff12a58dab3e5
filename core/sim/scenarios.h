#pragma once
// Named simulation scenarios (scenarios.md): every parameter (geometry, sensors, motion) is
// drawn from the seed within the ranges scenarios.md gives. BuildScenario() only draws and
// designs; the Simulator (simulator.h) turns a ScenarioSpec into samples.
//
// Geometry: the joint O is the origin, positions are in a1's axes. At psi = 0 a1's axes are
// the world's (x right, y up), so a1 still at psi = 0 reads +1 g on y; a1 lies roughly on
// its own +y axis from the joint ("roughly radial": within ±10°, exactly radial in the
// thesis-like scenarios), and a2 is placed on the circle |O A2| at distance |A1A2| from a1.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/eigen_types.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/sim/motion.h"
#include "core/sim/sensors.h"

namespace accelpos::sim {

// Where an accelerometer sits and how its axes are turned, relative to a1.
struct AccelPlacement {
  Vec2 p_from_joint_in_a1 = Vec2::Zero();  // position minus the joint, a1 axes (m)
  double delta_rad = 0.0;                  // rotation from this sensor's axes to a1's axes
  bool mirrored = false;                   // face down relative to a1
};

enum class ScenarioKind {
  kPositioning,
  kGyroStatic,
  kEncoderMoves,
  kCwCcwPairs,
  kAccel8Orient,
  kDualPosition
};

// A sensor that slips on the link during the recording (issue 5: "a sensor that slipped is
// detected and the estimate re-converges"): from `at_s` on, accelerometer `accel_index`
// (0 = a1) sits at `p_from_joint_in_a1` (a1 axes at psi = 0, m). Its axes keep their
// orientation: a strap sliding along the link moves the sensor, it does not turn it. The move
// is instantaneous (the slip itself lasts milliseconds; the sensor's low-pass smooths it).
// When a1 slips, the frame of "a1 axes" is still the one a1 had before the slip.
struct SensorSlip {
  int accel_index = 1;
  double at_s = 0.0;
  Vec2 p_from_joint_in_a1 = Vec2::Zero();
};

// kLink: the sensors ride the link (positioning-math.md §1). kTable: they lie flat on a
// slightly tilted table and are turned about its normal and flipped (accel_8orient).
enum class Kinematics { kLink, kTable };

struct ScenarioOptions {
  std::string name = "thesis";
  std::uint64_t seed = 1;
  std::optional<double> duration_s;   // default: drawn from the scenario's range
  std::optional<double> rate_hz;      // default: 1000 (gyro_static: 500)
  RawUnits units = RawUnits::kVolts;  // volts or si (counts is refused)
  bool ideal = false;                 // every imperfection off (Imperfections::Ideal)
  int accel_count = 2;                // 1..8
  bool mirror_a2 = false;             // a2 mounted face down relative to a1
  // Positioning scenarios: the motion's peak-rate limit (rad/s) instead of the scenario's;
  // above the gyro's 75 °/s the recording saturates.
  std::optional<double> peak_rate_rad_s;
  std::optional<bool> temp_column;     // default: on for gyro_static only
  std::optional<bool> encoder_column;  // default: on for link scenarios
  // Replaces the gyro's white noise by this ARMA process (rad/s); applied in ideal mode too.
  std::optional<ArmaModel> gyro_arma;
  // Overrides the drawn geometry (then accel_count is its size).
  std::optional<std::vector<AccelPlacement>> placements;
  // Link kinematics only: one sensor moves during the recording (truth.json "slip").
  std::optional<SensorSlip> slip;
  // Overrides the imperfection switches (takes precedence over `ideal`).
  std::optional<Imperfections> imperfections;
  std::string sensor_set = "sim";

  Status Validate() const;
};

struct ScenarioInfo {
  std::string name;
  std::string summary;  // one line
  bool calibration = false;
};
// All named scenarios, positioning first.
const std::vector<ScenarioInfo>& ListScenarios();

// accel_8orient's table and the orientation plan.
struct TableSetup {
  double tilt_rad = 0.0;                           // table normal's angle from vertical
  double tilt_direction_rad = 0.0;                 // uphill direction in table coordinates (phi0)
  nlohmann::json holds = nlohmann::json::array();  // [{face, phi_rad, t0_s, t1_s}]
};

// Everything drawn for one run.
struct ScenarioSpec {
  ScenarioOptions options;
  ScenarioKind kind = ScenarioKind::kPositioning;
  Kinematics kinematics = Kinematics::kLink;
  double rate_hz = 1000.0;
  double duration_s = 0.0;
  bool encoder_column = true;
  bool temp_column = false;
  std::vector<AccelPlacement> placements;  // a1 first; a1's delta is 0, mirrored false
  std::vector<AccelSensorParams> accel;
  GyroSensorParams gyro;
  TemperatureParams temperature;
  AdcParams adc;
  Imperfections imperfections;
  // kLink: the link angle psi. kTable: the orientation phi about the table normal.
  MotionProfile motion;
  // kTable only: the flip angle theta about a1's x axis (0 face up, pi face down).
  MotionProfile flip;
  TableSetup table;
  double peak_rate_limit_rad_s = 0.0;                 // no commanded rate exceeds this
  nlohmann::json details = nlohmann::json::object();  // scenario-specific truth (pairs, moves)
};

Result<ScenarioSpec> BuildScenario(const ScenarioOptions& options);

// The triangle joint/A1/A2 from its three sides: a1 at angle epsilon from its +y axis,
// a2 on the side `side` (+1: a2 at larger x, i.e. clockwise from a1 seen from the joint).
// Refuses sides that violate the triangle inequality.
Result<std::vector<AccelPlacement>> TrianglePlacements(double distance_a1_a2_m,
                                                       double distance_joint_a1_m,
                                                       double distance_joint_a2_m,
                                                       double epsilon_rad, double side,
                                                       double delta_rad, bool mirrored);

// scenarios.md's realism rule: every accelerometer >= 0.1 m from the joint and no side of
// the joint/A1/A2 triangle longer than 85 % of the sum of the other two.
bool GeometryIsRealistic(double distance_a1_a2_m, double distance_joint_a1_m,
                         double distance_joint_a2_m);

}  // namespace accelpos::sim
