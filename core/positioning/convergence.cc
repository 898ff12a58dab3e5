#include "core/positioning/convergence.h"

#include <algorithm>
#include <cmath>

namespace accelpos::positioning {

const char* ConvergenceStateName(ConvergenceState s) {
  switch (s) {
    case ConvergenceState::kWaitingForStatic:
      return "waiting_for_static";
    case ConvergenceState::kAligning:
      return "aligning";
    case ConvergenceState::kInsufficientExcitation:
      return "insufficient_excitation";
    case ConvergenceState::kConverging:
      return "converging";
    case ConvergenceState::kConverged:
      return "converged";
    case ConvergenceState::kDiverged:
      return "diverged";
  }
  return "unknown";
}

double ChiSquareUpperQuantile(double k, double p) {
  // Standard normal upper quantile by Acklam-free bisection on erfc (p is a design constant).
  double lo = 0.0, hi = 40.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (0.5 * std::erfc(mid / std::sqrt(2.0)) > p) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  const double z = 0.5 * (lo + hi);
  const double a = 2.0 / (9.0 * k);
  const double c = 1.0 - a + z * std::sqrt(a);
  return k * c * c * c;
}

Status ConvergenceOptions::Validate() const {
  if (!(stability_window_s > 0.0)) return InvalidArgument("convergence: stability_window_s > 0");
  if (!(relative_sigma > 0.0) || !(absolute_sigma_m >= 0.0)) {
    return InvalidArgument("convergence: relative_sigma > 0 and absolute_sigma_m >= 0");
  }
  if (!(min_excitation >= 0.0)) return InvalidArgument("convergence: min_excitation >= 0");
  if (!(dynamic_omega_rad_s >= 0.0)) return InvalidArgument("convergence: dynamic_omega_rad_s");
  if (nis_window < 10) return InvalidArgument("convergence: nis_window must be >= 10");
  if (!(nis_correlation_samples >= 1.0)) {
    return InvalidArgument("convergence: nis_correlation_samples must be >= 1");
  }
  if (!(nis_false_alarm > 0.0 && nis_false_alarm < 0.5)) {
    return InvalidArgument("convergence: nis_false_alarm must be in (0, 0.5)");
  }
  if (!(nis_model_factor >= 1.0)) return InvalidArgument("convergence: nis_model_factor >= 1");
  if (nis_holdoff_samples < 0) return InvalidArgument("convergence: nis_holdoff_samples >= 0");
  if (history_capacity < 16) return InvalidArgument("convergence: history_capacity >= 16");
  return Status::Ok();
}

Result<ConvergenceMonitor> ConvergenceMonitor::Create(const ConvergenceOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ConvergenceMonitor m;
  m.options_ = options;
  m.history_.resize(options.history_capacity);
  m.nis_.resize(options.nis_window);
  const double draws = options.nis_window / options.nis_correlation_samples;
  // Mean of `draws` χ²(5) values, upper quantile, scaled back to a per-sample mean.
  m.nis_threshold_ = options.nis_model_factor *
                     ChiSquareUpperQuantile(5.0 * draws, options.nis_false_alarm) / draws;
  return m;
}

bool ConvergenceMonitor::PushSample(const EngineSample& s, double dt_s, double nis) {
  const bool dynamic =
      !s.is_static && (std::abs(s.omega_rad_s) >= options_.dynamic_omega_rad_s ||
                       std::abs(s.alpha_rad_s2) * 1.0 >= options_.dynamic_omega_rad_s);
  if (dynamic) {
    const double w2 = s.omega_rad_s * s.omega_rad_s;
    excitation_ += (w2 * w2 + s.alpha_rad_s2 * s.alpha_rad_s2) * dt_s;  // §12
    motion_time_s_ += dt_s;
  }
  if (!(nis >= 0.0)) return false;
  if (holdoff_ > 0) {
    --holdoff_;
    return false;
  }
  const int w = options_.nis_window;
  if (nis_count_ == w) nis_sum_ -= nis_[nis_write_];
  nis_[nis_write_] = nis;
  nis_sum_ += nis;
  nis_write_ = (nis_write_ + 1) % w;
  nis_count_ = std::min(nis_count_ + 1, w);
  if (nis_count_ < w) return false;
  last_nis_mean_ = nis_sum_ / w;
  // Only once the engine has settled: a filter that is still converging has large
  // innovations by construction.
  if (state_ != ConvergenceState::kConverged) return false;
  if (last_nis_mean_ <= nis_threshold_) return false;
  ++slips_;
  diverged_pending_ = true;
  holdoff_ = options_.nis_holdoff_samples;
  nis_count_ = nis_write_ = 0;
  nis_sum_ = 0.0;
  history_count_ = history_write_ = 0;
  state_ = ConvergenceState::kDiverged;
  converged_since_s_ = -1.0;
  return true;
}

ConvergenceState ConvergenceMonitor::Update(double t_s, const EngineEstimate& e) {
  if (diverged_pending_) {
    // Report the detection at this estimate; the next estimate re-evaluates.
    diverged_pending_ = false;
    state_ = ConvergenceState::kDiverged;
    converged_since_s_ = -1.0;
    return state_;
  }
  if (!e.valid || excitation_ < options_.min_excitation) {
    state_ = ConvergenceState::kInsufficientExcitation;
    converged_since_s_ = -1.0;
    return state_;
  }
  const DistanceTriple d = DistancesOf(e);
  const double values[3] = {d.a1_a2, d.joint_a1, d.joint_a2};
  const double sigmas[3] = {d.sigma_a1_a2, d.sigma_joint_a1, d.sigma_joint_a2};
  HistoryEntry& h = history_[history_write_];
  h.motion_time_s = motion_time_s_;
  std::copy(values, values + 3, h.d);
  history_write_ = (history_write_ + 1) % options_.history_capacity;
  history_count_ = std::min(history_count_ + 1, options_.history_capacity);

  bool ok = true;
  double bound[3];
  for (int k = 0; k < 3; ++k) {
    bound[k] = std::max(options_.relative_sigma * values[k], options_.absolute_sigma_m);
    ok = ok && std::isfinite(sigmas[k]) && sigmas[k] <= bound[k];
  }
  // Stability over the last window of motion time: needs that much motion in the history.
  double lo[3], hi[3];
  std::copy(values, values + 3, lo);
  std::copy(values, values + 3, hi);
  bool window_covered = false;
  const int cap = options_.history_capacity;
  for (int i = 1; i < history_count_; ++i) {
    const HistoryEntry& old = history_[(history_write_ - 1 - i + 2 * cap) % cap];
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], old.d[k]);
      hi[k] = std::max(hi[k], old.d[k]);
    }
    if (motion_time_s_ - old.motion_time_s >= options_.stability_window_s) {
      window_covered = true;
      break;
    }
  }
  for (int k = 0; k < 3; ++k) ok = ok && (hi[k] - lo[k]) < bound[k];
  ok = ok && window_covered;
  if (ok) {
    if (state_ != ConvergenceState::kConverged) converged_since_s_ = t_s;
    state_ = ConvergenceState::kConverged;
  } else {
    state_ = ConvergenceState::kConverging;
    converged_since_s_ = -1.0;
  }
  return state_;
}

void ConvergenceMonitor::Save(ArchiveWriter* w) const {
  w->Tag(0x434f4e01);  // "CON" v1
  w->I64(static_cast<std::int64_t>(state_));
  w->F64(excitation_);
  w->F64(motion_time_s_);
  // Only the entries a later Update() can reach, oldest first: its backward scan stops at
  // the first entry a stability window of motion older than the newest, and motion time only
  // grows, so entries before that one are never read again (bounded checkpoint: ~10 s of
  // estimates instead of the whole ring).
  const int cap = static_cast<int>(history_.size());
  int keep = history_count_;
  if (history_count_ > 0) {
    const double newest = history_[(history_write_ - 1 + cap) % cap].motion_time_s;
    for (int i = 1; i < history_count_; ++i) {
      const HistoryEntry& old = history_[(history_write_ - 1 - i + 2 * cap) % cap];
      if (newest - old.motion_time_s >= options_.stability_window_s) {
        keep = i + 1;
        break;
      }
    }
  }
  w->I64(keep);
  for (int i = 0; i < keep; ++i) {
    const HistoryEntry& h = history_[(history_write_ - keep + i + cap) % cap];
    w->F64(h.motion_time_s);
    w->Doubles(h.d, 3);
  }
  // The NIS values in use, oldest first (engines without innovations leave the ring empty).
  const int nis_cap = static_cast<int>(nis_.size());
  w->I64(nis_count_);
  for (int i = 0; i < nis_count_; ++i)
    w->F64(nis_[(nis_write_ - nis_count_ + i + nis_cap) % nis_cap]);
  w->F64(nis_sum_);
  w->F64(nis_threshold_);
  w->F64(last_nis_mean_);
  w->I64(holdoff_);
  w->I64(slips_);
  w->Bool(diverged_pending_);
  w->F64(converged_since_s_);
}

Status ConvergenceMonitor::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x434f4e01, "convergence"));
  std::int64_t state = 0, hc = 0, nc = 0, holdoff = 0, slips = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&state, "convergence state"));
  if (state < 0 || state > static_cast<std::int64_t>(ConvergenceState::kDiverged)) {
    return DataLoss("checkpoint: bad convergence state");
  }
  state_ = static_cast<ConvergenceState>(state);
  ACCELPOS_RETURN_IF_ERROR(r->F64(&excitation_, "convergence excitation"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&motion_time_s_, "convergence motion time"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&hc, "convergence history count"));
  const int cap = static_cast<int>(history_.size());
  if (hc < 0 || hc > cap) return DataLoss("checkpoint: convergence history too long");
  history_count_ = static_cast<int>(hc);
  history_write_ = history_count_ % cap;
  for (int i = 0; i < history_count_; ++i) {
    HistoryEntry& h = history_[i];
    ACCELPOS_RETURN_IF_ERROR(r->F64(&h.motion_time_s, "convergence history"));
    ACCELPOS_RETURN_IF_ERROR(r->Doubles(h.d, 3, "convergence history"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->I64(&nc, "convergence nis count"));
  const int nis_cap = static_cast<int>(nis_.size());
  if (nc < 0 || nc > nis_cap) return DataLoss("checkpoint: convergence NIS ring too long");
  nis_count_ = static_cast<int>(nc);
  nis_write_ = nis_count_ % nis_cap;
  for (int i = 0; i < nis_count_; ++i) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_[i], "convergence nis"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_sum_, "convergence nis sum"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_threshold_, "convergence nis threshold"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_nis_mean_, "convergence nis mean"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&holdoff, "convergence holdoff"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&slips, "convergence slips"));
  holdoff_ = static_cast<int>(holdoff);
  slips_ = static_cast<int>(slips);
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&diverged_pending_, "convergence pending"));
  return r->F64(&converged_since_s_, "convergence since");
}

}  // namespace accelpos::positioning
