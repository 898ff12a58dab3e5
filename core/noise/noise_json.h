#pragma once
// JSON views of the noise results for `accelpos analyze --json` and gyro.noise_model
// (formats.md, "Noise analysis (JSON)" and the calibration components table). Units are in
// the key names; rate values are in the channel's calibrated unit (rad/s for the gyro).

#include <nlohmann/json.hpp>

#include "core/noise/allan.h"
#include "core/noise/allan_coefficients.h"
#include "core/noise/arma_fit.h"
#include "core/noise/normality.h"
#include "core/noise/runs.h"

namespace accelpos::noise {

// [{"tau_s", "adev", "error", "adev_lo", "adev_hi", "edf", "m"}…]; "error" is half the
// width of the χ² interval (same unit as adev) at the AllanOptions' confidence.
nlohmann::json AllanToJson(const AllanResult& allan);
// {"quantization_q_rad", "angle_random_walk_n_rad_per_sqrt_s", "bias_instability_b_rad_s",
//  "rate_random_walk_k_rad_per_s_sqrt_s", "rate_ramp_r_rad_s2"} for the terms present, each
// also with "<key>_lo"/"<key>_hi", and "method"; NNLS fits add "white_noise_corner_hz"
// (with _lo/_hi) when a band limit was fitted and "sinusoids": [{"hz", "amplitude_rad_s"}].
nlohmann::json IeeeCoefficientsToJson(const IeeeFit& fit);
// {"p", "q", "ar", "ma", "sigma2", "aic", "bic", "hqic", "loglik", "mean", "seed_aic"}.
nlohmann::json ArmaFitToJson(const ArmaFit& fit);
nlohmann::json RunsTestToJson(const RunsTestResult& r);
nlohmann::json JarqueBeraToJson(const JarqueBeraResult& jb);

}  // namespace accelpos::noise
