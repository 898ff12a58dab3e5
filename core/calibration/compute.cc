#include "core/calibration/compute.h"

#include <chrono>
#include <cmath>
#include <ctime>
#include <span>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "core/calibration/accel_bias.h"
#include "core/calibration/alignment.h"
#include "core/calibration/dual_position.h"
#include "core/calibration/gyro_offset.h"
#include "core/calibration/gyro_sensitivity.h"
#include "core/calibration/holds.h"
#include "core/calibration/integral_correction.h"
#include "core/calibration/joint_multiposition.h"
#include "core/calibration/norm_residual.h"
#include "core/io/recording_csv.h"
#include "core/noise/noise_analysis.h"
#include "core/noise/noise_json.h"

namespace accelpos::calibration {

namespace {
constexpr double kNominalGyroVPerRadS = 1.4324;  // scenarios.md, 25 mV/(°/s)
constexpr double kNominalBiasV = 1.355;
constexpr double kNominalSVPerG = -0.145;
constexpr double kGyroRangeRadS = 75.0 * 3.141592653589793 / 180.0;  // ADXRS614
constexpr double kSeedAdcStepV = 20.0 / 16384.0;                     // 14 bit over ±10 V

struct Context {
  const Recording& rec;
  const ComputeOptions& opt;
  Calibration start;
  bool nominal = false;  // start uses datasheet values
  double adc_step = 0.0;
  double rate_hz = 0.0;
  nlohmann::json report = nlohmann::json::object();
};

Provenance MakeProvenance(const Context& c, const std::string& method, std::int64_t samples,
                          std::optional<double> spread, nlohmann::json details) {
  Provenance p;
  p.method = method;
  p.recording_sha256 = c.opt.recording_sha256;
  p.samples = samples;
  p.spread = spread;
  p.created_at = c.opt.created_at.empty() ? NowIso8601Utc() : c.opt.created_at;
  p.by = c.opt.by;
  p.details = std::move(details);
  return p;
}

HoldOptions MakeHoldOptions(const Context& c) {
  HoldOptions h;
  h.detector.sample_rate_hz = c.rate_hz;
  h.detector.accel_adc_step = c.adc_step;
  h.detector.gyro_adc_step = c.adc_step;
  return h;
}

Status StartCalibration(Context* c, const std::optional<Calibration>& existing) {
  const RecordingHeader& h = c->rec.header;
  if (existing) {
    if (existing->raw_units != h.units) {
      return InvalidArgument(fmt::format("--calibration: raw_units {} but the recording is {}",
                                         RawUnitsName(existing->raw_units), RawUnitsName(h.units)));
    }
    c->start = *existing;
  } else if (h.units == RawUnits::kSi) {
    c->start = Calibration::IdentitySi(std::max(1, h.channels.AccelSpan()));
    c->start.sensor_set = h.sensor_set;
  } else {
    c->nominal = true;
    c->start.sensor_set = h.sensor_set;
    c->start.raw_units = h.units;
  }
  // Fill missing components with nominal values (flagged) so every procedure has a start.
  if (!c->start.gyro && h.channels.gyro) {
    GyroCalibration g;
    g.sensitivity_per_rad_s = h.units == RawUnits::kSi ? 1.0 : kNominalGyroVPerRadS;
    g.offset = h.units == RawUnits::kSi ? 0.0 : c->rec.samples.front().gyro;
    c->start.gyro = g;
    c->nominal = c->nominal || h.units != RawUnits::kSi;
  }
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!h.channels.accel[k] || c->start.accelerometers[k]) continue;
    AccelCalibration a;
    if (h.units == RawUnits::kSi) {
      a.sensitivity_per_g = c->start.gravity_mps2 * Mat2::Identity();
    } else {
      a.bias.setConstant(kNominalBiasV);
      a.sensitivity_per_g = kNominalSVPerG * Mat2::Identity();
      c->nominal = true;
    }
    c->start.accelerometers[k] = a;
  }
  if (c->nominal) {
    c->report["warnings"].push_back(
        "no --calibration for a volts recording: starting from datasheet nominal values");
  }
  return Status::Ok();
}

double SaturationRaw(const Context& c) {
  if (c.opt.gyro_saturation_raw >= 0.0) return c.opt.gyro_saturation_raw;
  if (c.rec.header.units == RawUnits::kSi) return 0.0;  // range unknown: off
  return 0.98 * kGyroRangeRadS * std::abs(c.start.gyro->sensitivity_per_rad_s);
}

Status RunGyroOffset(Context* c, Calibration* out) {
  GyroOffsetOptions o;
  o.holds = MakeHoldOptions(*c);
  auto r = EstimateGyroOffsetStatic(c->rec.samples, c->rec.header.channels, o);
  GyroCalibration& g = *out->gyro;
  if (r.ok()) {
    g.offset = r->offset;
    g.offset_drift_per_s = r->offset_drift_per_s;
    g.offset_sigma = r->offset_sigma;
    g.offset_provenance =
        MakeProvenance(*c, "static-average", r->samples, std::nullopt, r->Details());
    c->report["gyro_offset"] = r->Details();
    c->report["gyro_offset"]["offset"] = r->offset;
    return Status::Ok();
  }
  // A recording with holds: one fresh offset per hold, their line gives offset and drift.
  ACCELPOS_ASSIGN_OR_RETURN(auto holds,
                            FindHolds(c->rec.samples, c->rec.header.channels, MakeHoldOptions(*c)));
  auto f = FreshOffsetsFromHolds(holds);
  if (!f.ok()) return FailedPrecondition(r.status().message() + "; " + f.status().message());
  std::int64_t n = 0;
  for (const auto& h : holds) n += h.samples;
  nlohmann::json d = {{"holds", holds.size()},
                      {"t_s", f->t_s},
                      {"offsets", f->offset},
                      {"drift_per_s", f->drift_per_s},
                      {"static_average_refused", r.status().message()}};
  g.offset = f->offset_at_t0;
  g.offset_drift_per_s = f->drift_per_s;
  g.offset_sigma = f->spread / std::sqrt(static_cast<double>(holds.size()));
  g.offset_provenance = MakeProvenance(*c, "fresh-offsets", n, f->spread, d);
  c->report["gyro_offset"] = d;
  return Status::Ok();
}

// gyro.noise_model from a static recording (positioning-math.md §8, the seed's Chapter 5): the
// longest static period in rad/s (through the starting sensitivity, centred on the period's own
// mean) through noise::AnalyzeNoise, the sequence `accelpos analyze` runs too: the overlapping
// Allan deviation and its IEEE coefficients (joint NNLS fit with the band limit and the
// periodic components), the strongest periodic component of the Welch PSD as the notch
// frequency (the seed's ≈ 2.5 Hz error), and the ARMA order that the seed's candidates select
// by AIC, fitted on at most kMaxArmaSamples (the exact likelihood costs O(N) per evaluation;
// 360 000 samples ≈ 0.3 s).
Status RunNoiseModel(Context* c, Calibration* out) {
  constexpr double kMinStatic_s = 60.0;  // ≥ 51 clusters at τ ≈ 1 s for a 10 % ADEV error (§8)
  constexpr std::size_t kMaxArmaSamples = 360000;
  ACCELPOS_ASSIGN_OR_RETURN(auto holds,
                            FindHolds(c->rec.samples, c->rec.header.channels, MakeHoldOptions(*c)));
  if (holds.empty()) return FailedPrecondition("noise-model: the recording has no static period");
  // formats.md: nothing is computed across a gap, so each hold counts by its longest gap-free
  // part (an Allan cluster or a Welch segment over a gap would join unrelated stretches).
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(c->rec.samples));
  auto gap_free = [&](const Hold& h) {
    return LongestGapFreePart(time_base, {static_cast<std::size_t>(h.begin_index),
                                          static_cast<std::size_t>(h.end_index) + 1});
  };
  const Hold* best = &holds.front();
  for (const Hold& h : holds) {
    if (gap_free(h).size() > gap_free(*best).size()) best = &h;
  }
  const SampleRange part = gap_free(*best);
  const double duration_s = c->rec.samples[part.end - 1].t_s - c->rec.samples[part.begin].t_s;
  if (duration_s < kMinStatic_s) {
    return FailedPrecondition(fmt::format(
        "noise-model: the longest static period lasts {:.1f} s; the Allan deviation and the "
        "ARMA fit need at least {:.0f} s",
        duration_s, kMinStatic_s));
  }
  const double sensitivity = c->start.gyro->sensitivity_per_rad_s;
  std::vector<double> w;
  w.reserve(part.size());
  for (std::size_t i = part.begin; i < part.end; ++i) {
    w.push_back((c->rec.samples[i].gyro - best->mean_gyro) / sensitivity);
  }
  GyroNoiseModel model;
  nlohmann::json details = {{"t_begin_s", c->rec.samples[part.begin].t_s},
                            {"t_end_s", c->rec.samples[part.end - 1].t_s},
                            {"samples", w.size()},
                            {"rate_hz", c->rate_hz}};
  noise::NoiseAnalysisOptions nao;
  nao.sample_rate_hz = c->rate_hz;
  nao.stationarity_tests = false;
  nao.max_arma_samples = kMaxArmaSamples;
  ACCELPOS_ASSIGN_OR_RETURN(const noise::NoiseAnalysisResult na, noise::AnalyzeNoise(w, nao));
  ACCELPOS_RETURN_IF_ERROR(na.periodic_status);
  ACCELPOS_RETURN_IF_ERROR(na.ieee_status);
  if (!na.arma_status.ok()) {
    return FailedPrecondition(fmt::format("noise-model: ARMA: {}", na.arma_status.message()));
  }
  nlohmann::json periodic = nlohmann::json::array();
  for (const auto& p : na.periodic.components) {
    periodic.push_back({{"hz", p.frequency_hz}, {"amplitude_rad_s", p.amplitude}});
  }
  if (!na.periodic.components.empty()) model.notch_hz = na.periodic.components.front().frequency_hz;
  details["periodic"] = periodic;
  const noise::AllanResult& allan = na.allan;
  model.allan = noise::IeeeCoefficientsToJson(na.ieee);
  model.arma = na.arma.fits[na.arma.best].model;
  details["arma"] = noise::ArmaFitToJson(na.arma.fits[na.arma.best]);
  details["arma_samples"] = na.arma_samples;
  model.provenance = MakeProvenance(*c, "allan-nnls+welch+arma-aic",
                                    static_cast<std::int64_t>(w.size()), std::nullopt, details);
  out->gyro->noise_model = model;
  c->report["noise_model"] = details;
  c->report["noise_model"]["coefficients"] = model.allan;
  c->report["allan"] = noise::AllanToJson(allan);  // the curve, for plotting (Compute returns it)
  if (c->nominal) {
    c->report["warnings"].push_back(
        "noise-model: the gyro sensitivity is a datasheet value; rad/s figures share its error");
  }
  return Status::Ok();
}

Status RunIntegralCorrection(Context* c, Calibration* out) {
  IntegralCorrectionOptions o;
  o.static_detector = MakeHoldOptions(*c).detector;
  o.offset = c->start.gyro->offset;
  o.offset_drift_per_s = c->start.gyro->offset_drift_per_s;
  o.sensitivity_per_rad_s = c->start.gyro->sensitivity_per_rad_s;
  ACCELPOS_ASSIGN_OR_RETURN(auto r,
                            ComputeIntegralCorrection(c->rec.samples, c->rec.header.channels, o));
  GyroCalibration& g = *out->gyro;
  g.offset = r.offset_accurate;
  g.offset_drift_per_s = o.offset_drift_per_s;
  const double n = std::max(1, r.summary.pairs_accepted);
  g.offset_sigma = r.d_offset_spread / std::sqrt(n);
  g.offset_provenance =
      MakeProvenance(*c, "integral-correction", r.samples_used, r.d_offset_spread, r.Details());
  c->report["integral_correction"] = r.Details();
  c->report["integral_correction"]["d_offset"] = r.d_offset;
  return Status::Ok();
}

Status RunGyroSensitivity(Context* c, Calibration* out) {
  EncoderMovesOptions mo;
  mo.holds = MakeHoldOptions(*c);
  mo.saturation_raw = SaturationRaw(*c);
  auto moves = EstimateGyroSensitivityFromMoves(c->rec.samples, c->rec.header.channels, mo);
  Result<GyroSensitivityResult> r = moves;
  if (!moves.ok()) {
    SweepRegressionOptions so;
    so.window_s = c->opt.sweep_window_s;
    so.saturation_raw = mo.saturation_raw;
    r = EstimateGyroSensitivityFromSweeps(c->rec.samples, c->rec.header.channels, so);
    if (!r.ok()) {
      return FailedPrecondition(moves.status().message() + "; sweeps: " + r.status().message());
    }
    r->warnings.push_back("encoder moves refused: " + moves.status().message());
  }
  GyroCalibration& g = *out->gyro;
  g.sensitivity_per_rad_s = r->sensitivity_per_rad_s;
  g.sensitivity_sigma = r->sensitivity_sigma;
  nlohmann::json d = r->Details();
  d["spread_unit"] = "percent";
  g.sensitivity_provenance = MakeProvenance(*c, r->method, r->samples, r->spread_percent, d);
  c->report["gyro_sensitivity"] = d;
  c->report["gyro_sensitivity"]["sensitivity_per_rad_s"] = r->sensitivity_per_rad_s;
  return Status::Ok();
}

Status RunAccelBias(Context* c, Calibration* out) {
  ACCELPOS_ASSIGN_OR_RETURN(auto holds,
                            FindHolds(c->rec.samples, c->rec.header.channels, MakeHoldOptions(*c)));
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!c->rec.header.channels.accel[k]) continue;
    AccelBiasOptions o;
    o.adc_step = c->adc_step;
    const Mat2& s = c->start.accelerometers[k]->sensitivity_per_g;
    o.abs_sensitivity_per_g = 0.5 * (std::abs(s(0, 0)) + std::abs(s(1, 1)));
    ACCELPOS_ASSIGN_OR_RETURN(auto r, EstimateAccelBias8Orient(holds, k, o));
    AccelCalibration& a = *out->accelerometers[k];
    a.bias = r.bias_fit;
    a.bias_sigma = r.bias_sigma;
    a.bias_provenance = MakeProvenance(*c, "8-orientation/two-face-fit", r.samples,
                                       (r.bias_fit - r.bias_peak_valley).norm(), r.Details());
    c->report[AccelName(k)]["accel_bias"] = r.Details();
  }
  return Status::Ok();
}

// Samples the holds hold (the data a hold-based estimate used).
std::int64_t HoldSamples(const std::vector<Hold>& holds) {
  std::int64_t n = 0;
  for (const auto& h : holds) n += h.samples;
  return n;
}

Status RunDualPosition(Context* c, Calibration* out) {
  const auto& ch = c->rec.header.channels;
  if (!ch.gyro) return FailedPrecondition("dual-position: needs the gyro column");
  ACCELPOS_ASSIGN_OR_RETURN(auto holds, FindHolds(c->rec.samples, ch, MakeHoldOptions(*c)));
  if (holds.size() < 2) {
    return FailedPrecondition(
        fmt::format("dual-position: {} static period(s) found, need >= 2", holds.size()));
  }
  ACCELPOS_RETURN_IF_ERROR(
      IntegrateGyroAngles(c->rec.samples, c->start.gyro->sensitivity_per_rad_s, &holds));
  // Holds must see gravity in the sensors' plane: |S0⁻¹(V − O0)| within 1 g ± 20 % (the
  // starting calibration is within a few %). Sensors lying flat (accel-bias recordings) read
  // ~0 g in-plane and are refused rather than fitted.
  constexpr double kPlaneToleranceG = 0.2;
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    const AccelCalibration& s0 = *c->start.accelerometers[k];
    for (std::size_t j = 0; j < holds.size(); ++j) {
      const double norm_g =
          (s0.sensitivity_per_g.inverse() * (holds[j].mean_accel[k] - s0.bias)).norm();
      if (std::abs(norm_g - 1.0) > kPlaneToleranceG) {
        return FailedPrecondition(fmt::format(
            "dual-position: {} reads {:.3f} g in hold {} (t = {:.2f} s): gravity is not in the "
            "sensor's plane, or the starting calibration is wrong",
            AccelName(k), norm_g, j, holds[j].t_begin_s));
      }
    }
  }
  c->report["holds"] = HoldsJson(holds, ch);
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    const AccelCalibration& s0 = *c->start.accelerometers[k];
    nlohmann::json rep;
    JointMultipositionOptions jo;
    jo.bias0 = s0.bias;
    jo.sensitivity0 = s0.sensitivity_per_g;
    jo.adc_step = c->adc_step;
    if (c->rec.header.units == RawUnits::kSi) {
      jo.bias_prior_sigma = 3e-3 / 0.145 * c->start.gravity_mps2;  // 3 mV at 145 mV/g
    }
    auto joint = EstimateJointMultiposition(holds, k, jo);
    std::optional<Vec2> refined_bias;
    if (joint.ok() && joint->summary.converged) {
      rep["joint"] = joint->Details();
      refined_bias = joint->bias;
    } else {
      rep["joint_refused"] = joint.ok() ? joint->summary.message : joint.status().message();
    }
    // Pair estimates with the starting bias (online form) and with the refined bias.
    Result<DualPositionEstimate> pairs_est = FailedPrecondition("not run");
    for (int pass = 0; pass < (refined_bias ? 2 : 1); ++pass) {
      DualPositionOptions po;
      po.bias = pass == 0 ? s0.bias : *refined_bias;
      po.nominal_sensitivity = s0.sensitivity_per_g;
      ACCELPOS_ASSIGN_OR_RETURN(auto est, DualPositionEstimator::Create(po));
      for (const auto& h : holds) {
        // Refined pass: the joint estimate's gyro scale corrects the angles too.
        const double kappa = pass == 0 ? 1.0 : joint->gyro_scale;
        ACCELPOS_RETURN_IF_ERROR(est.AddHold(h.mean_accel[k], kappa * h.gyro_angle_rad));
      }
      auto e = est.Estimate();
      const char* key = pass == 0 ? "pairs_starting_bias" : "pairs_refined_bias_and_gyro_scale";
      if (e.ok()) {
        rep[key] = {
            {"sxx", e->sensitivity(0, 0)},
            {"syy", e->sensitivity(1, 1)},
            {"sxy", e->sensitivity(0, 1)},
            {"spread_percent", {e->spread_percent(0), e->spread_percent(1), e->spread_percent(2)}},
            {"accepted", e->pairs_accepted},
            {"skipped", e->pairs_skipped},
            {"outliers", e->pairs_outliers},
            {"pairs", est.PairsJson()}};
        if (pass == 0 || refined_bias) pairs_est = e;
      } else {
        rep[key] = {{"refused", e.status().message()}};
      }
    }
    AccelCalibration& a = *out->accelerometers[k];
    if (refined_bias) {
      a.bias = joint->bias;
      a.bias_sigma = joint->bias_sigma;
      a.sensitivity_per_g = joint->sensitivity;
      Mat2 ss;
      ss << joint->sensitivity_sigma(0), joint->sensitivity_sigma(2), joint->sensitivity_sigma(2),
          joint->sensitivity_sigma(1);
      a.sensitivity_sigma = ss;
      const std::optional<double> spread =
          pairs_est.ok() ? std::optional<double>(pairs_est->spread_percent(0)) : std::nullopt;
      const std::int64_t n = HoldSamples(holds);
      a.bias_provenance = MakeProvenance(*c, "dual-position/joint", n, std::nullopt, rep);
      a.sensitivity_provenance = MakeProvenance(*c, "dual-position/joint", n, spread, rep);
    } else if (pairs_est.ok()) {
      a.sensitivity_per_g = pairs_est->sensitivity;
      Mat2 ss;
      ss << pairs_est->sigma(0), pairs_est->sigma(2), pairs_est->sigma(2), pairs_est->sigma(1);
      a.sensitivity_sigma = ss;
      a.sensitivity_provenance = MakeProvenance(*c, "dual-position/pairs", HoldSamples(holds),
                                                pairs_est->spread_percent(0), rep);
    } else {
      return FailedPrecondition(
          fmt::format("dual-position {}: neither the joint estimate nor "
                      "any pair is usable: {}",
                      AccelName(k), pairs_est.status().message()));
    }
    // The seed's Figure 4-6 validation, with the starting and the new calibration.
    ACCELPOS_ASSIGN_OR_RETURN(auto residual_start, AccelNormResiduals(c->rec.samples, k, s0.bias,
                                                                      s0.sensitivity_per_g, holds));
    ACCELPOS_ASSIGN_OR_RETURN(auto residual_final, AccelNormResiduals(c->rec.samples, k, a.bias,
                                                                      a.sensitivity_per_g, holds));
    c->report[AccelName(k)]["dual_position"] = rep;
    c->report[AccelName(k)]["norm_residual"] = {{"starting", residual_start.ToJson()},
                                                {"final", residual_final.ToJson()}};
  }
  return Status::Ok();
}

Status RunAlignment(Context* c, Calibration* out) {
  const auto& ch = c->rec.header.channels;
  ACCELPOS_ASSIGN_OR_RETURN(auto holds, FindHolds(c->rec.samples, ch, MakeHoldOptions(*c)));
  bool any = false;
  for (int k = 1; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k] || !ch.accel[0]) continue;
    any = true;
    ACCELPOS_ASSIGN_OR_RETURN(auto r, EstimateAlignment(holds, c->start, k, AlignmentOptions{}));
    AccelCalibration& a = *out->accelerometers[k];
    a.delta_rad = r.delta_rad;
    a.mirrored = r.mirrored;
    a.delta_sigma_rad = r.delta_sigma_rad;
    std::int64_t n = 0;
    for (const auto& h : holds) n += h.samples;
    a.alignment_provenance =
        MakeProvenance(*c, "static-gravity-direction", n, r.delta_spread_rad, r.Details());
    c->report[AccelName(k)]["alignment"] = r.Details();
    c->report[AccelName(k)]["alignment"]["delta_rad"] = r.delta_rad;
    c->report["initial_link_angle_rad"] = r.initial_link_angle_rad;
  }
  if (!any) return FailedPrecondition("alignment: needs a1 and at least one more accelerometer");
  return Status::Ok();
}
}  // namespace

const std::vector<std::string>& CalibrationKindNames() {
  static const std::vector<std::string> names = {
      "gyro-offset",   "integral-correction", "gyro-sensitivity", "accel-bias",
      "dual-position", "alignment",           "noise-model"};
  return names;
}

Result<CalibrationKind> ParseCalibrationKind(const std::string& name) {
  const auto& names = CalibrationKindNames();
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (names[i] == name) return static_cast<CalibrationKind>(i);
  }
  return InvalidArgument(
      fmt::format("KIND: unknown '{}' (one of {})", name, fmt::join(names, ", ")));
}

Status ComputeOptions::Validate() const {
  if (!(sweep_window_s > 0.0)) return InvalidArgument("sweep_window_s: must be > 0");
  return Status::Ok();
}

std::string NowIso8601Utc() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

Result<ComputeOutcome> ComputeCalibrationComponent(CalibrationKind kind, const Recording& recording,
                                                   const std::optional<Calibration>& existing,
                                                   const ComputeOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (recording.header.units == RawUnits::kCounts) {
    return InvalidArgument("recording: counts are not supported by the calibration procedures");
  }
  Context c{recording, options, {}, false, 0.0, 0.0, nlohmann::json::object()};
  ACCELPOS_ASSIGN_OR_RETURN(c.rate_hz, SampleRateHz(recording.samples));
  c.adc_step = options.adc_step >= 0.0                      ? options.adc_step
               : recording.header.units == RawUnits::kVolts ? kSeedAdcStepV
                                                            : 0.0;
  ACCELPOS_RETURN_IF_ERROR(StartCalibration(&c, existing));
  Calibration out = c.start;
  // Nominal placeholders are not results: the output starts from `existing` or an empty set.
  if (!existing) {
    out = Calibration{};
    out.sensor_set = c.start.sensor_set;
    out.raw_units = c.start.raw_units;
    out.gravity_mps2 = c.start.gravity_mps2;
    out.gyro = c.start.gyro;
    out.accelerometers = c.start.accelerometers;
  }
  const auto& ch = recording.header.channels;
  const bool gyro_kind =
      kind == CalibrationKind::kGyroOffset || kind == CalibrationKind::kIntegralCorrection ||
      kind == CalibrationKind::kGyroSensitivity || kind == CalibrationKind::kNoiseModel;
  if (gyro_kind && !ch.gyro) return FailedPrecondition("recording: no gyro column");
  if (!gyro_kind && ch.AccelCount() == 0) {
    return FailedPrecondition("recording: no accelerometer columns");
  }
  switch (kind) {
    case CalibrationKind::kGyroOffset:
      ACCELPOS_RETURN_IF_ERROR(RunGyroOffset(&c, &out));
      break;
    case CalibrationKind::kIntegralCorrection:
      ACCELPOS_RETURN_IF_ERROR(RunIntegralCorrection(&c, &out));
      break;
    case CalibrationKind::kGyroSensitivity:
      ACCELPOS_RETURN_IF_ERROR(RunGyroSensitivity(&c, &out));
      break;
    case CalibrationKind::kAccelBias:
      ACCELPOS_RETURN_IF_ERROR(RunAccelBias(&c, &out));
      break;
    case CalibrationKind::kDualPosition:
      ACCELPOS_RETURN_IF_ERROR(RunDualPosition(&c, &out));
      break;
    case CalibrationKind::kAlignment:
      ACCELPOS_RETURN_IF_ERROR(RunAlignment(&c, &out));
      break;
    case CalibrationKind::kNoiseModel:
      ACCELPOS_RETURN_IF_ERROR(RunNoiseModel(&c, &out));
      break;
  }
  c.report["kind"] = CalibrationKindNames()[static_cast<std::size_t>(kind)];
  c.report["starting_calibration_nominal"] = c.nominal;
  return ComputeOutcome{std::move(out), std::move(c.report)};
}

}  // namespace accelpos::calibration
