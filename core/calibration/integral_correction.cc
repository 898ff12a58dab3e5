#include "core/calibration/integral_correction.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace accelpos::calibration {

Status IntegralCorrectionOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(static_detector.Validate());
  if (!std::isfinite(offset) || !std::isfinite(offset_drift_per_s)) {
    return InvalidArgument("offset/offset_drift_per_s: must be finite");
  }
  if (!std::isfinite(sensitivity_per_rad_s) || sensitivity_per_rad_s == 0.0) {
    return InvalidArgument("sensitivity_per_rad_s: must be finite and non-zero");
  }
  if (!(static_margin_fraction >= 0.0 && static_margin_fraction <= 0.5)) {
    return InvalidArgument("static_margin_fraction: must be in [0, 0.5]");
  }
  if (!(min_rotation_rad >= 0.0)) return InvalidArgument("min_rotation_rad: must be >= 0");
  if (!(max_angle_mismatch_rad >= 0.0)) {
    return InvalidArgument("max_angle_mismatch_rad: must be >= 0");
  }
  if (!(max_gyro_angle_mismatch_fraction >= 0.0)) {
    return InvalidArgument("max_gyro_angle_mismatch_fraction: must be >= 0");
  }
  return Status::Ok();
}

double IntegralOffsetCorrection(const std::vector<double>& cw_raw,
                                const std::vector<double>& ccw_raw, double offset) {
  // positioning-math.md §6, Eq. 3-5.
  double sum = 0.0;
  for (double v : cw_raw) sum += v - offset;
  for (double v : ccw_raw) sum += v - offset;
  const double n = static_cast<double>(cw_raw.size() + ccw_raw.size());
  return n > 0 ? sum / n : 0.0;
}

Result<IntegralCorrectionResult> ComputeIntegralCorrection(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const IntegralCorrectionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (!channels.gyro) return FailedPrecondition("recording has no column 'gyro'");
  if (options.require_encoder && !channels.encoder) {
    return FailedPrecondition("recording has no column 'encoder' (require_encoder)");
  }
  IntegralCorrectionResult r;
  ACCELPOS_ASSIGN_OR_RETURN(
      signal::StaticDetectionResult detection,
      signal::DetectStaticPeriods(samples, channels, options.static_detector));
  r.static_periods = std::move(detection.periods);
  const double rate_hz = options.static_detector.sample_rate_hz;
  const bool encoder = channels.encoder;

  for (std::size_t i = 0; i + 1 < r.static_periods.size(); ++i) {
    const auto& a = r.static_periods[i];
    const auto& b = r.static_periods[i + 1];
    RotationSegment seg;
    seg.begin_index = a.end_index -
                      static_cast<std::int64_t>(options.static_margin_fraction *
                                                static_cast<double>(a.samples())) +
                      1;
    seg.end_index = b.begin_index +
                    static_cast<std::int64_t>(options.static_margin_fraction *
                                              static_cast<double>(b.samples())) -
                    1;
    seg.begin_index = std::max(seg.begin_index, a.begin_index);
    seg.end_index = std::min(seg.end_index, b.end_index);
    seg.t_begin_s = samples[seg.begin_index].t_s;
    seg.t_end_s = samples[seg.end_index].t_s;
    seg.samples = seg.end_index - seg.begin_index + 1;
    double sum = 0.0;
    for (std::int64_t k = seg.begin_index; k <= seg.end_index; ++k) {
      const Sample& s = samples[k];
      sum += s.gyro - (options.offset + options.offset_drift_per_s * s.t_s);
    }
    seg.sum_v_minus_o = sum;
    seg.gyro_angle_rad = sum / (options.sensitivity_per_rad_s * rate_hz);
    seg.encoder_angle_rad = encoder ? b.mean_encoder_rad - a.mean_encoder_rad
                                    : std::numeric_limits<double>::quiet_NaN();
    if (std::abs(seg.gyro_angle_rad) < options.min_rotation_rad) continue;
    r.rotations.push_back(seg);
  }

  double pooled_sum = 0.0;
  std::int64_t pooled_n = 0;
  std::vector<double> pair_values;
  for (std::size_t i = 0; i + 1 < r.rotations.size();) {
    const RotationSegment& x = r.rotations[i];
    const RotationSegment& y = r.rotations[i + 1];
    IntegralCorrectionPair p;
    p.first = static_cast<int>(i);
    p.second = static_cast<int>(i + 1);
    p.d_offset = (x.sum_v_minus_o + y.sum_v_minus_o) / static_cast<double>(x.samples + y.samples);
    if ((x.gyro_angle_rad > 0) == (y.gyro_angle_rad > 0)) {
      p.reason = "rotations turn the same way";
      p.angle_mismatch_rad = x.gyro_angle_rad + y.gyro_angle_rad;
    } else if (encoder) {
      p.angle_mismatch_rad = x.encoder_angle_rad + y.encoder_angle_rad;
      if (std::abs(p.angle_mismatch_rad) <= options.max_angle_mismatch_rad) {
        p.accepted = true;
      } else {
        p.reason = fmt::format("encoder angles {:.6g} and {:.6g} rad differ by {:.3g} rad > {:.3g}",
                               x.encoder_angle_rad, y.encoder_angle_rad, p.angle_mismatch_rad,
                               options.max_angle_mismatch_rad);
      }
    } else {
      p.angle_mismatch_rad = x.gyro_angle_rad + y.gyro_angle_rad;
      const double limit = options.max_gyro_angle_mismatch_fraction *
                           std::max(std::abs(x.gyro_angle_rad), std::abs(y.gyro_angle_rad));
      if (std::abs(p.angle_mismatch_rad) <= limit) {
        p.accepted = true;
      } else {
        p.reason = fmt::format("gyro angles {:.6g} and {:.6g} rad differ by {:.3g} rad > {:.3g}",
                               x.gyro_angle_rad, y.gyro_angle_rad, p.angle_mismatch_rad, limit);
      }
    }
    r.pairs.push_back(p);
    if (p.accepted) {
      pooled_sum += x.sum_v_minus_o + y.sum_v_minus_o;
      pooled_n += x.samples + y.samples;
      pair_values.push_back(p.d_offset);
      ++r.summary.pairs_accepted;
      i += 2;
    } else {
      ++r.summary.pairs_refused;
      i += 1;
    }
  }
  r.summary.static_periods = static_cast<int>(r.static_periods.size());
  r.summary.rotations = static_cast<int>(r.rotations.size());
  r.samples_used = pooled_n;
  if (pooled_n == 0) {
    std::string why = fmt::format("no cw/ccw pair accepted ({} static periods, {} rotations",
                                  r.summary.static_periods, r.summary.rotations);
    for (const auto& p : r.pairs)
      why += fmt::format("; pair {}-{}: {}", p.first, p.second, p.reason);
    return FailedPrecondition(why + ")");
  }
  r.d_offset = pooled_sum / static_cast<double>(pooled_n);
  r.offset_accurate = options.offset + r.d_offset;
  if (pair_values.size() > 1) {
    double mean = 0.0;
    for (double v : pair_values) mean += v;
    mean /= static_cast<double>(pair_values.size());
    double ss = 0.0;
    for (double v : pair_values) ss += (v - mean) * (v - mean);
    r.d_offset_spread = std::sqrt(ss / static_cast<double>(pair_values.size() - 1));
  }
  r.summary.ok = true;
  r.summary.message = fmt::format("{} pairs accepted, {} refused; dO = {:.6g}",
                                  r.summary.pairs_accepted, r.summary.pairs_refused, r.d_offset);
  return r;
}

nlohmann::json IntegralCorrectionResult::Details() const {
  nlohmann::json j;
  nlohmann::json holds = nlohmann::json::array();
  for (const auto& p : static_periods) {
    holds.push_back(
        {{"t_begin_s", p.t_begin_s}, {"t_end_s", p.t_end_s}, {"mean_gyro", p.mean_gyro}});
  }
  nlohmann::json rots = nlohmann::json::array();
  for (const auto& s : rotations) {
    nlohmann::json o = {{"t_begin_s", s.t_begin_s},
                        {"t_end_s", s.t_end_s},
                        {"samples", s.samples},
                        {"gyro_angle_rad", s.gyro_angle_rad}};
    if (std::isfinite(s.encoder_angle_rad)) o["encoder_angle_rad"] = s.encoder_angle_rad;
    rots.push_back(o);
  }
  nlohmann::json pj = nlohmann::json::array();
  for (const auto& p : pairs) {
    nlohmann::json o = {{"rotations", {p.first, p.second}},
                        {"d_offset", p.d_offset},
                        {"angle_mismatch_rad", p.angle_mismatch_rad},
                        {"accepted", p.accepted}};
    if (!p.accepted) o["reason"] = p.reason;
    pj.push_back(o);
  }
  j["static_periods"] = holds;
  j["rotations"] = rots;
  j["pairs"] = pj;
  j["d_offset"] = d_offset;
  j["d_offset_spread"] = d_offset_spread;
  return j;
}

}  // namespace accelpos::calibration
