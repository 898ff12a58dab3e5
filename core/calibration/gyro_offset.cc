#include "core/calibration/gyro_offset.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/noise/allan.h"

namespace accelpos::calibration {

Status GyroOffsetOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(holds.Validate());
  if (!(min_duration_s > 0.0)) return InvalidArgument("min_duration_s: must be > 0");
  if (!(min_static_fraction > 0.0 && min_static_fraction <= 1.0)) {
    return InvalidArgument("min_static_fraction: must be in (0, 1]");
  }
  for (double t : advice_targets) {
    if (!(t > 0.0)) return InvalidArgument("advice_targets: must be > 0");
  }
  return Status::Ok();
}

nlohmann::json GyroOffsetResult::Details() const {
  nlohmann::json adv = nlohmann::json::array();
  for (const auto& a : advice) {
    nlohmann::json j = {
        {"target", a.target}, {"best_adev", a.best_adev}, {"best_tau_s", a.best_tau_s}};
    j["required_s"] = a.required_s ? nlohmann::json(*a.required_s) : nlohmann::json(nullptr);
    adv.push_back(j);
  }
  return {{"duration_s", duration_s},
          {"offset_drift_per_s", offset_drift_per_s},
          {"allan_advice", adv},
          {"warnings", warnings}};
}

namespace {
// Ordinary least squares y = a + b t.
void LineFit(const std::vector<double>& t, const std::vector<double>& y, double* a, double* b) {
  const double n = static_cast<double>(t.size());
  double st = 0, sy = 0;
  for (std::size_t i = 0; i < t.size(); ++i) st += t[i], sy += y[i];
  const double mt = st / n, my = sy / n;
  double stt = 0, sty = 0;
  for (std::size_t i = 0; i < t.size(); ++i) {
    stt += (t[i] - mt) * (t[i] - mt);
    sty += (t[i] - mt) * (y[i] - my);
  }
  *b = stt > 0.0 ? sty / stt : 0.0;
  *a = my - *b * mt;
}
}  // namespace

Result<GyroOffsetResult> EstimateGyroOffsetStatic(const std::vector<Sample>& samples,
                                                  const ChannelSet& channels,
                                                  const GyroOffsetOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (!channels.gyro) return FailedPrecondition("gyro-offset: the recording has no gyro column");
  ACCELPOS_ASSIGN_OR_RETURN(const double rate_hz, SampleRateHz(samples));
  GyroOffsetResult r;
  r.duration_s = samples.back().t_s - samples.front().t_s;
  if (r.duration_s < options.min_duration_s) {
    return FailedPrecondition(fmt::format("gyro-offset: recording too short ({:.3g} s < {:.3g} s)",
                                          r.duration_s, options.min_duration_s));
  }
  HoldOptions ho = options.holds;
  ho.edge_trim_s = 0.0;
  ACCELPOS_ASSIGN_OR_RETURN(auto holds, FindHolds(samples, channels, ho));
  std::int64_t static_n = 0;
  for (const auto& h : holds) static_n += h.samples;
  const double fraction = static_cast<double>(static_n) / static_cast<double>(samples.size());
  if (fraction < options.min_static_fraction) {
    return FailedPrecondition(fmt::format(
        "gyro-offset: only {:.1f} % of the samples are static (need {:.0f} %): the link moved; "
        "use integral-correction or fresh offsets from a recording with holds",
        100.0 * fraction, 100.0 * options.min_static_fraction));
  }
  std::vector<double> rate;
  rate.reserve(samples.size());
  std::vector<double> t;
  t.reserve(samples.size());
  const double shift = samples.front().gyro;
  for (const auto& h : holds) {
    for (std::int64_t i = h.begin_index; i <= h.end_index; ++i) {
      rate.push_back(samples[static_cast<std::size_t>(i)].gyro - shift);
      t.push_back(samples[static_cast<std::size_t>(i)].t_s);
    }
  }
  double sum = 0.0;
  for (double v : rate) sum += v;
  r.samples = static_cast<std::int64_t>(rate.size());
  r.offset = shift + sum / static_cast<double>(rate.size());
  double a = 0.0, b = 0.0;
  LineFit(t, rate, &a, &b);
  r.offset_drift_per_s = b;
  // Allan deviation of the static samples (raw units); tau = m / rate.
  ACCELPOS_ASSIGN_OR_RETURN(auto cum, noise::BuildCumulativeRate(rate));
  const auto sizes = noise::OctaveClusterSizes(cum.n() / 3);
  double var = 0.0;
  for (double v : rate) var += (v - (r.offset - shift)) * (v - (r.offset - shift));
  var /= std::max<double>(1.0, static_cast<double>(rate.size()) - 1.0);
  r.offset_sigma = std::sqrt(var / static_cast<double>(rate.size()));
  std::vector<std::pair<double, double>> adev;  // (tau, adev)
  for (auto m : sizes) {
    adev.emplace_back(static_cast<double>(m) / rate_hz, std::sqrt(noise::OverlappingAvar(cum, m)));
  }
  if (!adev.empty()) r.offset_sigma = std::max(r.offset_sigma, adev.back().second);
  for (double target : options.advice_targets) {
    AllanAdvice ad;
    ad.target = target;
    ad.best_adev = adev.empty() ? 0.0 : adev.front().second;
    for (const auto& [tau, d] : adev) {
      if (d <= ad.best_adev) ad.best_adev = d, ad.best_tau_s = tau;
      if (!ad.required_s && d <= target) ad.required_s = tau;
    }
    if (!ad.required_s) {
      r.warnings.push_back(fmt::format(
          "an offset error of {:.3g} needs more than this recording ({:.0f} s); the smallest "
          "Allan deviation is {:.3g} at {:.3g} s",
          target, r.duration_s, ad.best_adev, ad.best_tau_s));
    }
    r.advice.push_back(ad);
  }
  return r;
}

Result<FreshOffsets> FreshOffsetsFromHolds(const std::vector<Hold>& holds) {
  if (holds.empty()) return FailedPrecondition("fresh offsets: no static period found");
  FreshOffsets f;
  for (const auto& h : holds) {
    f.t_s.push_back(h.t_mid_s());
    f.offset.push_back(h.mean_gyro);
  }
  if (holds.size() == 1) {
    f.offset_at_t0 = f.offset[0];
    return f;
  }
  LineFit(f.t_s, f.offset, &f.offset_at_t0, &f.drift_per_s);
  double ss = 0.0;
  for (std::size_t i = 0; i < f.t_s.size(); ++i) {
    const double e = f.offset[i] - f.offset_at_t0 - f.drift_per_s * f.t_s[i];
    ss += e * e;
  }
  f.spread = holds.size() > 2 ? std::sqrt(ss / static_cast<double>(holds.size() - 2)) : 0.0;
  return f;
}

}  // namespace accelpos::calibration
