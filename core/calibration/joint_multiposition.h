#pragma once
// Joint multi-position accelerometer calibration (positioning-math.md §7, §11): bias O and
// symmetric S of one accelerometer from all its static holds together, by Levenberg–Marquardt
// on scaled parameters. Unknowns: O (2), Sxx, Sxy, Syy, the gyro scale correction kappa
// (true link angle = kappa · gyro angle; only with gyro angles) and one reading direction
// theta_j per hold (nuisance). Residuals:
//   hold j:  (V_j − O − S u(theta_j)) / sigma_j,   u = (cos, sin), sigma_j² = var/N_eff +
//            LSB²/12 per axis (§10: the ADC step does not shrink with the hold's length);
//   steps:   (theta_{j+1} − theta_j + kappa · Δpsi_gyro_j) / sigma_step   (§7: Dtheta = −Dpsi);
//   priors:  (p − p0) / sigma_p around the starting calibration (§11's widths by default).
// At the optimum theta_j is the direction of S⁻¹(V_j − O), so without steps and priors this is
// the |S⁻¹(V − O)| = 1 g fit of the seed. Scaling: each parameter is measured in units of its
// prior width (z = (x − x0)/d), which removes the ~1000× column ratio the seed complained of;
// the condition numbers of the |a| = 1 g Jacobian with and without that scaling are reported.

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/eigen_types.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct JointMultipositionOptions {
  Vec2 bias0 = Vec2::Constant(1.355);  // starting calibration (raw units)
  Mat2 sensitivity0 = -0.145 * Mat2::Identity();
  bool use_gyro_steps = true;  // needs Hold::gyro_angle_rad
  bool use_prior = true;
  // §11 prior widths: bias 3 mV, sensitivity 0.5 %, gyro scale 1.5 % (volts; for other raw
  // units scale bias_prior_sigma).
  double bias_prior_sigma = 3e-3;
  double sensitivity_prior_relative = 5e-3;
  double gyro_scale_prior_relative = 1.5e-2;
  double step_sigma_rad = 2e-3;  // gyro angle-step noise (ARW over ~10 s + offset interpolation)
  double adc_step = 0.0;         // raw units; 0: no quantisation term
  int max_iterations = 50;
  double tolerance = 1e-10;  // on the scaled step norm
  Status Validate() const;
};

struct JointMultipositionSummary {
  bool converged = false;
  int iterations = 0;
  double chi2 = 0.0;
  int dof = 0;
  double condition_scaled = 0.0;           // full Jacobian, scaled parameters
  double condition_unscaled = 0.0;         // full Jacobian, raw parameters
  double condition_norm_fit_scaled = 0.0;  // |a| = 1 g Jacobian (O, S only)
  double condition_norm_fit_unscaled = 0.0;
  double theta_span_rad = 0.0;  // spread of the holds' directions (observability)
  std::string message;
};

struct JointMultipositionResult {
  Vec2 bias = Vec2::Zero();
  Mat2 sensitivity = Mat2::Zero();
  double gyro_scale = 1.0;  // kappa: gyro sensitivity_true = sensitivity_used / kappa
  Vec2 bias_sigma = Vec2::Zero();
  Vec3 sensitivity_sigma = Vec3::Zero();  // Sxx, Syy, Sxy
  double gyro_scale_sigma = 0.0;
  Vec2 bias_prior_sigma = Vec2::Zero();
  Vec3 sensitivity_prior_sigma = Vec3::Zero();
  std::vector<double> theta_rad;  // per hold
  // Validation: |S⁻¹(V_j − O)| − 1 over the holds, in g (before: starting calibration).
  double norm_residual_rms_g = 0.0, norm_residual_max_g = 0.0;
  double norm_residual_rms_start_g = 0.0;
  JointMultipositionSummary summary;
  nlohmann::json Details() const;
};

// Residual vector and Jacobian in raw parameters at x (exposed for the central-difference
// test). Layout of x: [Ox, Oy, Sxx, Sxy, Syy, kappa, theta_0 .. theta_{n−1}].
void JointResidualsAndJacobian(const std::vector<Vec2>& readings, const std::vector<Vec2>& sigmas,
                               const std::vector<double>& gyro_angles, double step_sigma,
                               const Eigen::VectorXd& x, Eigen::VectorXd* r, Eigen::MatrixXd* j);

Result<JointMultipositionResult> EstimateJointMultiposition(
    const std::vector<Hold>& holds, int accel_index, const JointMultipositionOptions& options);

}  // namespace accelpos::calibration
