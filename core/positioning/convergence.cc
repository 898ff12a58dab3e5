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
  m.history_ = FixedRing<HistoryEntry>(
      static_cast<int>(std::ceil(options.stability_window_s / options.history_bucket_s)) + 2);
  // The NIS ring (nis_window doubles, 16 kB by default) is allocated at the first innovation:
  // the analytic and rls engines have none.
  m.nis_ = FixedRing<double>(options.nis_window, /*lazy=*/true);
  const double draws = options.nis_window / options.nis_correlation_samples;
  // Mean of `draws` χ²(5) values, upper quantile, scaled back to a per-sample mean.
  m.nis_threshold_ = options.nis_model_factor *
                     ChiSquareUpperQuantile(5.0 * draws, options.nis_false_alarm) / draws;
  // The window in whole blocks (at least one).
  const int blocks = std::max(1, options.nis_window / options.jump_block_samples);
  m.blocks_ = FixedRing<JumpBlock>(blocks);
  m.jump_delay_ = FixedRing<double>(blocks);
  // χ²(2) is the exponential distribution with mean 2: its upper p quantile is −2 ln p.
  m.jump_threshold_ = options.jump_noise_factor * -2.0 * std::log(options.nis_false_alarm);
  return m;
}

void ConvergenceMonitor::RestartInnovations() {
  holdoff_ = options_.nis_holdoff_samples;
  ClearInnovationWindows();
}

void ConvergenceMonitor::ClearInnovationWindows() {
  nis_.clear();
  nis_over_ = 0;
  nis_sum_ = 0.0;
  block_ = JumpBlock{};
  blocks_.clear();
  block_n_ = jump_run_ = 0;
}

bool ConvergenceMonitor::Fire() {
  ++slips_;
  diverged_pending_ = true;
  holdoff_ = options_.nis_holdoff_samples;
  ClearInnovationWindows();
  history_.clear();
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
  block_.score += *score_l;
  block_.information += *information_l;
  if (++block_n_ < options_.jump_block_samples) return false;
  blocks_.Push(block_);
  block_ = JumpBlock{};
  block_n_ = 0;
  if (!blocks_.full()) return false;
  // Summed oldest first (not in storage order), so a restored checkpoint sums in the same order.
  Vec2 b = Vec2::Zero();
  Mat2 f = Mat2::Zero();
  for (int i = 0; i < blocks_.size(); ++i) {
    b += blocks_.oldest(i).score;
    f += blocks_.oldest(i).information;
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
  if (jump_delay_.full()) {
    jump_scale_count_ = std::min(jump_scale_count_ + 1, options_.jump_scale_tests);
    jump_scale_ += (0.5 * jump_delay_.oldest() - jump_scale_) / jump_scale_count_;
  }
  jump_delay_.Push(raw_t);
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
  if (nis_.full()) nis_sum_ -= nis_.oldest();
  nis_.Push(nis);
  nis_sum_ += nis;
  if (!nis_.full()) return false;
  last_nis_mean_ = nis_sum_ / nis_.capacity();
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
  if (!history_.empty() &&
      motion_time_s_ - history_.newest().motion_time_s < options_.history_bucket_s) {
    HistoryEntry& h = history_.newest();
    for (int k = 0; k < 3; ++k) {
      h.lo[k] = std::min(h.lo[k], values[k]);
      h.hi[k] = std::max(h.hi[k], values[k]);
    }
  } else {
    HistoryEntry h;
    h.motion_time_s = motion_time_s_;
    std::copy(values, values + 3, h.lo);
    std::copy(values, values + 3, h.hi);
    history_.Push(h);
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
  const HistoryEntry& newest = history_.newest();
  double lo[3], hi[3];
  std::copy(newest.lo, newest.lo + 3, lo);
  std::copy(newest.hi, newest.hi + 3, hi);
  bool window_covered = false;
  for (int i = 1; i < history_.size(); ++i) {
    const HistoryEntry& old = history_.newest(i);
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
  int keep = history_.size();
  for (int i = 1; i < history_.size(); ++i) {
    if (history_.newest().motion_time_s - history_.newest(i).motion_time_s >=
        options_.stability_window_s) {
      keep = i + 1;
      break;
    }
  }
  history_.Save(
      w,
      [](ArchiveWriter* out, const HistoryEntry& h) {
        out->F64(h.motion_time_s);
        out->Doubles(h.lo, 3);
        out->Doubles(h.hi, 3);
      },
      keep);
  const auto save_f64 = [](ArchiveWriter* out, double v) { out->F64(v); };
  // The NIS values in use, oldest first (engines without innovations leave the ring empty).
  nis_.Save(w, save_f64);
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
  const auto save_block = [](ArchiveWriter* out, const JumpBlock& b) {
    out->Matrix(b.score);
    out->Matrix(b.information);
  };
  blocks_.Save(w, save_block);
  w->I64(block_n_);
  save_block(w, block_);
  w->F64(jump_threshold_);
  w->F64(last_jump_statistic_);
  w->F64(last_jump_m_);
  w->I64(jump_run_);
  w->F64(jump_scale_);
  w->I64(jump_scale_count_);
  // The delayed statistics in use, oldest first.
  jump_delay_.Save(w, save_f64);
}

Status ConvergenceMonitor::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x434f4e06, "convergence"));
  std::int64_t state = 0, holdoff = 0, slips = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&state, "convergence state"));
  if (state < 0 || state > static_cast<std::int64_t>(ConvergenceState::kDiverged)) {
    return DataLoss("checkpoint: bad convergence state");
  }
  state_ = static_cast<ConvergenceState>(state);
  ACCELPOS_RETURN_IF_ERROR(r->F64(&excitation_, "convergence excitation"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&motion_time_s_, "convergence motion time"));
  ACCELPOS_RETURN_IF_ERROR(
      history_.Load(r, "convergence history", [](ArchiveReader* in, HistoryEntry* h) {
        ACCELPOS_RETURN_IF_ERROR(in->F64(&h->motion_time_s, "convergence history"));
        ACCELPOS_RETURN_IF_ERROR(in->Doubles(h->lo, 3, "convergence history"));
        return in->Doubles(h->hi, 3, "convergence history");
      }));
  const auto load_f64 = [](const char* what) {
    return [what](ArchiveReader* in, double* v) { return in->F64(v, what); };
  };
  ACCELPOS_RETURN_IF_ERROR(nis_.Load(r, "convergence NIS ring", load_f64("convergence nis")));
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
  const auto load_block = [](ArchiveReader* in, JumpBlock* b) {
    ACCELPOS_RETURN_IF_ERROR(in->Matrix(&b->score, "convergence jump score"));
    return in->Matrix(&b->information, "convergence jump information");
  };
  ACCELPOS_RETURN_IF_ERROR(blocks_.Load(r, "convergence jump ring", load_block));
  std::int64_t bn = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&bn, "convergence jump block"));
  if (bn < 0 || bn >= options_.jump_block_samples) {
    return DataLoss("checkpoint: convergence jump block too long");
  }
  block_n_ = static_cast<int>(bn);
  ACCELPOS_RETURN_IF_ERROR(load_block(r, &block_));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&jump_threshold_, "convergence jump threshold"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_jump_statistic_, "convergence jump statistic"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&last_jump_m_, "convergence jump size"));
  std::int64_t run = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&run, "convergence jump run"));
  jump_run_ = static_cast<int>(run);
  std::int64_t scale_count = 0;
  ACCELPOS_RETURN_IF_ERROR(r->F64(&jump_scale_, "convergence jump scale"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&scale_count, "convergence jump scale count"));
  if (scale_count < 0 || scale_count > options_.jump_scale_tests) {
    return DataLoss("checkpoint: convergence jump scale count out of range");
  }
  jump_scale_count_ = static_cast<int>(scale_count);
  return jump_delay_.Load(r, "convergence jump delay line", load_f64("convergence jump delay"));
}

}  // namespace accelpos::positioning
