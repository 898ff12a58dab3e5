#include "core/sim/motion.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <numbers>

namespace accelpos::sim {

namespace {

// Safety factor on the grid-measured peak rate: the grid (step <= 1/400 of the shortest
// period) underestimates a smooth maximum by < 1e-4 relative, so 0.998 keeps the true peak
// strictly under the requested one.
constexpr double kPeakSafety = 0.998;

}  // namespace

const char* SegmentKindName(SegmentKind kind) {
  switch (kind) {
    case SegmentKind::kHold:
      return "hold";
    case SegmentKind::kMinJerk:
      return "move";
    case SegmentKind::kOscillation:
      return "oscillation";
  }
  return "hold";
}

QuinticShape Quintic(double x) {
  const double x2 = x * x, x3 = x2 * x;
  return {x3 * (10.0 - 15.0 * x + 6.0 * x2), 30.0 * x2 * (1.0 - 2.0 * x + x2),
          60.0 * x * (1.0 - 3.0 * x + 2.0 * x2)};
}

MotionState MotionSegment::Evaluate(double t_s) const {
  const double tau = std::clamp(t_s - t0_s, 0.0, duration_s);
  switch (kind) {
    case SegmentKind::kHold:
      return {psi0_rad, 0.0, 0.0};
    case SegmentKind::kMinJerk: {
      const double inv_t = 1.0 / duration_s;
      const QuinticShape q = Quintic(tau * inv_t);
      return {psi0_rad + delta_rad * q.s, delta_rad * q.ds * inv_t,
              delta_rad * q.d2s * inv_t * inv_t};
    }
    case SegmentKind::kOscillation: {
      // psi = base + w(tau) S(tau): product rule for the two derivatives.
      double s = 0.0, ds = 0.0, d2s = 0.0;
      for (int i = 0; i < sinusoid_count; ++i) {
        const Sinusoid& c = sinusoids[i];
        const double arg = c.angular_frequency_rad_s * tau + c.phase_rad;
        const double sn = std::sin(arg), cs = std::cos(arg);
        const double aw = c.amplitude_rad * c.angular_frequency_rad_s;
        s += c.amplitude_rad * sn;
        ds += aw * cs;
        d2s -= aw * c.angular_frequency_rad_s * sn;
      }
      double w = 1.0, dw = 0.0, d2w = 0.0;
      if (tau < taper_s) {
        const QuinticShape q = Quintic(tau / taper_s);
        w = q.s;
        dw = q.ds / taper_s;
        d2w = q.d2s / (taper_s * taper_s);
      } else if (tau > duration_s - taper_s) {
        const QuinticShape q = Quintic((duration_s - tau) / taper_s);
        w = q.s;
        dw = -q.ds / taper_s;
        d2w = q.d2s / (taper_s * taper_s);
      }
      return {psi0_rad + w * s, dw * s + w * ds, d2w * s + 2.0 * dw * ds + w * d2s};
    }
  }
  return {psi0_rad, 0.0, 0.0};
}

void MotionProfile::AddHold(double duration_s) {
  assert(duration_s > 0.0);
  MotionSegment seg;
  seg.kind = SegmentKind::kHold;
  seg.t0_s = this->duration_s();
  seg.duration_s = duration_s;
  seg.psi0_rad = psi_end_rad_;
  segments_.push_back(seg);
}

void MotionProfile::AddMinJerkMove(double delta_rad, double duration_s) {
  assert(duration_s > 0.0);
  MotionSegment seg;
  seg.kind = SegmentKind::kMinJerk;
  seg.t0_s = this->duration_s();
  seg.duration_s = duration_s;
  seg.psi0_rad = psi_end_rad_;
  seg.delta_rad = delta_rad;
  segments_.push_back(seg);
  psi_end_rad_ += delta_rad;
}

void MotionProfile::AddMinJerkMoveAtPeakRate(double delta_rad, double peak_rate_rad_s) {
  assert(peak_rate_rad_s > 0.0);
  AddMinJerkMove(delta_rad, 1.875 * std::abs(delta_rad) / peak_rate_rad_s);
}

double MotionProfile::AddOscillation(const std::vector<Sinusoid>& sinusoids, double duration_s,
                                     double taper_s, double peak_rate_rad_s,
                                     double max_excursion_rad) {
  assert(!sinusoids.empty() && static_cast<int>(sinusoids.size()) <= kMaxSinusoids);
  assert(duration_s > 0.0 && taper_s > 0.0 && 2.0 * taper_s <= duration_s);
  MotionSegment seg;
  seg.kind = SegmentKind::kOscillation;
  seg.t0_s = 0.0;  // measured locally first, placed below
  seg.duration_s = duration_s;
  seg.psi0_rad = 0.0;
  seg.taper_s = taper_s;
  seg.sinusoid_count = static_cast<int>(sinusoids.size());
  double w_max = 0.0;
  for (int i = 0; i < seg.sinusoid_count; ++i) {
    seg.sinusoids[i] = sinusoids[i];
    w_max = std::max(w_max, std::abs(sinusoids[i].angular_frequency_rad_s));
  }
  const double period_min = 2.0 * std::numbers::pi / std::max(w_max, 1e-6);
  const double step = std::min({0.002, period_min / 400.0, taper_s / 200.0});
  const int n = static_cast<int>(std::ceil(duration_s / step));
  double rate_max = 0.0, psi_max = 0.0;
  for (int i = 0; i <= n; ++i) {
    const MotionState st = seg.Evaluate(duration_s * i / n);
    rate_max = std::max(rate_max, std::abs(st.omega_rad_s));
    psi_max = std::max(psi_max, std::abs(st.psi_rad));
  }
  double scale = rate_max > 0.0 ? kPeakSafety * peak_rate_rad_s / rate_max : 0.0;
  if (psi_max * scale > max_excursion_rad && psi_max > 0.0) scale = max_excursion_rad / psi_max;
  for (int i = 0; i < seg.sinusoid_count; ++i) seg.sinusoids[i].amplitude_rad *= scale;
  seg.t0_s = this->duration_s();
  seg.psi0_rad = psi_end_rad_;
  segments_.push_back(seg);
  return scale;
}

MotionState MotionProfile::Evaluate(double t_s, std::size_t* cursor) const {
  if (segments_.empty()) return {psi_end_rad_, 0.0, 0.0};
  std::size_t i = cursor != nullptr ? *cursor : 0;
  if (i >= segments_.size() || segments_[i].t0_s > t_s) {
    // Random access (or time went back): binary search for the last segment starting <= t.
    auto it = std::upper_bound(segments_.begin(), segments_.end(), t_s,
                               [](double t, const MotionSegment& s) { return t < s.t0_s; });
    i = it == segments_.begin() ? 0 : static_cast<std::size_t>(it - segments_.begin()) - 1;
  }
  while (i + 1 < segments_.size() && segments_[i].t1_s() <= t_s) ++i;
  if (cursor != nullptr) *cursor = i;
  if (t_s >= segments_.back().t1_s()) return {psi_end_rad_, 0.0, 0.0};
  return segments_[i].Evaluate(t_s);
}

double MotionProfile::StaticTime() const {
  double t = 0.0;
  for (const auto& s : segments_) {
    if (s.kind == SegmentKind::kHold) t += s.duration_s;
  }
  return t;
}

double MotionProfile::PeakRateOnGrid(double step_s) const {
  double peak = 0.0;
  std::size_t cursor = 0;
  const double total = duration_s();
  const auto n = static_cast<long long>(std::ceil(total / step_s));
  for (long long i = 0; i <= n; ++i) {
    peak = std::max(peak, std::abs(Evaluate(static_cast<double>(i) * step_s, &cursor).omega_rad_s));
  }
  return peak;
}

nlohmann::json MotionProfile::SegmentsJson() const {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& s : segments_) {
    out.push_back({{"kind", SegmentKindName(s.kind)},
                   {"t0_s", s.t0_s},
                   {"t1_s", s.t1_s()},
                   {"psi0_rad", s.psi0_rad},
                   {"psi1_rad", s.psi1_rad()}});
  }
  return out;
}

std::vector<Sinusoid> DrawSinusoids(SimRng& rng, int count, double f_lo_hz, double f_hi_hz) {
  std::vector<Sinusoid> out(static_cast<std::size_t>(count));
  for (auto& c : out) {
    const double f = rng.Uniform(f_lo_hz, f_hi_hz);
    c.angular_frequency_rad_s = 2.0 * std::numbers::pi * f;
    c.amplitude_rad = rng.Uniform(0.3, 1.0) / c.angular_frequency_rad_s;
    c.phase_rad = rng.Uniform(0.0, 2.0 * std::numbers::pi);
  }
  return out;
}

}  // namespace accelpos::sim
