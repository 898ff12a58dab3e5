#pragma once
// Validation of an accelerometer calibration by the residual |S⁻¹(V − O)| − 1 g (the seed's
// Figure 4-6, positioning-math.md §7). In a static period the sensor feels gravity alone, so
// the residual is noise plus calibration error: its mean and RMS there judge the calibration.
// During motion it also carries the link's centripetal and tangential acceleration (the
// "wave parts" of the seed's figure, the signal the positioning engines use), so its motion
// statistics describe the excitation, not an error. Units: g (the calibration's sensitivity is
// raw units per g).

#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/calibration/holds.h"
#include "core/common/eigen_types.h"
#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos::calibration {

struct NormResidualStats {
  std::int64_t samples = 0;
  double mean_g = 0.0;
  double rms_g = 0.0;
  double max_abs_g = 0.0;
  nlohmann::json ToJson() const;
};

struct NormResidualReport {
  NormResidualStats static_periods;  // samples inside the holds
  NormResidualStats motion;          // every other sample
  // RMS of the residual in each stretch between consecutive holds (one per move), g.
  std::vector<double> move_rms_g;
  nlohmann::json ToJson() const;
};

// Residuals of accelerometer `accel_index` over every sample, split by `holds` (sorted, not
// overlapping, indices into `samples`). InvalidArgument when the sensitivity is singular, a
// hold's range lies outside the samples, or a sample of that accelerometer is not finite
// (naming the sample).
Result<NormResidualReport> AccelNormResiduals(const std::vector<Sample>& samples, int accel_index,
                                              const Vec2& bias, const Mat2& sensitivity_per_g,
                                              const std::vector<Hold>& holds);

}  // namespace accelpos::calibration
