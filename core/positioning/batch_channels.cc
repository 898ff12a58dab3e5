#include "core/positioning/batch_channels.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include <fmt/format.h>

#include "core/io/recording_csv.h"
#include "core/signal/savitzky_golay.h"

namespace accelpos::positioning {
namespace {

// 5-point central difference with edge fall-backs (3-point, then one-sided copy).
Eigen::VectorXd Differentiate(const Eigen::VectorXd& x, double dt) {
  const Eigen::Index n = x.size();
  Eigen::VectorXd d(n);
  for (Eigen::Index i = 2; i + 2 < n; ++i) {
    d[i] = (x[i - 2] - 8.0 * x[i - 1] + 8.0 * x[i + 1] - x[i + 2]) / (12.0 * dt);
  }
  if (n >= 5) {
    d[1] = (x[2] - x[0]) / (2.0 * dt);
    d[n - 2] = (x[n - 1] - x[n - 3]) / (2.0 * dt);
    d[0] = d[1];
    d[n - 1] = d[n - 2];
  } else {
    d.setZero();
  }
  return d;
}

double Variance(const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (x.size() < 2) return 0.0;
  return (x.array() - x.mean()).square().sum() / static_cast<double>(x.size() - 1);
}

}  // namespace

Status BatchChannelOptions::Validate() const {
  if (!(sg_window_s > 0.0)) return InvalidArgument("sg_window_s must be positive");
  if (sg_order < 2) return InvalidArgument("sg_order must be at least 2");
  if (!(initial_static_s > 0.0)) return InvalidArgument("initial_static_s must be positive");
  return Status::Ok();
}

Result<BatchChannels> PrepareBatchChannels(const Recording& recording,
                                           const SensorConverter& converter,
                                           const ChannelSet& accels,
                                           const BatchChannelOptions& options,
                                           std::string_view job) {
  Status valid = options.Validate();
  if (!valid.ok()) return valid.WithContext(std::string(job) + ": ");
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  const auto& samples = recording.samples;

  BatchChannels out;
  out.dt_s = time_base.median_dt_s;
  out.gravity_mps2 = converter.gravity_mps2();
  int window = static_cast<int>(std::lround(options.sg_window_s / out.dt_s)) | 1;  // odd
  if (window <= options.sg_order + 1) window = options.sg_order + 2 + (options.sg_order % 2 == 0);
  out.window_samples = window;
  signal::SavitzkyGolayOptions sg;
  sg.window_length = window;
  sg.polynomial_order = options.sg_order;
  sg.delta_s = out.dt_s;
  auto smooth = [&](const Eigen::VectorXd& x) -> Result<Eigen::VectorXd> {
    ACCELPOS_ASSIGN_OR_RETURN(auto r, signal::SavitzkyGolayFilter(x, sg, 0));
    return std::move(r.output);
  };

  std::vector<std::size_t> bounds{0};
  for (const Gap& gap : time_base.gaps) bounds.push_back(gap.index);
  bounds.push_back(samples.size());
  for (std::size_t s = 0; s + 1 < bounds.size(); ++s) {
    const std::size_t begin = bounds[s], end = bounds[s + 1];
    const Eigen::Index n = static_cast<Eigen::Index>(end - begin);
    if (n < 3 * window) {
      ++out.stretches_skipped;
      out.samples_skipped += end - begin;
      continue;
    }
    BatchStretch st;
    st.begin = begin;
    st.end = end;
    st.t_s.resize(n);
    Eigen::VectorXd omega_raw(n);
    std::array<Eigen::VectorXd, kMaxAccelerometers> fx, fy;
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!accels.accel[k]) continue;
      fx[k].resize(n);
      fy[k].resize(n);
    }
    for (Eigen::Index i = 0; i < n; ++i) {
      const Sample& smp = samples[begin + i];
      st.t_s[i] = smp.t_s;
      omega_raw[i] = converter.OmegaRadPerS(smp.gyro, smp.t_s);
      for (int k = 0; k < kMaxAccelerometers; ++k) {
        if (!accels.accel[k]) continue;
        const Vec2 f = converter.SpecificForceInSensor(k, smp.accel[k]);
        fx[k][i] = f.x();
        fy[k][i] = f.y();
      }
    }
    const bool first = out.stretches.empty();
    if (first) {
      // The gyro's white-noise variance over the initial static span (every scenario and the
      // seed's procedure start still).
      Eigen::Index static_end = 0;
      while (static_end < n && st.t_s[static_end] - st.t_s[0] < options.initial_static_s) {
        ++static_end;
      }
      if (static_end - window / 2 >= 10) {
        out.omega_noise_variance = Variance(omega_raw.head(static_end));
        out.noise_measured = true;
      }
    }
    ACCELPOS_ASSIGN_OR_RETURN(st.omega_rad_s, smooth(omega_raw));
    const Eigen::VectorXd omega_sq_raw = omega_raw.array().square() - out.omega_noise_variance;
    ACCELPOS_ASSIGN_OR_RETURN(st.omega_sq, smooth(omega_sq_raw));
    st.alpha_rad_s2 = Differentiate(st.omega_rad_s, out.dt_s);
    if (first && out.noise_measured) {
      // alpha's noise in the static span, away from the smoother's edge fit (window/2).
      Eigen::Index static_end = 0;
      while (static_end < n && st.t_s[static_end] - st.t_s[0] < options.initial_static_s) {
        ++static_end;
      }
      const Eigen::Index b = window / 2;
      out.alpha_noise_variance = Variance(st.alpha_rad_s2.segment(b, static_end - b));
    }
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!accels.accel[k]) continue;
      if (options.smooth_accelerometers) {
        ACCELPOS_ASSIGN_OR_RETURN(st.fx_sensor[k], smooth(fx[k]));
        ACCELPOS_ASSIGN_OR_RETURN(st.fy_sensor[k], smooth(fy[k]));
      } else {
        st.fx_sensor[k] = std::move(fx[k]);
        st.fy_sensor[k] = std::move(fy[k]);
      }
    }
    out.stretches.push_back(std::move(st));
  }
  if (out.stretches.empty()) {
    return FailedPrecondition(fmt::format(
        "{}: recording too short (no gap-free stretch of at least {} samples = 3 smoother "
        "windows)",
        job, 3 * window));
  }
  return out;
}

double IntegratedAutocorrelationTime(const std::vector<double>& e, int max_lag) {
  const std::size_t n = e.size();
  double c0 = 0.0;
  for (double v : e) c0 += v * v;
  if (!(c0 > 0.0)) return 1.0;
  double tau = 1.0;
  for (int k = 1; k <= max_lag && static_cast<std::size_t>(k) < n; ++k) {
    double ck = 0.0;
    for (std::size_t i = k; i < n; ++i) ck += e[i] * e[i - k];
    const double rho = ck / c0;
    if (rho <= 0.0) break;
    tau += 2.0 * rho;
  }
  return tau;
}

}  // namespace accelpos::positioning
