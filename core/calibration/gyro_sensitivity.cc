#include "core/calibration/gyro_sensitivity.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <Eigen/Dense>

namespace accelpos::calibration {

Status EncoderMovesOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(holds.Validate());
  if (!(min_rotation_rad > 0.0)) return InvalidArgument("min_rotation_rad: must be > 0");
  if (min_moves < 1) return InvalidArgument("min_moves: must be >= 1");
  return Status::Ok();
}

Status SweepRegressionOptions::Validate() const {
  if (!(window_s > 0.0)) return InvalidArgument("window_s: must be > 0");
  if (!(min_window_angle_rad >= 0.0)) return InvalidArgument("min_window_angle_rad: must be >= 0");
  if (min_windows < 3) return InvalidArgument("min_windows: must be >= 3");
  return Status::Ok();
}

nlohmann::json GyroSensitivityResult::Details() const {
  nlohmann::json m = nlohmann::json::array();
  for (const auto& mv : moves) {
    m.push_back({{"t_begin_s", mv.t_begin_s},
                 {"t_end_s", mv.t_end_s},
                 {"encoder_angle_rad", mv.encoder_angle_rad},
                 {"sensitivity_per_rad_s", mv.sensitivity_per_rad_s},
                 {"accepted", mv.accepted},
                 {"reason", mv.reason}});
  }
  nlohmann::json d = {{"spread_percent", spread_percent}, {"warnings", warnings}};
  if (method == "encoder-moves") {
    d["moves"] = m;
  } else {
    d["fifths"] = fifths;
    d["max_fifth_deviation_percent"] = max_fifth_deviation_percent;
    d["offset"] = offset;
    d["windows"] = windows;
    d["residual_rms_rad"] = residual_rms_rad;
  }
  return d;
}

namespace {
Status RequireGyroEncoder(const ChannelSet& channels, const char* job) {
  if (!channels.gyro || !channels.encoder) {
    return FailedPrecondition(fmt::format("{}: needs the gyro and encoder columns", job));
  }
  return Status::Ok();
}
}  // namespace

Result<GyroSensitivityResult> EstimateGyroSensitivityFromMoves(const std::vector<Sample>& samples,
                                                               const ChannelSet& channels,
                                                               const EncoderMovesOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(RequireGyroEncoder(channels, "gyro-sensitivity"));
  ACCELPOS_ASSIGN_OR_RETURN(auto holds, FindHolds(samples, channels, options.holds));
  if (holds.size() < 2) {
    return FailedPrecondition(fmt::format(
        "gyro-sensitivity: {} static period(s) found, a move needs a hold on both sides; for a "
        "recording without holds use the sweep regression",
        holds.size()));
  }
  GyroSensitivityResult r;
  r.method = "encoder-moves";
  std::vector<double> values;
  for (std::size_t j = 0; j + 1 < holds.size(); ++j) {
    const Hold& a = holds[j];
    const Hold& h = holds[j + 1];
    EncoderMove mv;
    mv.first_hold = static_cast<int>(j);
    mv.t_begin_s = a.t_mid_s();
    mv.t_end_s = h.t_mid_s();
    mv.encoder_angle_rad = h.mean_encoder_rad - a.mean_encoder_rad;
    const std::int64_t b = (a.begin_index + a.end_index) / 2, e = (h.begin_index + h.end_index) / 2;
    double sum = 0.0;
    bool saturated = false;
    auto offset_at = [&](double t) {
      return a.mean_gyro +
             (h.mean_gyro - a.mean_gyro) * (t - a.t_mid_s()) / (h.t_mid_s() - a.t_mid_s());
    };
    for (std::int64_t i = b; i < e; ++i) {
      const Sample& s0 = samples[static_cast<std::size_t>(i)];
      const Sample& s1 = samples[static_cast<std::size_t>(i + 1)];
      const double v0 = s0.gyro - offset_at(s0.t_s), v1 = s1.gyro - offset_at(s1.t_s);
      if (options.saturation_raw > 0.0 && std::abs(v1) >= options.saturation_raw) saturated = true;
      sum += 0.5 * (v0 + v1) * (s1.t_s - s0.t_s);
    }
    r.samples += e - b;
    if (std::abs(mv.encoder_angle_rad) < options.min_rotation_rad) {
      mv.reason = fmt::format("encoder step {:.3g} rad below min_rotation_rad {:.3g}",
                              mv.encoder_angle_rad, options.min_rotation_rad);
    } else if (saturated) {
      mv.reason = "saturated gyro";
    } else {
      mv.sensitivity_per_rad_s = sum / mv.encoder_angle_rad;  // Eq. 3-6
      mv.accepted = true;
      values.push_back(mv.sensitivity_per_rad_s);
    }
    if (!mv.accepted) r.warnings.push_back(fmt::format("move {}: {}", j, mv.reason));
    r.moves.push_back(mv);
  }
  if (static_cast<int>(values.size()) < options.min_moves) {
    return FailedPrecondition(fmt::format(
        "gyro-sensitivity: {} usable move(s) (need {}); {}", values.size(), options.min_moves,
        r.warnings.empty() ? std::string("no rotation between the holds") : r.warnings.front()));
  }
  double sum = 0.0;
  for (double v : values) sum += v;
  const double n = static_cast<double>(values.size());
  r.sensitivity_per_rad_s = sum / n;
  double ss = 0.0;
  for (double v : values) ss += (v - r.sensitivity_per_rad_s) * (v - r.sensitivity_per_rad_s);
  const double sd = n > 1 ? std::sqrt(ss / (n - 1)) : 0.0;
  r.spread_percent = 100.0 * sd / std::abs(r.sensitivity_per_rad_s);
  r.sensitivity_sigma = n > 1 ? sd / std::sqrt(n) : 0.0;
  return r;
}

namespace {
struct Window {
  double integral = 0.0, duration = 0.0, d_encoder = 0.0;
  std::int64_t begin = 0;
};

// Least squares Δθ = a ∫V + b T over windows [lo, hi).
bool Fit(const std::vector<Window>& w, std::size_t lo, std::size_t hi, double* s, double* o,
         double* rms) {
  Eigen::Matrix2d ata = Eigen::Matrix2d::Zero();
  Eigen::Vector2d atb = Eigen::Vector2d::Zero();
  for (std::size_t i = lo; i < hi; ++i) {
    const Eigen::Vector2d x(w[i].integral, w[i].duration);
    ata += x * x.transpose();
    atb += x * w[i].d_encoder;
  }
  if (std::abs(ata.determinant()) <= 0.0) return false;
  const Eigen::Vector2d ab = ata.ldlt().solve(atb);
  if (!(std::abs(ab(0)) > 0.0)) return false;
  *s = 1.0 / ab(0);
  *o = -ab(1) / ab(0);
  double ss = 0.0;
  for (std::size_t i = lo; i < hi; ++i) {
    const double e = w[i].d_encoder - ab(0) * w[i].integral - ab(1) * w[i].duration;
    ss += e * e;
  }
  *rms = std::sqrt(ss / static_cast<double>(hi - lo));
  return true;
}
}  // namespace

Result<GyroSensitivityResult> EstimateGyroSensitivityFromSweeps(
    const std::vector<Sample>& samples, const ChannelSet& channels,
    const SweepRegressionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(RequireGyroEncoder(channels, "gyro-sensitivity (sweeps)"));
  ACCELPOS_ASSIGN_OR_RETURN(const double rate_hz, SampleRateHz(samples));
  const auto w_n = std::max<std::int64_t>(2, std::llround(options.window_s * rate_hz));
  GyroSensitivityResult r;
  r.method = "encoder-sweep-regression";
  std::vector<Window> windows;
  const auto n = static_cast<std::int64_t>(samples.size());
  const double shift = samples.front().gyro;  // Σ(V − shift): exact for volt-level offsets
  int dropped_small = 0, dropped_saturated = 0;
  for (std::int64_t b = 0; b + w_n < n; b += w_n) {
    Window w;
    w.begin = b;
    bool saturated = false;
    for (std::int64_t i = b; i < b + w_n; ++i) {
      const Sample& s0 = samples[static_cast<std::size_t>(i)];
      const Sample& s1 = samples[static_cast<std::size_t>(i + 1)];
      const double dt = s1.t_s - s0.t_s;
      w.integral += 0.5 * (s0.gyro + s1.gyro - 2.0 * shift) * dt;
      w.duration += dt;
      if (options.saturation_raw > 0.0 && std::abs(s1.gyro - shift) >= options.saturation_raw) {
        saturated = true;
      }
    }
    w.d_encoder = samples[static_cast<std::size_t>(b + w_n)].encoder_rad -
                  samples[static_cast<std::size_t>(b)].encoder_rad;
    if (saturated) {
      ++dropped_saturated;
    } else if (std::abs(w.d_encoder) < options.min_window_angle_rad) {
      ++dropped_small;
    } else {
      windows.push_back(w);
    }
  }
  r.windows = static_cast<int>(windows.size());
  if (r.windows < options.min_windows) {
    return FailedPrecondition(fmt::format(
        "gyro-sensitivity (sweeps): {} usable windows of {} s (need {}; {} below the minimum "
        "angle, {} saturated): recording too short or rotation too small",
        r.windows, options.window_s, options.min_windows, dropped_small, dropped_saturated));
  }
  double rms = 0.0;
  if (!Fit(windows, 0, windows.size(), &r.sensitivity_per_rad_s, &r.offset, &rms)) {
    return FailedPrecondition("gyro-sensitivity (sweeps): the rotation is too small to fit S");
  }
  r.offset += shift;
  r.residual_rms_rad = rms;
  r.samples = static_cast<std::int64_t>(windows.size()) * w_n;
  // Standard error of a from the residuals; S = 1/a so σ_S/S = σ_a/a.
  double sxx = 0.0;
  for (const auto& w : windows) sxx += w.integral * w.integral;
  const double rel = rms / std::sqrt(std::max(sxx, 1e-300)) * std::abs(r.sensitivity_per_rad_s);
  r.sensitivity_sigma = rel * std::abs(r.sensitivity_per_rad_s);
  if (windows.size() >= 5 * static_cast<std::size_t>(options.min_windows) / 2) {
    double sum = 0.0;
    for (int f = 0; f < 5; ++f) {
      const std::size_t lo = windows.size() * f / 5, hi = windows.size() * (f + 1) / 5;
      double s = 0.0, o = 0.0, e = 0.0;
      if (Fit(windows, lo, hi, &s, &o, &e)) r.fifths.push_back(s);
    }
    for (double s : r.fifths) sum += s;
    const double mean = sum / static_cast<double>(r.fifths.size());
    double ss = 0.0;
    for (double s : r.fifths) {
      ss += (s - mean) * (s - mean);
      r.max_fifth_deviation_percent =
          std::max(r.max_fifth_deviation_percent, 100.0 * std::abs(s - r.sensitivity_per_rad_s) /
                                                      std::abs(r.sensitivity_per_rad_s));
    }
    r.spread_percent =
        r.fifths.size() > 1
            ? 100.0 * std::sqrt(ss / static_cast<double>(r.fifths.size() - 1)) / std::abs(mean)
            : 0.0;
  } else {
    r.warnings.push_back("too few windows to compare fifths of the recording");
  }
  if (dropped_saturated > 0) {
    r.warnings.push_back(fmt::format("{} windows dropped: saturated gyro", dropped_saturated));
  }
  return r;
}

}  // namespace accelpos::calibration
