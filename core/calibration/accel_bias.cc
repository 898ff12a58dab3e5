#include "core/calibration/accel_bias.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>
#include <Eigen/Dense>

namespace accelpos::calibration {

Status AccelBiasOptions::Validate() const {
  if (orientations < 3) return InvalidArgument("orientations: need >= 3 per face to fit O + A cos");
  if (!(abs_sensitivity_per_g > 0.0)) return InvalidArgument("abs_sensitivity_per_g: must be > 0");
  if (!(adc_step >= 0.0)) return InvalidArgument("adc_step: must be >= 0");
  return Status::Ok();
}

namespace {
nlohmann::json V2(const Vec2& v) { return nlohmann::json::array({v.x(), v.y()}); }

nlohmann::json FaceJson(const FaceFit& f) {
  return {{"offset_fit", V2(f.offset_fit)},
          {"offset_peak_valley", V2(f.offset_peak_valley)},
          {"amplitude", V2(f.amplitude)},
          {"phase_rad", V2(f.phase_rad)},
          {"residual_rms", V2(f.residual_rms)}};
}

// y_j = O + a cos phi_j + b sin phi_j, phi_j = 2π j / n (n >= 3).
FaceFit FitFace(const std::vector<Vec2>& y) {
  const int n = static_cast<int>(y.size());
  Eigen::MatrixXd a(n, 3);
  for (int j = 0; j < n; ++j) {
    const double phi = 2.0 * std::numbers::pi * j / n;
    a(j, 0) = 1.0;
    a(j, 1) = std::cos(phi);
    a(j, 2) = std::sin(phi);
  }
  FaceFit f;
  for (int axis = 0; axis < 2; ++axis) {
    Eigen::VectorXd b(n);
    double hi = -1e300, lo = 1e300;
    for (int j = 0; j < n; ++j) {
      b(j) = y[static_cast<std::size_t>(j)](axis);
      hi = std::max(hi, b(j));
      lo = std::min(lo, b(j));
    }
    const Eigen::Vector3d x = a.colPivHouseholderQr().solve(b);
    f.offset_fit(axis) = x(0);
    f.offset_peak_valley(axis) = 0.5 * (hi + lo);
    f.amplitude(axis) = std::hypot(x(1), x(2));
    f.phase_rad(axis) = std::atan2(x(2), x(1));
    f.residual_rms(axis) = std::sqrt((a * x - b).squaredNorm() / n);
  }
  return f;
}
}  // namespace

nlohmann::json AccelBiasResult::Details() const {
  return {{"accelerometer", AccelName(accel_index)},
          {"face_up", FaceJson(up)},
          {"face_down", FaceJson(down)},
          {"bias_fit", V2(bias_fit)},
          {"bias_peak_valley", V2(bias_peak_valley)},
          {"bias_face_up_only", V2(bias_face_up_only)},
          {"table_tilt_rad", tilt_rad},
          {"face_difference", face_difference_norm},
          {"warnings", warnings}};
}

Result<AccelBiasResult> EstimateAccelBias8Orient(const std::vector<Hold>& holds, int accel_index,
                                                 const AccelBiasOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (accel_index < 0 || accel_index >= kMaxAccelerometers) {
    return InvalidArgument("accel_index: out of range");
  }
  const auto n = static_cast<std::size_t>(options.orientations);
  if (holds.size() != 2 * n) {
    return FailedPrecondition(fmt::format(
        "accel-bias: found {} static holds, the 8-orientation procedure needs {} ({} face up, "
        "then {} face down) — segments not found",
        holds.size(), 2 * n, n, n));
  }
  AccelBiasResult r;
  r.accel_index = accel_index;
  std::vector<Vec2> up, down;
  double min_eff = 1e300;
  Vec2 noise_var = Vec2::Zero();
  for (std::size_t j = 0; j < holds.size(); ++j) {
    const Vec2& m = holds[j].mean_accel[accel_index];
    if (!m.allFinite()) {
      return FailedPrecondition(
          fmt::format("accel-bias: {} absent in hold {}", AccelName(accel_index), j));
    }
    (j < n ? up : down).push_back(m);
    r.samples += holds[j].samples;
    min_eff = std::min(min_eff, holds[j].accel_effective_samples);
    noise_var += holds[j].var_accel[accel_index] / static_cast<double>(holds.size());
  }
  r.up = FitFace(up);
  r.down = FitFace(down);
  r.bias_fit = 0.5 * (r.up.offset_fit + r.down.offset_fit);
  r.bias_peak_valley = 0.5 * (r.up.offset_peak_valley + r.down.offset_peak_valley);
  r.bias_face_up_only = r.up.offset_fit;
  r.face_difference_norm = (r.up.offset_fit - r.down.offset_fit).norm();
  // The offset of an n-point fit has variance σ²/n; σ² per hold = noise/N_eff + LSB²/12.
  const double q = options.adc_step * options.adc_step / 12.0;
  for (int axis = 0; axis < 2; ++axis) {
    const double hold_var = noise_var(axis) / min_eff + q;
    r.bias_sigma(axis) = std::sqrt(hold_var / static_cast<double>(2 * n));
  }
  const double amp = 0.25 * (r.up.amplitude.sum() + r.down.amplitude.sum());
  r.tilt_rad = std::asin(std::min(1.0, amp / options.abs_sensitivity_per_g));
  const double resid = std::max(r.up.residual_rms.maxCoeff(), r.down.residual_rms.maxCoeff());
  if (resid > 5.0 * std::max(options.adc_step, 1e-12) && options.adc_step > 0.0) {
    r.warnings.push_back(fmt::format(
        "fit residual {:.3g} exceeds 5 ADC steps: orientations not 45° apart or holds disturbed",
        resid));
  }
  return r;
}

}  // namespace accelpos::calibration
