#pragma once
// The sensor simulator, the test oracle of accelpos (style.md: GTSAM's ScenarioRunner).
// Simulator streams samples one at a time in constant memory (the 1 h gyro_static scenario
// included); Simulate() collects them into a Recording.
//
// Physics (positioning-math.md §1): accelerometer k at p_k (from the joint, a1 axes) senses
// f(p_k) = alpha J p_k − omega² p_k + g (sin psi, cos psi), read in its own axes as
// M^mirrored R(−delta_k) f; the gyro senses omega. accel_8orient instead puts the sensors
// flat on a tilted table (see scenarios.h).
//
// Units. volts (default): what the DAQ records, every imperfection applied. si: the same
// simulated voltages converted with the TRUE calibration's static part (bias, S, gyro
// offset at t = 0, sensitivity): accelerometers in m/s² in each sensor's axes, gyro in rad/s.
// Noise, filtering, ADC steps, saturation, out-of-plane and the gyro's drift therefore stay
// in the SI data in physical terms; true_calibration is then the SI identity with the gyro's
// linear drift in rad/s per s.
//
// Memory: Simulate() holds every Sample (160 bytes each): gyro_static's 1.8 M samples take
// ~290 MB. Stream with Simulator::Next() (as `accelpos sim` does) to stay in constant memory.

#include <array>
#include <cstdint>

#include <nlohmann/json.hpp>

#include "core/common/calibration.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/sim/motion.h"
#include "core/sim/rng.h"
#include "core/sim/scenarios.h"
#include "core/sim/sensors.h"

namespace accelpos::sim {

class Simulator {
 public:
  static Result<Simulator> Create(const ScenarioOptions& options);
  static Result<Simulator> FromSpec(ScenarioSpec spec);

  // Writes the next sample; false after the last one. Allocation-free.
  bool Next(Sample* out);
  // Back to the first sample (the same bytes again).
  void Restart();

  const ScenarioSpec& spec() const { return spec_; }
  const RecordingHeader& header() const { return header_; }
  std::int64_t sample_count() const { return sample_count_; }
  std::int64_t next_index() const { return next_index_; }
  double rate_hz() const { return spec_.rate_hz; }
  int accel_count() const { return accel_count_; }

  // The calibration that generated the data, and what a user would really have (scenarios.md
  // "perturbed calibration"; drawn from its own RNG stream, so it does not change the data).
  const Calibration& true_calibration() const { return true_calibration_; }
  const Calibration& perturbed_calibration() const { return perturbed_calibration_; }
  // truth.json: geometry, sensor parameters, segments (see simulator.cc for the keys).
  const nlohmann::json& truth() const { return truth_; }

  // The noise-free kinematics at t (kLink: psi, omega, alpha of the link; kTable: the
  // orientation phi about the table normal and its derivatives).
  MotionState TrueMotion(double t_s) const { return spec_.motion.Evaluate(t_s); }
  // The true specific force (m/s², a1 axes) at accelerometer k, kLink only, at the position k
  // has after the samples produced so far (a slip moves it).
  Vec2 TrueSpecificForceInA1(int k, const MotionState& m) const;

 private:
  Simulator() = default;
  void Prepare();
  void ComputeKinematics(double t_s, MotionState* link, Vec2* f_sensor, double* fz_sensor,
                         double* omega_gyro);

  ScenarioSpec spec_;
  RecordingHeader header_;
  Calibration true_calibration_;
  Calibration perturbed_calibration_;
  nlohmann::json truth_;

  int accel_count_ = 0;
  std::int64_t sample_count_ = 0;
  std::int64_t next_index_ = 0;
  std::size_t cursor_ = 0, flip_cursor_ = 0;
  double gravity_mps2_ = kStandardGravityMps2;
  bool si_ = false;
  double encoder_step_rad_ = 0.0;             // 0: exact encoder
  std::array<Vec2, kMaxAccelerometers> p_{};  // positions now (a slip changes one of them)
  // ScenarioOptions::slip: index -1 when none; p_ before the slip, restored by Restart().
  int slip_index_ = -1;
  double slip_at_s_ = 0.0;
  Vec2 slip_p_ = Vec2::Zero();
  Vec2 slip_p_before_ = Vec2::Zero();
  std::array<Mat2, kMaxAccelerometers> a1_to_sensor_{};
  std::array<double, kMaxAccelerometers> z_sign_{};
  std::array<AccelChannel, kMaxAccelerometers> accel_{};
  GyroChannel gyro_;
  AdcQuantiser adc_;
  SimRng noise_rng_{0};
  // si conversion (true calibration's static part)
  std::array<Mat2, kMaxAccelerometers> g_inv_s_{};
  double gyro_offset0_v_ = 0.0, inv_gyro_sensitivity_ = 1.0;
};

struct SimulationOutput {
  Recording recording;
  Calibration true_calibration;
  Calibration perturbed_calibration;
  nlohmann::json truth;
};

Result<SimulationOutput> Simulate(const ScenarioOptions& options);

// Draws the perturbed calibration from the true one (volts: scenarios.md ranges; si: the
// same ranges expressed through the nominal sensitivities, 0.145 V/g and 1.4324 V/(rad/s)).
Calibration PerturbCalibration(const Calibration& truth, std::uint64_t seed);

}  // namespace accelpos::sim
