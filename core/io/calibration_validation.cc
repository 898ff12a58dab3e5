// Plausibility rules of a calibration (formats.md, "Calibration (JSON)"). Each message names
// the JSON path of the offending field.
//
// Ranges, by raw units (chosen to catch unit mix-ups and typos, not to judge sensor quality):
//   volts:  0 < |gyro sensitivity| in (1e-5, 100) V/(rad/s)  (MEMS gyros: ~1e-3 .. 10);
//           accelerometer |S| entries < 10 V/g                (DAQ ranges are +-10 V).
//   counts: |gyro sensitivity| in (1e-3, 1e9) counts/(rad/s); |S| entries < 1e9 counts/g
//           (a 24-bit converter tops out near 1.7e7 counts).
//   si:     gyro sensitivity (dimensionless) in [0.5, 1.5]; S diagonal in [0.5 g, 1.5 g]
//           (an SI calibration corrects small scale errors; the identity is S = g I).
//   all:    gravity_mps2 in [9.7, 9.9] (Earth's surface spans 9.76 .. 9.84);
//           |delta_rad| <= 2 pi; a1 has delta_rad 0 and mirrored false (it defines the frame);
//           S symmetric to kSymmetryRelTol of its largest entry and |det S| > kSingularRelTol
//           times the largest entry squared; sigmas >= 0; values finite.
#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "core/io/calibration_json.h"

namespace accelpos {
namespace {

// Relative asymmetry S12 vs S21 tolerated: rounding of a symmetric matrix in print.
constexpr double kSymmetryRelTol = 1e-9;
// |det S| below this times max|S_ij|^2 is a singular (degenerate) sensor model.
constexpr double kSingularRelTol = 1e-9;

constexpr double kMinGravityMps2 = 9.7;
constexpr double kMaxGravityMps2 = 9.9;

struct UnitRanges {
  double gyro_min_abs;
  double gyro_max_abs;
  double accel_max_abs;
};

UnitRanges RangesFor(RawUnits units) {
  switch (units) {
    case RawUnits::kVolts:
      return {1e-5, 100.0, 10.0};
    case RawUnits::kCounts:
      return {1e-3, 1e9, 1e9};
    case RawUnits::kSi:
      return {0.5, 1.5, 0.0};  // accel: checked against g instead
  }
  return {1e-5, 100.0, 10.0};
}

const char* UnitLabel(RawUnits units) {
  switch (units) {
    case RawUnits::kVolts:
      return "V";
    case RawUnits::kCounts:
      return "counts";
    case RawUnits::kSi:
      return "(si)";
  }
  return "";
}

Status CheckFinite(double v, const std::string& path) {
  if (!std::isfinite(v)) return InvalidArgument(path + ": not a finite number");
  return Status::Ok();
}

Status CheckSigma(double v, const std::string& path) {
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(v, path));
  if (v < 0)
    return InvalidArgument(fmt::format("{}: a standard uncertainty must be >= 0 ({})", path, v));
  return Status::Ok();
}

Status CheckProvenance(const std::optional<Provenance>& p, const std::string& path) {
  if (!p) return Status::Ok();
  if (p->samples < 0)
    return InvalidArgument(fmt::format("{}.samples: must be >= 0 ({})", path, p->samples));
  if (p->spread) ACCELPOS_RETURN_IF_ERROR(CheckFinite(*p->spread, path + ".spread"));
  if (!p->recording_sha256.empty()) {
    bool hex = p->recording_sha256.size() == 64;
    for (char c : p->recording_sha256) {
      hex = hex && ((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F'));
    }
    if (!hex) return InvalidArgument(path + ".recording_sha256: expected 64 hexadecimal digits");
  }
  if (!p->details.is_null() && !p->details.is_object()) {
    return InvalidArgument(path + ".details: expected an object");
  }
  return Status::Ok();
}

Status CheckGyro(const GyroCalibration& g, RawUnits units) {
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(g.offset, "gyro.offset"));
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(g.offset_drift_per_s, "gyro.offset_drift_per_s"));
  const double s = g.sensitivity_per_rad_s;
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(s, "gyro.sensitivity_per_rad_s"));
  if (s == 0) return InvalidArgument("gyro.sensitivity_per_rad_s: must not be 0");
  const UnitRanges r = RangesFor(units);
  if (units == RawUnits::kSi) {
    if (s < r.gyro_min_abs || s > r.gyro_max_abs) {
      return InvalidArgument(fmt::format(
          "gyro.sensitivity_per_rad_s: {} is implausible for raw_units si (expected {} .. {})", s,
          r.gyro_min_abs, r.gyro_max_abs));
    }
  } else if (std::abs(s) <= r.gyro_min_abs || std::abs(s) >= r.gyro_max_abs) {
    return InvalidArgument(fmt::format(
        "gyro.sensitivity_per_rad_s: |{}| is implausible for raw_units {} (expected {} .. {} {} "
        "per rad/s)",
        s, RawUnitsName(units), r.gyro_min_abs, r.gyro_max_abs, UnitLabel(units)));
  }
  if (g.offset_sigma) ACCELPOS_RETURN_IF_ERROR(CheckSigma(*g.offset_sigma, "gyro.sigma.offset"));
  if (g.sensitivity_sigma) {
    ACCELPOS_RETURN_IF_ERROR(CheckSigma(*g.sensitivity_sigma, "gyro.sigma.sensitivity_per_rad_s"));
  }
  ACCELPOS_RETURN_IF_ERROR(CheckProvenance(g.offset_provenance, "gyro.provenance.offset"));
  ACCELPOS_RETURN_IF_ERROR(
      CheckProvenance(g.sensitivity_provenance, "gyro.provenance.sensitivity"));
  if (g.noise_model) {
    const GyroNoiseModel& m = *g.noise_model;
    if (m.arma) {
      const ArmaModel& a = *m.arma;
      if (a.p < 0 || a.q < 0) return InvalidArgument("gyro.noise_model.arma: p and q must be >= 0");
      if (a.ar.size() != static_cast<std::size_t>(a.p)) {
        return InvalidArgument(
            fmt::format("gyro.noise_model.arma.ar: {} coefficients for p = {}", a.ar.size(), a.p));
      }
      if (a.ma.size() != static_cast<std::size_t>(a.q)) {
        return InvalidArgument(
            fmt::format("gyro.noise_model.arma.ma: {} coefficients for q = {}", a.ma.size(), a.q));
      }
      for (double c : a.ar) ACCELPOS_RETURN_IF_ERROR(CheckFinite(c, "gyro.noise_model.arma.ar"));
      for (double c : a.ma) ACCELPOS_RETURN_IF_ERROR(CheckFinite(c, "gyro.noise_model.arma.ma"));
      ACCELPOS_RETURN_IF_ERROR(CheckSigma(a.sigma2, "gyro.noise_model.arma.sigma2"));
    }
    if (m.notch_hz && !(*m.notch_hz > 0 && std::isfinite(*m.notch_hz))) {
      return InvalidArgument(
          fmt::format("gyro.noise_model.notch_hz: must be > 0 ({})", *m.notch_hz));
    }
    if (!m.allan.is_null() && !m.allan.is_object()) {
      return InvalidArgument("gyro.noise_model.allan: expected an object");
    }
    ACCELPOS_RETURN_IF_ERROR(CheckProvenance(m.provenance, "gyro.noise_model.provenance"));
  }
  if (g.filter) {
    const GyroFilterSettings& f = *g.filter;
    if (f.sg_order < 0)
      return InvalidArgument(fmt::format("gyro.filter.sg_order: must be >= 0 ({})", f.sg_order));
    if (f.sg_window <= f.sg_order || f.sg_window % 2 == 0) {
      return InvalidArgument(fmt::format(
          "gyro.filter.sg_window: must be odd and larger than sg_order ({} with sg_order {})",
          f.sg_window, f.sg_order));
    }
    if (f.notch_hz && !(*f.notch_hz > 0 && std::isfinite(*f.notch_hz))) {
      return InvalidArgument(fmt::format("gyro.filter.notch_hz: must be > 0 ({})", *f.notch_hz));
    }
    if (!(f.notch_bandwidth_hz > 0 && std::isfinite(f.notch_bandwidth_hz))) {
      return InvalidArgument(
          fmt::format("gyro.filter.notch_bandwidth_hz: must be > 0 ({})", f.notch_bandwidth_hz));
    }
    if (f.hf_q) ACCELPOS_RETURN_IF_ERROR(CheckSigma(*f.hf_q, "gyro.filter.hf_q"));
    ACCELPOS_RETURN_IF_ERROR(CheckProvenance(f.provenance, "gyro.filter.provenance"));
  }
  return Status::Ok();
}

Status CheckSensitivity(const Mat2& s, const std::string& path, RawUnits units, double g) {
  for (int i = 0; i < 4; ++i) ACCELPOS_RETURN_IF_ERROR(CheckFinite(s(i / 2, i % 2), path));
  const double largest = s.cwiseAbs().maxCoeff();
  if (std::abs(s(0, 1) - s(1, 0)) > kSymmetryRelTol * largest) {
    return InvalidArgument(
        fmt::format("{}: matrix is not symmetric (S12={}, S21={})", path, s(0, 1), s(1, 0)));
  }
  const double det = s.determinant();
  if (!(std::abs(det) > kSingularRelTol * largest * largest)) {
    return InvalidArgument(fmt::format("{}: matrix is singular (det={})", path, det));
  }
  if (units == RawUnits::kSi) {
    for (int i = 0; i < 2; ++i) {
      if (s(i, i) < 0.5 * g || s(i, i) > 1.5 * g) {
        return InvalidArgument(fmt::format(
            "{}: S{}{}={} is implausible for raw_units si (expected 0.5 g .. 1.5 g, g={})", path,
            i + 1, i + 1, s(i, i), g));
      }
    }
  } else if (largest >= RangesFor(units).accel_max_abs) {
    return InvalidArgument(fmt::format(
        "{}: |S| entry {} is implausible for raw_units {} (< {} {} per g)", path, largest,
        RawUnitsName(units), RangesFor(units).accel_max_abs, UnitLabel(units)));
  }
  return Status::Ok();
}

Status CheckAccel(const AccelCalibration& a, int k, RawUnits units, double g) {
  const std::string path = "accelerometers." + AccelName(k);
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(a.bias.x(), path + ".bias"));
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(a.bias.y(), path + ".bias"));
  ACCELPOS_RETURN_IF_ERROR(
      CheckSensitivity(a.sensitivity_per_g, path + ".sensitivity_per_g", units, g));
  ACCELPOS_RETURN_IF_ERROR(CheckFinite(a.delta_rad, path + ".delta_rad"));
  if (std::abs(a.delta_rad) > 2 * std::numbers::pi) {
    return InvalidArgument(fmt::format("{}.delta_rad: |{}| exceeds 2 pi", path, a.delta_rad));
  }
  if (k == 0 && (a.delta_rad != 0 || a.mirrored)) {
    return InvalidArgument(path + ": a1 defines the frame (delta_rad must be 0, mirrored false)");
  }
  if (a.bias_sigma) {
    for (int i = 0; i < 2; ++i)
      ACCELPOS_RETURN_IF_ERROR(CheckSigma((*a.bias_sigma)(i), path + ".sigma.bias"));
  }
  if (a.sensitivity_sigma) {
    for (int i = 0; i < 4; ++i) {
      ACCELPOS_RETURN_IF_ERROR(
          CheckSigma((*a.sensitivity_sigma)(i / 2, i % 2), path + ".sigma.sensitivity_per_g"));
    }
  }
  if (a.delta_sigma_rad)
    ACCELPOS_RETURN_IF_ERROR(CheckSigma(*a.delta_sigma_rad, path + ".sigma.delta_rad"));
  ACCELPOS_RETURN_IF_ERROR(CheckProvenance(a.bias_provenance, path + ".provenance.bias"));
  ACCELPOS_RETURN_IF_ERROR(
      CheckProvenance(a.sensitivity_provenance, path + ".provenance.sensitivity"));
  ACCELPOS_RETURN_IF_ERROR(CheckProvenance(a.alignment_provenance, path + ".provenance.alignment"));
  return Status::Ok();
}

}  // namespace

Status ValidateCalibration(const Calibration& cal) {
  if (!(cal.gravity_mps2 >= kMinGravityMps2 && cal.gravity_mps2 <= kMaxGravityMps2)) {
    return InvalidArgument(fmt::format("gravity_mps2: {} is outside [{}, {}]", cal.gravity_mps2,
                                       kMinGravityMps2, kMaxGravityMps2));
  }
  if (cal.gyro) ACCELPOS_RETURN_IF_ERROR(CheckGyro(*cal.gyro, cal.raw_units));
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (cal.accelerometers[k]) {
      ACCELPOS_RETURN_IF_ERROR(
          CheckAccel(*cal.accelerometers[k], k, cal.raw_units, cal.gravity_mps2));
    }
  }
  if (!cal.unknown_fields.is_object()) return InvalidArgument("unknown_fields: expected an object");
  return Status::Ok();
}

}  // namespace accelpos
