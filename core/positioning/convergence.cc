#include "core/positioning/convergence.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>

#include "core/noise/chi2.h"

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

double ChiSquareUpperQuantile(double k, double p) { return noise::Chi2Quantile(1.0 - p, k); }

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
  if (nis_persist_samples < 0) return InvalidArgument("convergence: nis_persist_samples >= 0");
  if (!(history_bucket_s > 0.0) || !(history_bucket_s <= stability_window_s)) {
    return InvalidArgument("convergence: history_bucket_s must be in (0, stability_window_s]");
  }
  if (jump_block_samples < 1) return InvalidArgument("convergence: jump_block_samples >= 1");
  if (!(jump_noise_factor >= 1.0)) return InvalidArgument("convergence: jump_noise_factor >= 1");
  if (jump_persist_blocks < 1) return InvalidArgument("convergence: jump_persist_blocks >= 1");
  if (jump_scale_tests < 1 || jump_scale_min_tests < 0) {
    return InvalidArgument("convergence: jump_scale_tests >= 1, jump_scale_min_tests >= 0");
  }
  return Status::Ok();
}

Result<ConvergenceMonitor> ConvergenceMonitor::Create(const ConvergenceOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ConvergenceMonitor m;
  m.options_ = options;
  // Entries start ≥ one bucket apart, so cap − 1 of them span more than the window.
  m.history_.resize(
      static_cast<std::size_t>(std::ceil(options.stability_window_s / options.history_bucket_s)) +
      2);
  // The NIS ring (nis_window doubles, 16 kB by default) is allocated at the first innovation:
  // the analytic and rls engines have none.
  const double draws = options.nis_window / options.nis_correlation_samples;
  // Mean of `draws` χ²(5) values, upper quantile, scaled back to a per-sample mean.
  m.nis_threshold_ = options.nis_model_factor *
                     ChiSquareUpperQuantile(5.0 * draws, options.nis_false_alarm) / draws;
  // The window in whole blocks (at least one).
  const int blocks = std::max(1, options.nis_window / options.jump_block_samples);
  m.ring_score_.assign(blocks, Vec2::Zero());
  m.ring_information_.assign(blocks, Mat2::Zero());
  m.jump_delay_.assign(blocks, 0.0);
  // χ²(2) is the exponential distribution with mean 2: its upper p quantile is −2 ln p.
  m.jump_threshold_ = options.jump_noise_factor * -2.0 * std::log(options.nis_false_alarm);
  return m;
}

void ConvergenceMonitor::RestartInnovations() {
  holdoff_ = options_.nis_holdoff_samples;
  ClearInnovationWindows();
}

void ConvergenceMonitor::ClearInnovationWindows() {
  nis_count_ = nis_write_ = nis_over_ = 0;
  nis_sum_ = 0.0;
  block_score_.setZero();
  block_information_.setZero();
  block_n_ = ring_write_ = ring_count_ = jump_run_ = 0;
}

bool ConvergenceMonitor::Fire() {
  ++slips_;
  diverged_pending_ = true;
  holdoff_ = options_.nis_holdoff_samples;
  ClearInnovationWindows();
  history_count_ = history_write_ = 0;
  state_ = ConvergenceState::kDiverged;
  converged_since_s_ = -1.0;
  return true;
}

bool ConvergenceMonitor::PushSample(const EngineSample& s, double dt_s, double nis,
                                    const Vec2* score_l, const Mat2* information_l) {
  const bool have_score = options_.jump_test && score_l && information_l && nis >= 0.0 &&
                          holdoff_ == 0;  // holdoff_ is counted down by PushSample below
  if (PushSample(s, dt_s, nis)) return true;
  if (!have_score) return false;
  block_score_ += *score_l;
  block_information_ += *information_l;
  if (++block_n_ < options_.jump_block_samples) return false;
  const int blocks = static_cast<int>(ring_score_.size());
  ring_score_[ring_write_] = block_score_;
  ring_information_[ring_write_] = block_information_;
  ring_write_ = (ring_write_ + 1) % blocks;
  ring_count_ = std::min(ring_count_ + 1, blocks);
  block_score_.setZero();
  block_information_.setZero();
  block_n_ = 0;
  if (ring_count_ < blocks) return false;
  Vec2 b = Vec2::Zero();
  Mat2 f = Mat2::Zero();
  for (int i = 0; i < blocks; ++i) {
    b += ring_score_[i];
    f += ring_information_[i];
  }
  // F is singular without motion (H_dl ∝ omega², alpha): no information, no test.
  const Eigen::LDLT<Mat2> ldlt(f);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0)) {
    jump_run_ = 0;
    return false;
  }
  const Vec2 jump = ldlt.solve(b);
  const double raw_t = b.dot(jump);
  last_jump_statistic_ = raw_t / std::max(1.0, jump_scale_);
  last_jump_m_ = jump.norm();
  // The scale learns from windows that ended a whole window ago: a slip's own windows reach it
  // only after the test has had the persistence run to fire.
  if (jump_delay_count_ == blocks) {
    jump_scale_count_ = std::min(jump_scale_count_ + 1, options_.jump_scale_tests);
    jump_scale_ += (0.5 * jump_delay_[jump_delay_write_] - jump_scale_) / jump_scale_count_;
  }
  jump_delay_[jump_delay_write_] = raw_t;
  jump_delay_write_ = (jump_delay_write_ + 1) % blocks;
  jump_delay_count_ = std::min(jump_delay_count_ + 1, blocks);
  if (!sigmas_within_bound_ || jump_scale_count_ < options_.jump_scale_min_tests ||
      !(last_jump_statistic_ > jump_threshold_)) {
    jump_run_ = 0;
    return false;
  }
  if (++jump_run_ < options_.jump_persist_blocks) return false;
  return Fire();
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
  // Only moving samples test the model: at rest omega = alpha = 0 leave l and r out of every
  // measurement, so a hold's innovations (the calibration's gravity residue there) say nothing
  // of a slip, and a detection in a hold re-opened the distances where no motion followed to
  // re-converge them (short_arm seed 10, seed EKF: a false alarm in the recording's last hold,
  // 0.3 % → 400 %).
  if (!dynamic) return false;
  if (holdoff_ > 0) {
    --holdoff_;
    return false;
  }
  const int w = options_.nis_window;
  if (nis_.empty()) nis_.resize(static_cast<size_t>(w));  // once, at the first innovation
  if (nis_count_ == w) nis_sum_ -= nis_[nis_write_];
  nis_[nis_write_] = nis;
  nis_sum_ += nis;
  nis_write_ = (nis_write_ + 1) % w;
  nis_count_ = std::min(nis_count_ + 1, w);
  if (nis_count_ < w) return false;
  last_nis_mean_ = nis_sum_ / w;
  // Only once the engine has settled: a filter that is still converging has large
  // innovations by construction.
  if (state_ != ConvergenceState::kConverged || last_nis_mean_ <= nis_threshold_) {
    nis_over_ = 0;
    return false;
  }
  if (++nis_over_ <= options_.nis_persist_samples) return false;
  return Fire();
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
    sigmas_within_bound_ = false;
    return state_;
  }
  const DistanceTriple d = DistancesOf(e);
  const double values[3] = {d.a1_a2, d.joint_a1, d.joint_a2};
  const double sigmas[3] = {d.sigma_a1_a2, d.sigma_joint_a1, d.sigma_joint_a2};
  const int cap = static_cast<int>(history_.size());
  if (history_count_ > 0 &&
      motion_time_s_ - history_[(history_write_ - 1 + cap) % cap].motion_time_s <
          options_.history_bucket_s) {
    HistoryEntry& h = history_[(history_write_ - 1 + cap) % cap];
    for (int k = 0; k < 3; ++k) {
      h.lo[k] = std::min(h.lo[k], values[k]);
      h.hi[k] = std::max(h.hi[k], values[k]);
    }
  } else {
    HistoryEntry& h = history_[history_write_];
    h.motion_time_s = motion_time_s_;
    std::copy(values, values + 3, h.lo);
    std::copy(values, values + 3, h.hi);
    history_write_ = (history_write_ + 1) % cap;
    history_count_ = std::min(history_count_ + 1, cap);
  }

  bool ok = true;
  double bound[3];
  for (int k = 0; k < 3; ++k) {
    bound[k] = std::max(options_.relative_sigma * values[k], options_.absolute_sigma_m);
    ok = ok && std::isfinite(sigmas[k]) && sigmas[k] <= bound[k];
  }
  sigmas_within_bound_ = ok;
  // Stability over the last window of motion time: needs that much motion in the history.
  // The newest entry holds the current values.
  const HistoryEntry& newest = history_[(history_write_ - 1 + cap) % cap];
  double lo[3], hi[3];
  std::copy(newest.lo, newest.lo + 3, lo);
  std::copy(newest.hi, newest.hi + 3, hi);
  bool window_covered = false;
  for (int i = 1; i < history_count_; ++i) {
    const HistoryEntry& old = history_[(history_write_ - 1 - i + 2 * cap) % cap];
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], old.lo[k]);
      hi[k] = std::max(hi[k], old.hi[k]);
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
  // "CON" v6: + the jump test's scale (v5: whether the sds were within bound; v4: the NIS
  // test's persistence count; v3: bucketed history).
  w->Tag(0x434f4e06);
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
    w->Doubles(h.lo, 3);
    w->Doubles(h.hi, 3);
  }
  // The NIS values in use, oldest first (engines without innovations leave the ring empty).
  const int nis_cap = options_.nis_window;
  w->I64(nis_count_);
  for (int i = 0; i < nis_count_; ++i) {
    w->F64(nis_[(nis_write_ - nis_count_ + i + nis_cap) % nis_cap]);
  }
  w->F64(nis_sum_);
  w->F64(nis_threshold_);
  w->F64(last_nis_mean_);
  w->I64(holdoff_);
  w->I64(nis_over_);
  w->I64(slips_);
  w->Bool(diverged_pending_);
  w->F64(converged_since_s_);
  w->Bool(sigmas_within_bound_);
  // The jump test's blocks in use, oldest first.
  const int blocks = static_cast<int>(ring_score_.size());
  w->I64(ring_count_);
  for (int i = 0; i < ring_count_; ++i) {
    const int j = (ring_write_ - ring_count_ + i + blocks) % blocks;
    w->Matrix(ring_score_[j]);
    w->Matrix(ring_information_[j]);
  }
  w->I64(block_n_);
  w->Matrix(block_score_);
  w->Matrix(block_information_);
  w->F64(jump_threshold_);
  w->F64(last_jump_statistic_);
  w->F64(last_jump_m_);
  w->I64(jump_run_);
  w->F64(jump_scale_);
  w->I64(jump_scale_count_);
  // The delayed statistics in use, oldest first.
  w->I64(jump_delay_count_);
  for (int i = 0; i < jump_delay_count_; ++i) {
    w->F64(jump_delay_[(jump_delay_write_ - jump_delay_count_ + i + blocks) % blocks]);
  }
}

Status ConvergenceMonitor::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x434f4e06, "convergence"));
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
    ACCELPOS_RETURN_IF_ERROR(r->Doubles(h.lo, 3, "convergence history"));
    ACCELPOS_RETURN_IF_ERROR(r->Doubles(h.hi, 3, "convergence history"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->I64(&nc, "convergence nis count"));
  const int nis_cap = options_.nis_window;
  if (nc < 0 || nc > nis_cap) return DataLoss("checkpoint: convergence NIS ring too long");
  if (nc > 0 && nis_.empty()) nis_.resize(static_cast<size_t>(nis_cap));
  nis_count_ = static_cast<int>(nc);
  nis_write_ = nis_count_ % nis_cap;
  for (int i = 0; i < nis_count_; ++i) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_[i], "convergence nis"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_sum_, "convergence nis sum"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&nis_threshold_, "convergence nis threshold"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_nis_mean_, "convergence nis mean"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&holdoff, "convergence holdoff"));
  std::int64_t over = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&over, "convergence nis persistence"));
  nis_over_ = static_cast<int>(over);
  ACCELPOS_RETURN_IF_ERROR(r->I64(&slips, "convergence slips"));
  holdoff_ = static_cast<int>(holdoff);
  slips_ = static_cast<int>(slips);
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&diverged_pending_, "convergence pending"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&converged_since_s_, "convergence since"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&sigmas_within_bound_, "convergence sigmas within bound"));
  std::int64_t rc = 0, bn = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&rc, "convergence jump blocks"));
  const int blocks = static_cast<int>(ring_score_.size());
  if (rc < 0 || rc > blocks) return DataLoss("checkpoint: convergence jump ring too long");
  ring_count_ = static_cast<int>(rc);
  ring_write_ = ring_count_ % blocks;
  for (int i = 0; i < ring_count_; ++i) {
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&ring_score_[i], "convergence jump score"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&ring_information_[i], "convergence jump information"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->I64(&bn, "convergence jump block"));
  if (bn < 0 || bn >= options_.jump_block_samples) {
    return DataLoss("checkpoint: convergence jump block too long");
  }
  block_n_ = static_cast<int>(bn);
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&block_score_, "convergence jump block"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&block_information_, "convergence jump block"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&jump_threshold_, "convergence jump threshold"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_jump_statistic_, "convergence jump statistic"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_jump_m_, "convergence jump size"));
  std::int64_t run = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&run, "convergence jump run"));
  jump_run_ = static_cast<int>(run);
  std::int64_t scale_count = 0, delay_count = 0;
  ACCELPOS_RETURN_IF_ERROR(r->F64(&jump_scale_, "convergence jump scale"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&scale_count, "convergence jump scale count"));
  if (scale_count < 0 || scale_count > options_.jump_scale_tests) {
    return DataLoss("checkpoint: convergence jump scale count out of range");
  }
  jump_scale_count_ = static_cast<int>(scale_count);
  ACCELPOS_RETURN_IF_ERROR(r->I64(&delay_count, "convergence jump delay count"));
  if (delay_count < 0 || delay_count > blocks) {
    return DataLoss("checkpoint: convergence jump delay line too long");
  }
  jump_delay_count_ = static_cast<int>(delay_count);
  jump_delay_write_ = jump_delay_count_ % blocks;
  for (int i = 0; i < jump_delay_count_; ++i) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(&jump_delay_[i], "convergence jump delay"));
  }
  return Status::Ok();
}

}  // namespace accelpos::positioning
