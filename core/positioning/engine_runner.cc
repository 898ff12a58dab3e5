#include "core/positioning/engine_runner.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"

namespace accelpos::positioning {

namespace {
// The refinement in force in the checkpoint's form (defined with the checkpoint code below).
std::string RefinementToCbor(const calibration::SessionRefinementResult& x);

// A seed or augmented EKF on the front end's measurement noise `r` (from the initial static
// period) and gravity; `alpha_noise_variance` (rad/s²)² is the smoothed alpha's, for the warm
// start's errors-in-variables correction. The two filters' options share these fields.
template <typename Filter, typename FilterOptions>
Result<Filter> CreateFilter(FilterOptions o, const Mat5& r, double gravity_mps2,
                            double alpha_noise_variance) {
  o.r = r;
  o.gravity_mps2 = gravity_mps2;
  o.warm_start.alpha_noise_variance = alpha_noise_variance;
  return Filter::Create(o);
}

// The per-channel variance the ADC step adds to the EKFs' measurements [d (2), m (2), gyro]
// during motion, LSB²/12 per raw axis converted with `calibration` (positioning-math.md §10: do
// not assume white noise below the ADC step). A static period whose noise stays below the step
// reads the same code throughout, so its scatter (§5's R) misses that error; in motion the
// signal sweeps the codes and it is there. Zero where the step is unknown (SI input: lsb 0).
Vec5 QuantisationVariance(const Calibration& calibration, double lsb_raw, double gravity_mps2) {
  Vec5 q = Vec5::Zero();
  if (!(lsb_raw > 0.0)) return q;
  const double step_var = lsb_raw * lsb_raw / 12.0;
  double accel_var[2] = {0.0, 0.0};  // (m/s²)² per axis: the mean of S⁻¹S⁻ᵀ's diagonal
  for (int k = 0; k < 2; ++k) {
    const auto& a = calibration.accelerometers[static_cast<size_t>(k)];
    if (!a) continue;
    const Mat2 to_si = gravity_mps2 * a->sensitivity_per_g.inverse();
    accel_var[k] = step_var * 0.5 * to_si.squaredNorm();
  }
  // d = f2 − f1, m = (f1 + f2)/2 (EkfSeed::Observe); a2's rotation keeps an isotropic variance.
  q.head<2>().setConstant(accel_var[0] + accel_var[1]);
  q.segment<2>(2).setConstant(0.25 * (accel_var[0] + accel_var[1]));
  if (calibration.gyro) {
    const double s = calibration.gyro->sensitivity_per_rad_s;
    q[4] = step_var / (s * s);
  }
  return q;
}
}  // namespace

const char* EngineKindName(EngineKind k) {
  switch (k) {
    case EngineKind::kAnalytic:
      return "analytic";
    case EngineKind::kEkf:
      return "ekf";
    case EngineKind::kEkfAugmented:
      return "ekf-aug";
    case EngineKind::kRls:
      return "rls";
  }
  return "unknown";
}

Result<EngineKind> ParseEngineKind(const std::string& name) {
  if (name == "analytic") return EngineKind::kAnalytic;
  if (name == "ekf") return EngineKind::kEkf;
  if (name == "ekf-aug") return EngineKind::kEkfAugmented;
  if (name == "rls") return EngineKind::kRls;
  return InvalidArgument(fmt::format("unknown positioning engine '{}'", name));
}

Status EngineRunOptions::Validate() const {
  if (!(sg_window_s > 0.0)) return InvalidArgument("engine: sg_window_s must be > 0");
  if (sg_order < 2) return InvalidArgument("engine: sg_order must be >= 2");
  if (!(initial_static_s > 0.0)) return InvalidArgument("engine: initial_static_s must be > 0");
  if (!(static_omega_rad_s > 0.0)) return InvalidArgument("engine: static_omega_rad_s > 0");
  if (estimate_every < 1) return InvalidArgument("engine: estimate_every must be >= 1");
  if (!(reopen_sigma_m > 0.0)) return InvalidArgument("engine: reopen_sigma_m must be > 0");
  if (!(reanchor_gap_s >= 0.0)) return InvalidArgument("engine: reanchor_gap_s must be >= 0");
  if (!(hold_min_s > 0.0) || !(hold_strict_rad_s > 0.0) || !(offset_memory_s > 0.0) ||
      !(hold_edge_s >= 0.0)) {
    return InvalidArgument("engine: hold_min_s, hold_strict_rad_s, offset_memory_s must be > 0");
  }
  if (refinement_max_holds < 3) {
    return InvalidArgument("engine: refinement_max_holds must be >= 3");
  }
  if (!(refinement_min_change_sigmas >= 0.0) || !(refinement_rls_tolerance >= 0.0) ||
      !(refinement_reopen_factor >= 0.0) || !(refinement_reopen_min_change >= 0.0)) {
    return InvalidArgument(
        "engine: refinement_min_change_sigmas, refinement_rls_tolerance, "
        "refinement_reopen_factor and refinement_reopen_min_change must be >= 0");
  }
  if (refinement_adc_lsb && !(*refinement_adc_lsb >= 0.0)) {
    return InvalidArgument("engine: refinement_adc_lsb must be >= 0");
  }
  ACCELPOS_RETURN_IF_ERROR(refinement.Validate());
  ACCELPOS_RETURN_IF_ERROR(analytic.Validate());
  ACCELPOS_RETURN_IF_ERROR(convergence.Validate());
  ACCELPOS_RETURN_IF_ERROR(rls.Validate());
  return Status::Ok();
}

Result<std::unique_ptr<EngineRunner>> EngineRunner::Create(const Calibration& calibration,
                                                           RawUnits units,
                                                           const ChannelSet& channels, double dt_s,
                                                           EngineKind kind,
                                                           const EngineRunOptions& options) {
  return Create(calibration, units, channels, dt_s, std::vector<EngineKind>{kind}, options);
}

Result<std::unique_ptr<EngineRunner>> EngineRunner::Create(const Calibration& calibration,
                                                           RawUnits units,
                                                           const ChannelSet& channels, double dt_s,
                                                           const std::vector<EngineKind>& kinds,
                                                           const EngineRunOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (kinds.empty()) return InvalidArgument("engine: no engine to run");
  for (size_t i = 0; i < kinds.size(); ++i) {
    if (std::find(kinds.begin(), kinds.begin() + static_cast<std::ptrdiff_t>(i), kinds[i]) !=
        kinds.begin() + static_cast<std::ptrdiff_t>(i)) {
      return InvalidArgument(fmt::format("engine: '{}' listed twice", EngineKindName(kinds[i])));
    }
  }
  if (!(dt_s > 0.0)) return InvalidArgument("engine: dt_s must be > 0");
  ChannelSet need;
  need.gyro = true;
  need.accel[0] = need.accel[1] = true;
  ACCELPOS_RETURN_IF_ERROR(RequireChannels(channels, need, "streaming positioning"));
  ACCELPOS_ASSIGN_OR_RETURN(SensorConverter conv,
                            SensorConverter::Create(calibration, units, need));
  std::unique_ptr<EngineRunner> r(new EngineRunner());
  r->options_ = options;
  // The EKFs' jump-test score (EkfSeedOptions::jump_score): only the jump test reads it.
  r->options_.ekf.jump_score = r->options_.ekf_aug.jump_score =
      options.detect_slips && options.convergence.jump_test;
  r->dt_s_ = dt_s;
  r->hold_threshold_rad_s_ = options.hold_strict_rad_s;
  r->gravity_mps2_ = conv.gravity_mps2();
  r->conv_ = conv;
  r->prior_ = calibration;
  r->units_ = units;
  r->channels_ = need;
  r->adc_lsb_ = options.refinement_adc_lsb.value_or(calibration::DefaultAdcLsb(units));
  // A refinement needs the gyro's and both accelerometers' stored calibration (an SI
  // recording without one converts through the identity, which is no prior).
  if (!calibration.gyro || !calibration.accelerometers[0] || !calibration.accelerometers[1]) {
    r->options_.refine_calibration = false;
    r->options_.calibration_noise = false;  // nor any calibration to be uncertain about
  }
  // Only the seed EKF uses it (EngineRunOptions::calibration_noise).
  if (std::find(kinds.begin(), kinds.end(), EngineKind::kEkf) == kinds.end()) {
    r->options_.calibration_noise = false;
  }
  r->calibration_noise_ = r->CalibrationNoiseOf();
  if (r->options_.refine_calibration) {
    r->ref_holds_.reserve(static_cast<size_t>(options.refinement_max_holds) + 1);
    r->ref_steps_.reserve(static_cast<size_t>(options.refinement_max_holds));
  }
  int window = static_cast<int>(std::lround(options.sg_window_s / dt_s)) | 1;
  if (window <= options.sg_order + 1) window = options.sg_order + 2 + (options.sg_order % 2 == 0);
  signal::SavitzkyGolayOptions sg;
  sg.window_length = window;
  sg.polynomial_order = options.sg_order;
  sg.delta_s = dt_s;
  ACCELPOS_ASSIGN_OR_RETURN(signal::StreamingSavitzkyGolay filter,
                            signal::StreamingSavitzkyGolay::Create(sg));
  r->sg_ = std::move(filter);
  r->static_needed_ = static_cast<size_t>(std::lround(options.initial_static_s / dt_s));
  // The aligned static samples exclude the smoother's start-up (window − 1 samples).
  if (r->static_needed_ < static_cast<size_t>(window) + 10) {
    return InvalidArgument(
        fmt::format("engine: initial_static_s ({} s) must exceed the smoother window ({} samples)",
                    options.initial_static_s, window));
  }
  r->static_raw_.reserve(r->static_needed_);
  r->delay_.resize(r->sg_->latency_samples() + 1);
  if (calibration.accelerometers[1]) r->delta_rad_ = calibration.accelerometers[1]->delta_rad;
  r->slots_.reserve(kinds.size());
  for (EngineKind kind : kinds) {
    Slot slot;
    slot.kind = kind;
    ACCELPOS_ASSIGN_OR_RETURN(ConvergenceMonitor monitor,
                              ConvergenceMonitor::Create(options.convergence));
    slot.monitor = std::move(monitor);
    if (kind == EngineKind::kAnalytic) {
      AnalyticEngineOptions a = options.analytic;
      a.gravity_mps2 = r->gravity_mps2_;
      ACCELPOS_ASSIGN_OR_RETURN(AnalyticEngine engine, AnalyticEngine::Create(a));
      slot.analytic = std::move(engine);
    }
    if (kind == EngineKind::kRls && r->rls_sg_.empty()) {
      // Copies of the reset smoother: same window, shared coefficients (savitzky_golay.h).
      for (int i = 0; i < 5; ++i) r->rls_sg_.push_back(*r->sg_);
    }
    r->slots_.push_back(std::move(slot));
  }
  return r;
}

EngineEstimate EngineRunner::Slot::Estimate() {
  if (analytic) return analytic->Estimate();
  if (ekf) return ekf->Estimate();
  if (ekf_aug) return ekf_aug->Estimate();
  if (rls) return rls->Estimate();
  return {};
}

void EngineRunner::SetPhase(ConvergenceState phase) {
  for (Slot& slot : slots_) slot.monitor->SetPhase(phase);
}

const AnalyticEngine* EngineRunner::analytic_engine() const {
  for (const Slot& slot : slots_) {
    if (slot.analytic) return &*slot.analytic;
  }
  return nullptr;
}

const EkfAugmented* EngineRunner::ekf_augmented_engine() const {
  for (const Slot& slot : slots_) {
    if (slot.ekf_aug) return &*slot.ekf_aug;
  }
  return nullptr;
}

Status EngineRunner::PushSamples(const Sample* samples, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    const Sample& s = samples[i];
    if (!std::isfinite(s.gyro) || !s.accel[0].allFinite() || !s.accel[1].allFinite()) {
      return InvalidArgument(fmt::format("engine: sample at t = {} s lacks gyro, a1 or a2", s.t_s));
    }
    // Anchored, bridge_prev_t_ is the last raw sample's time (Anchor ran ProcessRaw on the
    // static block); before, the static block's last sample is.
    const double prev_t_s = anchored_             ? bridge_prev_t_
                            : static_raw_.empty() ? s.t_s
                                                  : static_raw_.back().t_s;
    const double step_s = s.t_s - prev_t_s;
    if (step_s > options_.gap_factor * dt_s_) BeginStretch();
    if (step_s > options_.reanchor_gap_s && anchored_) {
      if (!engine_started_) {
        RestartAlignment();
      } else if (!awaiting_hold_) {
        awaiting_hold_ = true;
        reanchor_engines_ = false;
        SetPhase(ConvergenceState::kWaitingForStatic);
      }
    }
    if (anchored_) {
      ProcessRaw(s);
      continue;
    }
    static_raw_.push_back({s.t_s, static_cast<float>(s.gyro), s.accel[0].cast<float>(),
                           s.accel[1].cast<float>()});  // capacity reserved in Create()
    if (static_raw_.size() == static_needed_) Anchor();
  }
  return Status::Ok();
}

void EngineRunner::Anchor() {
  const size_t n = static_raw_.size();
  double mean_w = 0.0;
  Vec2 mean_f1 = Vec2::Zero();
  for (const StaticRaw& s : static_raw_) {
    mean_w += conv_->OmegaRadPerS(s.gyro, s.t_s);
    mean_f1 += conv_->SpecificForceInA1(0, s.a1.cast<double>());
  }
  mean_w /= n;
  mean_f1 /= n;
  double var_w = 0.0;
  for (const StaticRaw& s : static_raw_) {
    const double e = conv_->OmegaRadPerS(s.gyro, s.t_s) - mean_w;
    var_w += e * e;
  }
  var_w /= n;
  if (std::sqrt(var_w) > options_.static_omega_rad_s) {
    // Not static: keep waiting for a static period (this block is discarded).
    static_raw_.clear();
    SetPhase(ConvergenceState::kWaitingForStatic);
    return;
  }
  gyro_offset_ = mean_w;
  omega_raw_var_ = var_w;
  // The static block is the first hold of the pooled gyro offset (HoldStep); in raw units, so
  // that a block collected afresh after a long gap (RestartAlignment) and any later
  // calibration agree with the pool (UpdateOmegaCorrection).
  if (!have_t0_) {
    t0_s_ = static_raw_.front().t_s;
    have_t0_ = true;
  }
  const double t_mid = 0.5 * (static_raw_.front().t_s + static_raw_.back().t_s);
  pool_n_ += static_cast<double>(n);
  pool_sum_raw_ +=
      static_cast<double>(n) * (conv_->RawGyroFromOmega(mean_w, t_mid) - PriorGyroOffset());
  pool_sum_t_ += static_cast<double>(n) * (t_mid - t0_s_);
  UpdateOmegaCorrection();
  psi_ = std::atan2(mean_f1.x(), mean_f1.y());  // §2: psi0 = atan2(f1x, f1y)
  psi_raw_ = psi_;
  anchor_psi_rad_ = psi_;
  anchored_ = true;
  SetPhase(ConvergenceState::kAligning);
  for (const StaticRaw& b : static_raw_) {
    Sample s;
    s.t_s = b.t_s;
    s.gyro = b.gyro;
    s.accel[0] = b.a1.cast<double>();
    s.accel[1] = b.a2.cast<double>();
    ProcessRaw(s);
  }
  // Never needed again: release it (bounded memory and a small checkpoint).
  static_raw_.clear();
  static_raw_.shrink_to_fit();
}

void EngineRunner::RestartAlignment() {
  // The anchor (psi0, the gyro offset) was taken before the gap: the link may have moved, so
  // collect the initial static period again, as at the start (no engine exists yet).
  anchored_ = false;
  static_raw_.clear();
  static_raw_.reserve(static_needed_);
  static_aligned_n_ = 0;
  static_mean_.setZero();
  static_scatter_.setZero();
  static_alpha_mean_ = static_alpha_scatter_ = 0.0;
  static_omega_mean_ = static_omega_scatter_ = 0.0;
  have_prev_ = false;
  have_prev_raw_ = false;
  have_bridge_prev_ = false;
  stretch_start_ = false;
  SetPhase(ConvergenceState::kWaitingForStatic);
}

void EngineRunner::BeginStretch() {
  if (!anchored_) {  // the initial static block must be gap-free: collect it afresh
    static_raw_.clear();
    return;
  }
  sg_->Reset();
  for (auto& f : rls_sg_) f.Reset();
  rls_outputs_ = 0;
  rls_latest_ready_ = false;
  ResetHold();  // a hold cannot span a gap: the running one is dropped unused
  stretch_start_ = true;
  gap_since_hold_ = true;  // the gyro step from the last hold to the next crosses it
  have_gyro_prev_ = false;
}

void EngineRunner::ResetHold() {
  hold_ = HoldSums{};
  hold_start_ = HoldSums{};
  for (HoldSums& h : hold_snap_) h = HoldSums{};
}

void EngineRunner::ProcessRaw(const Sample& raw) {
  const int slots = static_cast<int>(delay_.size());
  Converted& c = delay_[raw_count_ % slots];
  c.t_s = raw.t_s;
  c.omega = conv_->OmegaRadPerS(raw.gyro, raw.t_s) - gyro_offset_;
  c.f1 = conv_->SpecificForceInA1(0, raw.accel[0]);
  c.f2 = conv_->SpecificForceInA1(1, raw.accel[1]);
  // The smoother's input rate, also integrated at the raw rate (across gaps by one trapezoid).
  const double w = c.omega - omega_correction_;
  if (have_bridge_prev_) psi_bridge_ += 0.5 * (w + bridge_prev_omega_) * (c.t_s - bridge_prev_t_);
  have_bridge_prev_ = true;
  bridge_prev_t_ = c.t_s;
  bridge_prev_omega_ = w;
  c.psi_bridge = psi_bridge_;
  if (!rls_sg_.empty()) {
    ProcessRawForRls(c);
    c.psi_raw = psi_raw_;
  }
  signal::SavitzkyGolayEstimate est;
  const bool ready = sg_->Push(w, &est);
  ++raw_count_;
  if (!ready) return;
  // The smoother's output refers to the sample pushed m pushes ago (§3: delay the rest).
  const Converted& old = delay_[(raw_count_ - 1 - sg_->latency_samples()) % slots];
  EngineSample s;
  s.t_s = old.t_s;
  s.omega_rad_s = est.value;
  s.alpha_rad_s2 = est.first_derivative;
  s.omega_gyro_rad_s = old.omega - omega_correction_;
  s.f1_in_a1 = old.f1 - (m_correction_ - 0.5 * d_correction_);
  s.f2_in_a1 = old.f2 - (m_correction_ + 0.5 * d_correction_);
  if (stretch_start_) {
    // The first output after a gap: psi_ goes on by the raw integral since the last output
    // before it (the smoothed rates' trapezoid would span the gap and both half windows).
    psi_ += old.psi_bridge - last_output_psi_bridge_;
    stretch_start_ = false;
  } else if (have_prev_) {
    psi_ += 0.5 * (est.value + prev_omega_) * (old.t_s - prev_t_);
  }
  last_output_psi_bridge_ = old.psi_bridge;
  have_prev_ = true;
  prev_omega_ = est.value;
  prev_t_ = old.t_s;
  s.psi_rad = psi_;
  s.calibration_variance = CalibrationVarianceAt(psi_);
  if (!rls_sg_.empty() && rls_latest_ready_) RlsStep(est.value, old.t_s);
  s.is_static = std::abs(est.value) < options_.convergence.dynamic_omega_rad_s &&
                std::abs(est.first_derivative) < options_.convergence.dynamic_omega_rad_s;
  if (options_.refine_calibration) {
    // The raw gyro's cumulative integrals at the aligned samples (the refinement's steps).
    const double v = conv_->RawGyroFromOmega(old.omega + gyro_offset_, old.t_s) - PriorGyroOffset();
    if (have_gyro_prev_) {
      const double h = old.t_s - gyro_prev_t_;
      gyro_c0_ += 0.5 * (v + gyro_prev_v_) * h;
      gyro_c1_ += 0.5 * (v * (old.t_s - t0_s_) + gyro_prev_v_ * (gyro_prev_t_ - t0_s_)) * h;
    }
    have_gyro_prev_ = true;
    gyro_prev_t_ = old.t_s;
    gyro_prev_v_ = v;
  }
  if (options_.reanchor_at_holds) HoldStep(s, old);
  ProcessAligned(s);
}

void EngineRunner::HoldStep(const EngineSample& s, const Converted& c) {
  const double thr = hold_threshold_rad_s_;
  const long long edge = std::max<long long>(1, std::llround(options_.hold_edge_s / dt_s_));
  const long long block = std::max<long long>(1, edge / (kHoldSnapshots / 2));
  // Only omega: the smoothed alpha's noise (sd ≈ 0.03 rad/s² with the seed's SG 301/4 on the
  // thesis gyro) crosses is_static's 0.05 within a hold and would cut it into pieces.
  if (std::abs(s.omega_rad_s) < thr) {
    HoldSums& h = hold_;
    ++h.n;
    // Uncorrected sums (the corrections in use added back).
    h.m += 0.5 * (s.f1_in_a1 + s.f2_in_a1) + m_correction_;
    h.d += s.f2_in_a1 - s.f1_in_a1 + d_correction_;
    h.psi += s.psi_rad;
    // The gyro without the correction: the pooled mean is the whole residual offset.
    h.w += s.omega_gyro_rad_s + omega_correction_;
    h.psi_raw += c.psi_raw;
    if (options_.refine_calibration) {
      const std::array<double, 5> raw = RawOf(c);
      if (h.n == 1) hold_ref_ = hold_prev_ = raw;
      for (int i = 0; i < 5; ++i) {
        const double x = raw[i] - hold_ref_[i];
        h.raw_sum[i] += x;
        h.raw_sq[i] += x * x;
      }
      h.raw_lag[0] += (raw[1] - hold_ref_[1]) * (hold_prev_[1] - hold_ref_[1]);
      h.raw_lag[1] += (raw[0] - hold_ref_[0]) * (hold_prev_[0] - hold_ref_[0]);
      h.raw_prev_sum[0] += hold_prev_[1] - hold_ref_[1];
      h.raw_prev_sum[1] += hold_prev_[0] - hold_ref_[0];
      hold_prev_ = raw;
      h.c0 = gyro_c0_;
      h.c1 = gyro_c1_;
    }
    h.t_s = s.t_s;
    if (h.n == edge) hold_start_ = h;
    if (h.n % block == 0) hold_snap_[(h.n / block) % kHoldSnapshots] = h;
    return;
  }
  // No hold running: its sums and snapshots are all still as ResetHold() left them (a hold
  // of 0 samples is never long enough: hold_min_s > 0), so there is nothing to end. The
  // common case in motion, which reset 2 kB of sums at every sample.
  if (hold_.n == 0) return;
  // The newest snapshot at least `edge` samples before the hold's end.
  const HoldSums* end = nullptr;
  for (const HoldSums& h : hold_snap_) {
    if (h.n > 0 && h.n <= hold_.n - edge && (!end || h.n > end->n)) end = &h;
  }
  const long long n = end ? end->n - hold_start_.n : 0;
  const bool long_enough = static_cast<double>(n) * dt_s_ >= options_.hold_min_s;
  if (long_enough && engine_started_) {
    const double nn = static_cast<double>(n);
    const Vec2 m = (end->m - hold_start_.m) / nn;
    // §2 at rest: m = g (sin psi, cos psi).
    const double psi_acc = std::atan2(m.x(), m.y());
    psi_ += psi_acc - (end->psi - hold_start_.psi) / nn;
    anchor_psi_rad_ = psi_acc;
    // The rls path's angle, integrated at the raw rate, re-anchored to the same hold angle (its
    // samples after this one see the hold's corrections too, ProcessRawForRls).
    psi_raw_ += psi_acc - (end->psi_raw - hold_start_.psi_raw) / nn;
    if (awaiting_hold_) {  // a long gap lost psi: this hold gave it back
      awaiting_hold_ = false;
      reanchor_engines_ = true;
      SetPhase(ConvergenceState::kInsufficientExcitation);  // Update() re-decides
    }
    d_correction_ = (end->d - hold_start_.d) / nn;
    m_correction_ = m - gravity_mps2_ * m.normalized();
    // The hold's raw gyro mean from its converted one (the conversion is affine in raw and t).
    const double mean_w = (end->w - hold_start_.w) / nn + gyro_offset_;
    const double t_mid = 0.5 * (hold_start_.t_s + end->t_s);
    const double raw_mean = conv_->RawGyroFromOmega(mean_w, t_mid);
    pool_n_ += nn;
    pool_sum_raw_ += nn * (raw_mean - PriorGyroOffset());
    pool_sum_t_ += nn * (t_mid - t0_s_);
    const double cap = options_.offset_memory_s / dt_s_;
    if (pool_n_ > cap) {
      pool_sum_raw_ *= cap / pool_n_;
      pool_sum_t_ *= cap / pool_n_;
      pool_n_ = cap;
    }
    UpdateOmegaCorrection();
    ++holds_used_;
    if (options_.refine_calibration) RefineAtHold(hold_start_, *end);
  }
  ResetHold();
}

EngineRunner::CalibrationNoise EngineRunner::CalibrationNoiseOf() const {
  CalibrationNoise out;
  if (!options_.calibration_noise) return out;
  const double g = gravity_mps2_;
  // Per accelerometer: bias sd (m/s²) and relative sensitivity sd; delta's and the gyro
  // scale's sd (rad, relative). The prior's before any refinement: its bias width is stated in
  // volts at the nominal sensitivity (session_refinement.h), i.e. in g.
  const calibration::SessionRefinementOptions& ro = options_.refinement;
  const double prior_bias_mps2 = ro.bias_prior_sigma_v / calibration::kNominalAccelVPerG * g;
  double bias[2] = {prior_bias_mps2, prior_bias_mps2};
  double sens[2] = {ro.sensitivity_prior_relative, ro.sensitivity_prior_relative};
  double delta = ro.delta_prior_sigma_rad, scale = ro.gyro_scale_prior_relative;
  if (last_refinement_) {
    const Calibration& c = last_refinement_->calibration;
    // A parameter the refinement did not report keeps its prior sd (in its raw unit).
    auto sigma = [&](const std::string& name, double prior_in_unit) {
      for (const calibration::RefinedParameter& p : last_refinement_->parameters) {
        if (p.name == name) return p.posterior_sigma;
      }
      return prior_in_unit;
    };
    for (int k = 0; k < 2; ++k) {
      const Mat2& s = c.accelerometers[k]->sensitivity_per_g;
      const std::string a = k == 0 ? "a1." : "a2.";
      const double sx = std::abs(s(0, 0)), sy = std::abs(s(1, 1)), diag = 0.5 * (sx + sy);
      bias[k] = g * std::max(sigma(a + "bias_x", bias[k] / g * sx) / sx,
                             sigma(a + "bias_y", bias[k] / g * sy) / sy);
      const double prior_sens = sens[k] * diag;
      sens[k] = std::max({sigma(a + "sensitivity_xx", prior_sens),
                          sigma(a + "sensitivity_xy", prior_sens),
                          sigma(a + "sensitivity_yy", prior_sens)}) /
                diag;
    }
    delta = sigma("a2.delta_rad", delta);
    const double s_gyro = c.gyro->sensitivity_per_rad_s;
    scale = sigma("gyro.sensitivity_per_rad_s", scale * s_gyro) / s_gyro;
  }
  // m = (f1 + f2)/2, d = f2 − f1 (EngineRunOptions::calibration_noise).
  out.m_per_chord2 = 0.25 * (bias[0] * bias[0] + bias[1] * bias[1]) +
                     0.25 * g * g * (sens[0] * sens[0] + sens[1] * sens[1]);
  out.d_per_chord2 = g * g * (sens[0] * sens[0] + sens[1] * sens[1] + delta * delta);
  out.m_per_rad2 = g * g * scale * scale;
  return out;
}

Vec4 EngineRunner::CalibrationVarianceAt(double psi_rad) const {
  if (!options_.calibration_noise) return Vec4::Zero();
  const double turn = psi_rad - anchor_psi_rad_;
  const double chord2 = 2.0 - 2.0 * std::cos(turn);  // |u(psi) − u(anchor)|²
  const CalibrationNoise& cn = calibration_noise_;
  const double vm = cn.m_per_chord2 * chord2 + cn.m_per_rad2 * turn * turn;
  const double vd = cn.d_per_chord2 * chord2;
  return Vec4(vd, vd, vm, vm);
}

double EngineRunner::PriorGyroOffset() const { return prior_.gyro ? prior_.gyro->offset : 0.0; }

calibration::Hold EngineRunner::ToHold(const RefHold& r) {
  calibration::Hold h;
  h.t_begin_s = r.t_begin_s;
  h.t_end_s = r.t_end_s;
  h.samples = r.samples;
  h.mean_gyro = r.mean_gyro;
  h.var_gyro = r.var_gyro;
  h.accel_effective_samples = r.accel_effective_samples;
  h.gyro_effective_samples = r.gyro_effective_samples;
  h.mean_encoder_rad = std::numeric_limits<double>::quiet_NaN();
  for (size_t k = 0; k < h.mean_accel.size(); ++k) {
    const bool present = k < r.mean_accel.size();
    h.mean_accel[k] =
        present ? r.mean_accel[k] : Vec2::Constant(std::numeric_limits<double>::quiet_NaN());
    h.var_accel[k] = present ? r.var_accel[k] : Vec2::Zero();
  }
  return h;
}

std::vector<calibration::Hold> EngineRunner::refinement_holds() const {
  std::vector<calibration::Hold> out;
  for (const RefHold& h : ref_holds_) out.push_back(ToHold(h));
  return out;
}

std::array<double, 5> EngineRunner::RawOf(const Converted& c) const {
  const Vec2 a1 = conv_->RawFromSpecificForceInA1(0, c.f1);
  const Vec2 a2 = conv_->RawFromSpecificForceInA1(1, c.f2);
  return {conv_->RawGyroFromOmega(c.omega + gyro_offset_, c.t_s), a1.x(), a1.y(), a2.x(), a2.y()};
}

void EngineRunner::UpdateOmegaCorrection() {
  // The smoother's input is conv(raw) − gyro_offset_ − omega_correction_ = conv(raw) −
  // conv(pooled raw mean at its mean time): the pooled holds set the offset, the calibration in
  // force its drift and scale.
  if (!(pool_n_ > 0.0)) return;
  omega_correction_ = conv_->OmegaRadPerS(PriorGyroOffset() + pool_sum_raw_ / pool_n_,
                                          t0_s_ + pool_sum_t_ / pool_n_) -
                      gyro_offset_;
}

void EngineRunner::RefineAtHold(const HoldSums& begin, const HoldSums& end) {
  using calibration::GyroMoments;
  const double n = static_cast<double>(end.n - begin.n);
  RefHold h;
  h.t_begin_s = begin.t_s;
  h.t_end_s = end.t_s;
  h.samples = end.n - begin.n;
  double mean[5], var[5], scatter[5];
  for (int i = 0; i < 5; ++i) {
    const double s1 = end.raw_sum[i] - begin.raw_sum[i];
    const double s2 = end.raw_sq[i] - begin.raw_sq[i];
    mean[i] = s1 / n;
    scatter[i] = std::max(0.0, s2 - s1 * mean[i]);  // Σ (x − mean)²
    var[i] = scatter[i] / std::max(1.0, n - 1.0);
  }
  // Effective samples from the lag-1 autocorrelation, as FindHolds (Hold: an AR(1)
  // approximation): Σ (x_i − mean)(x_{i−1} − mean) / Σ (x − mean)², expanded exactly (the hold's
  // first reading, the reference, can be mV from the mean: the lagged sum is not the window's).
  auto effective = [&](int lag, int ch) {
    const double s1 = end.raw_sum[ch] - begin.raw_sum[ch];
    const double sp = end.raw_prev_sum[lag] - begin.raw_prev_sum[lag];
    const double lagged =
        end.raw_lag[lag] - begin.raw_lag[lag] - mean[ch] * (s1 + sp) + n * mean[ch] * mean[ch];
    const double rho = std::clamp(scatter[ch] > 0.0 ? lagged / scatter[ch] : 0.0, 0.0, 0.999);
    return std::max(1.0, n * (1.0 - rho) / (1.0 + rho));
  };
  h.mean_gyro = hold_ref_[0] + mean[0];
  h.var_gyro = var[0];
  h.mean_accel[0] = Vec2(hold_ref_[1] + mean[1], hold_ref_[2] + mean[2]);
  h.mean_accel[1] = Vec2(hold_ref_[3] + mean[3], hold_ref_[4] + mean[4]);
  h.var_accel[0] = Vec2(var[1], var[2]);
  h.var_accel[1] = Vec2(var[3], var[4]);
  h.accel_effective_samples = effective(0, 1);
  h.gyro_effective_samples = effective(1, 0);
  // Moments of (raw − stored offset) over [a, b] from the cumulative integrals.
  auto moments = [&](const HoldSums& a, const HoldSums& b, bool usable) {
    GyroMoments m;
    m.t_begin_s = a.t_s;
    m.t_end_s = b.t_s;
    m.m0 = b.c0 - a.c0;
    m.m1 = b.c1 - a.c1 - (a.t_s - t0_s_) * m.m0;
    m.usable = usable;
    return m;
  };
  const GyroMoments this_hold = moments(begin, end, true);
  if (have_last_hold_) {
    calibration::GyroStep step = calibration::MakeGyroStep(
        last_hold_moments_, moments(last_hold_end_, begin, !gap_since_hold_), this_hold);
    step.raw_integral += PriorGyroOffset() * step.weight_integral_s;  // back to raw units
    ref_steps_.push_back(step);
  }
  ref_holds_.push_back(h);
  if (ref_holds_.size() > static_cast<size_t>(options_.refinement_max_holds)) {
    ref_holds_.erase(ref_holds_.begin());
    ref_steps_.erase(ref_steps_.begin());
  }
  last_hold_moments_ = this_hold;
  last_hold_end_ = end;
  have_last_hold_ = true;
  gap_since_hold_ = false;
  if (ref_holds_.size() < static_cast<size_t>(std::max(2, options_.refinement.min_holds))) return;

  calibration::SessionRefinementInput in;
  for (const RefHold& rh : ref_holds_) in.holds.push_back(ToHold(rh));
  in.steps = ref_steps_;
  calibration::SessionRefinementOptions ro = options_.refinement;
  ro.adc_lsb = adc_lsb_;
  auto refined = calibration::RefineSession(in, prior_, ro);
  if (!refined.ok() || !refined->summary.accepted) return;
  // Material change: some parameter outside refinement_min_change_sigmas of its posterior sd
  // around the value in force (the first accepted solution always is one).
  bool material = !last_refinement_;
  if (!material) {
    for (const calibration::RefinedParameter& p : refined->parameters) {
      const auto old =
          std::find_if(last_refinement_->parameters.begin(), last_refinement_->parameters.end(),
                       [&](const calibration::RefinedParameter& q) { return q.name == p.name; });
      if (old == last_refinement_->parameters.end() ||
          std::abs(p.refined - old->refined) >
              options_.refinement_min_change_sigmas * p.posterior_sigma) {
        material = true;
        break;
      }
    }
  }
  if (material) ApplyCalibration(std::move(refined).value(), in.holds.back());
}

void EngineRunner::ApplyCalibration(calibration::SessionRefinementResult refined,
                                    const calibration::Hold& hold) {
  auto conv = SensorConverter::Create(refined.calibration, units_, channels_);
  if (!conv.ok()) return;  // RefineSession validated it; keep the one in force otherwise
  // The hold's mean specific forces through the old and the new conversion: the angle and the
  // static residues are re-based on the new one at once (the next hold would do it anyway).
  auto hold_m = [&](const SensorConverter& cv, Vec2* d) {
    const Vec2 f1 = cv.SpecificForceInA1(0, hold.mean_accel[0]);
    const Vec2 f2 = cv.SpecificForceInA1(1, hold.mean_accel[1]);
    *d = f2 - f1;
    return Vec2(0.5 * (f1 + f2));
  };
  Vec2 d_old, d_new;
  const Vec2 m_old = hold_m(*conv_, &d_old);
  const Vec2 m_new = hold_m(*conv, &d_new);
  const double dpsi = std::atan2(m_new.x(), m_new.y()) - std::atan2(m_old.x(), m_old.y());
  psi_ += dpsi;
  psi_raw_ += dpsi;
  anchor_psi_rad_ += dpsi;
  // The samples in the delay line are not yet aligned: convert them anew (their raw readings
  // through the old calibration).
  for (Converted& c : delay_) {
    const std::array<double, 5> raw = RawOf(c);
    c.omega = conv->OmegaRadPerS(raw[0], c.t_s) - gyro_offset_;
    c.f1 = conv->SpecificForceInA1(0, Vec2(raw[1], raw[2]));
    c.f2 = conv->SpecificForceInA1(1, Vec2(raw[3], raw[4]));
  }
  const Calibration& old = calibration_in_force();
  const double old_scale = old.gyro->sensitivity_per_rad_s;
  const Mat2 old_sensitivity[2] = {old.accelerometers[0]->sensitivity_per_g,
                                   old.accelerometers[1]->sensitivity_per_g};
  const double old_delta = old.accelerometers[1]->delta_rad;
  conv_ = *conv;
  last_refinement_ =
      std::make_unique<const calibration::SessionRefinementResult>(std::move(refined));
  last_refinement_cbor_ = RefinementToCbor(*last_refinement_);
  calibration_noise_ = CalibrationNoiseOf();
  const Calibration& in_force = last_refinement_->calibration;
  if (in_force.accelerometers[1]) delta_rad_ = in_force.accelerometers[1]->delta_rad;
  d_correction_ = d_new;
  m_correction_ = m_new - gravity_mps2_ * m_new.normalized();
  const double ratio = old_scale / in_force.gyro->sensitivity_per_rad_s;
  omega_raw_var_ *= ratio * ratio;
  UpdateOmegaCorrection();
  // How much the change moves the distances, relatively: the accelerometers' sensitivities
  // scale d and s, the gyro's scale enters omega² twice, delta turns l (positioning-math.md §3).
  double change = std::abs(ratio - 1.0) * 2.0;
  for (int k = 0; k < 2; ++k) {
    const Mat2& s_old = old_sensitivity[k];
    const Mat2& s_new = in_force.accelerometers[k]->sensitivity_per_g;
    change = std::max(change, (s_new - s_old).norm() / s_old.norm());
  }
  change = std::max(change, std::abs(in_force.accelerometers[1]->delta_rad - old_delta));
  for (Slot& slot : slots_) {
    if (slot.rls) {
      slot.rls->Discount(change > options_.refinement_rls_tolerance
                             ? options_.refinement_rls_tolerance / change
                             : 1.0);
    }
    // Not the seed's EKF: with its fixed white-jerk Q (ekf_seed.h) any re-opening lets it
    // re-converge short by the errors-in-variables ratio (thesis seed 2, true calibration: 0.7 %
    // short without, 1.6 % with a factor of 2, 8 % with 0.5 % of the distance on every change).
    if (slot.ekf_aug) {
      slot.ekf_aug->ShiftGravityAngle(dpsi);
      if (change >= options_.refinement_reopen_min_change) {
        slot.ekf_aug->InflateDistances(options_.refinement_reopen_factor * change);
      }
    }
  }
  ++calibration_updates_;
}

void EngineRunner::ProcessRawForRls(const Converted& c) {
  // psi at the raw sample's own time (batch-ls: gravity per raw sample, then smoothed).
  // With the static holds' corrections as on the smoothed path (ProcessRaw, HoldStep): the
  // pooled gyro offset residue, the accelerometers' static residue, the re-anchored angle.
  const double w = c.omega - omega_correction_;
  if (have_prev_raw_) psi_raw_ += 0.5 * (w + prev_raw_omega_) * (c.t_s - prev_raw_t_);
  have_prev_raw_ = true;
  prev_raw_omega_ = w;
  prev_raw_t_ = c.t_s;
  const Vec2 g(gravity_mps2_ * std::sin(psi_raw_), gravity_mps2_ * std::cos(psi_raw_));
  const Vec2 d = c.f2 - c.f1 - d_correction_;
  const Vec2 m = 0.5 * (c.f1 + c.f2) - m_correction_ - g;
  const double in[5] = {d.x(), d.y(), m.x(), m.y(), w * w - omega_raw_var_};
  double out[5];
  bool ready = true;
  for (int i = 0; i < 5; ++i) {
    out[i] = 0.0;
    ready = rls_sg_[i].PushValue(in[i], &out[i]) && ready;  // no derivative needed
  }
  // Same window as sg_: these outputs refer to the same delayed sample as sg_'s next output.
  for (int i = 0; i < 5; ++i) rls_latest_[i] = out[i];
  rls_latest_ready_ = ready;
}

void EngineRunner::RlsStep(double omega_smoothed, double t_s) {
  // Called with output j + 1 of the omega smoother; completes output j (alpha by the central
  // difference, §3 via batch-ls) and shifts.
  if (rls_outputs_ >= 2) {
    rls_cur_.alpha_rad_s2 = (omega_smoothed - rls_prev_omega_) / (t_s - rls_prev_t_);
    const double thr = options_.convergence.dynamic_omega_rad_s;
    rls_cur_.is_static = std::abs(rls_cur_omega_) < thr && std::abs(rls_cur_.alpha_rad_s2) < thr;
    ProcessRls(rls_cur_);
  }
  rls_prev_omega_ = rls_cur_omega_;
  rls_prev_t_ = rls_cur_t_;
  rls_cur_omega_ = omega_smoothed;
  rls_cur_t_ = t_s;
  rls_cur_.d_mps2 = Vec2(rls_latest_[0], rls_latest_[1]);
  rls_cur_.s_minus_g_mps2 = Vec2(rls_latest_[2], rls_latest_[3]);
  rls_cur_.omega_sq_rad2_s2 = rls_latest_[4];
  ++rls_outputs_;
}

void EngineRunner::ProcessRls(const RlsSample& s) {
  if (awaiting_hold_) return;  // its gravity angle is lost until the next hold
  if (!engine_started_) {
    rls_alpha_n_ += 1.0;
    rls_alpha_sum_ += s.alpha_rad_s2;
    rls_alpha_sum_sq_ += s.alpha_rad_s2 * s.alpha_rad_s2;
    return;
  }
  for (Slot& slot : slots_) {
    if (slot.kind != EngineKind::kRls) continue;
    if (!slot.rls) {
      RlsEngineOptions o = options_.rls;
      // Batch-means blocks of two smoother windows (rls_engine.h).
      o.tau_block_samples =
          std::max(2, 2 * static_cast<int>(std::lround(options_.sg_window_s / dt_s_)));
      if (rls_alpha_n_ > 1.0) {
        const double mean = rls_alpha_sum_ / rls_alpha_n_;
        o.alpha_noise_variance = std::max(0.0, rls_alpha_sum_sq_ / rls_alpha_n_ - mean * mean);
      }
      auto e = RlsEngine::Create(o);
      if (!e.ok()) return;
      slot.rls = std::move(e).value();
    }
    slot.rls->Push(s);
  }
}

void EngineRunner::ProcessAligned(const EngineSample& s) {
  ++aligned_count_;
  if (!engine_started_) {
    ++static_aligned_n_;
    const double n = static_cast<double>(static_aligned_n_);
    const Vec5 y = EkfSeed::Observe(s, gravity_mps2_);
    const Vec5 dy = y - static_mean_;
    static_mean_ += dy / n;
    static_scatter_.noalias() += dy * (y - static_mean_).transpose();
    const double da = s.alpha_rad_s2 - static_alpha_mean_;
    static_alpha_mean_ += da / n;
    static_alpha_scatter_ += da * (s.alpha_rad_s2 - static_alpha_mean_);
    const double dw = s.omega_rad_s - static_omega_mean_;
    static_omega_mean_ += dw / n;
    static_omega_scatter_ += dw * (s.omega_rad_s - static_omega_mean_);
    // The aligned samples of the static block end m samples before its last raw sample.
    if (static_cast<size_t>(static_aligned_n_) + sg_->window_length() - 1 < static_needed_) {
      return;
    }
    // §5's R: the channels' covariance with the means removed (n − 1), as
    // EkfSeed::StaticMeasurementCovariance; symmetrised (the running scatter is not exactly).
    r_ = static_aligned_n_ > 1
             ? Mat5(0.5 * (static_scatter_ + static_scatter_.transpose()) / (n - 1.0))
             : Mat5::Zero();
    // Plus the ADC step's variance (QuantisationVariance), which the motion adds to the noise
    // whatever the static scatter caught of it: a sensor quieter than its step reads one code at
    // rest, gives R ≈ 0 there, and the EKFs lock onto their first linearisation (thesis seed 24
    // simulated without noise: ekf-aug −95 %, rts −94 %, seed EKF −92 %). In motion the error
    // is σ² + LSB²/12 (uniform quantisation error, independent of the noise, once the signal
    // sweeps the codes); the static scatter is ≈ 0 for σ ≪ LSB and σ² + LSB²/12 for σ ≳ LSB/2,
    // so the sum is never under the motion's error and over by at most LSB²/12 (the thesis' σ ≈
    // 0.26 LSB: scatter 0.05–0.15 LSB² against 0.15 in motion). The maximum of the two instead
    // stays under (and let ekf-aug diverge on slow seed 7, perturbed calibration: 1.2 → 1600 %).
    const Vec5 q = QuantisationVariance(prior_, adc_lsb_, gravity_mps2_);
    for (int i = 0; i < 5; ++i) r_(i, i) += q[i];
    // The smoothed alpha's noise variance (errors in variables of the EKFs' warm start).
    const double alpha_var = static_aligned_n_ > 1 ? std::max(0.0, static_alpha_scatter_ / n) : 0.0;
    // The holds' stillness threshold: at least 5 sd of the smoothed omega at rest
    // (EngineRunOptions::hold_strict_rad_s).
    hold_threshold_rad_s_ = std::max(options_.hold_strict_rad_s,
                                     5.0 * std::sqrt(std::max(0.0, static_omega_scatter_ / n)));
    for (Slot& slot : slots_) {
      if (slot.kind == EngineKind::kEkf) {
        auto e = CreateFilter<EkfSeed>(options_.ekf, r_, gravity_mps2_, alpha_var);
        if (e.ok()) slot.ekf = std::move(e).value();
      } else if (slot.kind == EngineKind::kEkfAugmented) {
        auto e = CreateFilter<EkfAugmented>(options_.ekf_aug, r_, gravity_mps2_, alpha_var);
        if (e.ok()) slot.ekf_aug = std::move(e).value();
      }
    }
    engine_started_ = true;
    SetPhase(ConvergenceState::kInsufficientExcitation);
    last_t_s_ = s.t_s;
    return;
  }
  if (awaiting_hold_) return;  // a long gap: psi unknown until the next hold (HoldStep)
  if (reanchor_engines_) {
    for (Slot& slot : slots_) {
      if (slot.ekf) slot.ekf->Reanchor(s);
      if (slot.ekf_aug) slot.ekf_aug->Reanchor(s);
      slot.monitor->RestartInnovations();
    }
    reanchor_engines_ = false;
  }
  if (observer_) observer_(s);
  last_sample_ = s;
  double dt = s.t_s - last_t_s_;
  last_t_s_ = s.t_s;
  // Across a gap the monitor (excitation integrals) counts one period, not the missing time.
  if (dt > options_.gap_factor * dt_s_) dt = dt_s_;
  ++engine_samples_;
  const bool estimate_now = engine_samples_ % options_.estimate_every == 0;
  // The jump test (convergence.h) waits for the session's first refined calibration: until
  // then the stored calibration's errors leave residuals that follow the motion as a moved
  // sensor's do, and the test cannot tell them apart (measured, thesis seeds 1-6, perturbed
  // calibration, ekf-aug: all four false alarms came 0.4-4 s before the first calibration
  // update, none after one). Without refinement (refine_calibration false: the calibration is
  // trusted) it runs from the start. Where the holds never allow a refinement, it never runs.
  const bool jump_armed = !options_.refine_calibration || calibration_updates_ > 0;
  for (Slot& slot : slots_) {
    EkfStepInfo step;
    step.nis = -1.0;
    bool has_score = false;
    if (slot.analytic) {
      slot.analytic->Push(s);
    } else if (slot.ekf) {
      step = slot.ekf->Push(s);
      has_score = true;
    } else if (slot.ekf_aug) {
      step = slot.ekf_aug->Push(s);
      has_score = true;
    }
    const bool use = options_.detect_slips && has_score;
    const bool jump = use && jump_armed;
    const bool fired =
        slot.monitor->PushSample(s, dt, use ? step.nis : -1.0, jump ? &step.score_l : nullptr,
                                 jump ? &step.information_l : nullptr);
    if (fired && options_.detect_slips) {
      if (slot.ekf) slot.ekf->ReopenDistances(options_.reopen_sigma_m);
      if (slot.ekf_aug) slot.ekf_aug->ReopenDistances(options_.reopen_sigma_m);
    }
    if (estimate_now) {
      if (slot.has_engine()) slot.last_estimate = slot.Estimate();
      slot.monitor->Update(s.t_s, slot.last_estimate);
    }
  }
  if (estimate_now) ++estimates_;
}

namespace {
// The analytic engine's pair rules at work (analytic_engine.h), for the result's message.
std::string PairCounts(const AnalyticEngineSummary& a) {
  return fmt::format("pairs {}/{} (skipped: {} slow, {} close rates, {} small u, {} by the solver)",
                     a.pairs_accepted, a.pairs_tried, a.skipped_small_omega,
                     a.skipped_small_omega2_difference, a.skipped_small_u, a.skipped_solver);
}

// Why an EKF has no estimate yet: its distances wait for the warm start (ekf_seed.h).
std::string WarmStartNeeds(const EkfWarmStartOptions& w) {
  return fmt::format(
      "the EKF's warm start needs E >= {:.3g}, or {:.3g} s of motion with E >= {:.3g}",
      w.excitation, w.min_motion_s, w.min_motion_excitation);
}
}  // namespace

Result<EngineRunResult> EngineRunner::Finish(size_t engine) {
  if (engine >= slots_.size()) return InvalidArgument("engine: no such engine in this runner");
  Slot& slot = slots_[engine];
  const EngineKind kind = slot.kind;
  const ConvergenceMonitor& monitor = *slot.monitor;
  if (!anchored_) {
    return FailedPrecondition(
        fmt::format("{}: no initial static period of {} s found (state waiting_for_static)",
                    EngineKindName(kind), options_.initial_static_s));
  }
  if (!engine_started_ || !slot.has_engine()) {
    return FailedPrecondition(
        fmt::format("{}: the recording ends during the alignment", EngineKindName(kind)));
  }
  const EngineEstimate e = slot.Estimate();
  if (!e.valid) {
    std::string why;
    if (slot.analytic) why = "; " + PairCounts(slot.analytic->summary());
    if (slot.ekf) why = "; " + WarmStartNeeds(options_.ekf.warm_start);
    if (slot.ekf_aug) why = "; " + WarmStartNeeds(options_.ekf_aug.warm_start);
    return FailedPrecondition(fmt::format("{}: no estimate (insufficient excitation: E = {:.3g}{})",
                                          EngineKindName(kind), monitor.excitation(), why));
  }
  EngineRunResult out;
  PositioningResult& r = out.result;
  r.method = EngineKindName(kind);
  FillResult(e, &r);
  r.delta_rad = delta_rad_.value_or(0.0);
  r.converged = monitor.state() == ConvergenceState::kConverged;
  if (r.converged) r.converged_after_s = monitor.converged_since_s();
  EngineRunSummary& m = out.summary;
  m.samples = raw_count_;
  m.estimates = estimates_;
  m.gyro_offset_rad_s = gyro_offset_;
  m.excitation = monitor.excitation();
  m.motion_time_s = monitor.motion_time_s();
  m.slips_detected = monitor.slips_detected();
  m.holds_used = holds_used_;
  m.calibration_updates = calibration_updates_;
  if (last_refinement_) m.refinement = *last_refinement_;
  m.state = monitor.state();
  m.last_nis_mean = monitor.last_nis_mean();
  m.r = r_;
  r.extra["state"] = ConvergenceStateName(m.state);
  r.extra["excitation"] = m.excitation;
  r.extra["motion_time_s"] = m.motion_time_s;
  r.extra["slips_detected"] = m.slips_detected;
  if (options_.refine_calibration) {
    // How many refined calibrations went into force (0: the stored one throughout); what moved
    // is summary.refinement (accelpos solve prints its report before the result, the service
    // streams each update).
    r.extra["calibration_updates"] = calibration_updates_;
  }
  m.message =
      fmt::format("{} samples, {} estimates, state {}, E = {:.1f}, motion {:.1f} s", m.samples,
                  m.estimates, ConvergenceStateName(m.state), m.excitation, m.motion_time_s);
  if (slot.ekf || slot.ekf_aug) {
    m.message += fmt::format(
        ", NIS mean {:.2f} (threshold {:.2f}), jump T {:.1f} (threshold {:.1f}), slips {}",
        m.last_nis_mean, monitor.nis_threshold(), monitor.last_jump_statistic(),
        monitor.jump_threshold(), m.slips_detected);
  }
  if (options_.refine_calibration) {
    m.message += fmt::format(", calibration refined {} times", calibration_updates_);
  }
  if (slot.analytic) {
    m.message += ", " + PairCounts(slot.analytic->summary());
  }
  return out;
}

Result<EngineRunResult> RunEngineOnRecording(const Recording& recording,
                                             const Calibration& calibration, EngineKind kind,
                                             const EngineRunOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  ACCELPOS_ASSIGN_OR_RETURN(
      auto runner,
      EngineRunner::Create(calibration, recording.header.units, recording.header.channels,
                           time_base.median_dt_s, kind, options));
  ACCELPOS_RETURN_IF_ERROR(runner->PushSamples(recording.samples.data(), recording.samples.size()));
  return runner->Finish();
}

namespace {
// "RUN" v5: O(1) alignment statistics; the rls path's hold corrections; long gaps; in-session
// refinement (the raw delay line, the raw hold sums and pool, the refinement's holds).
// v6: several engines behind one front end (the engines' count and kinds, then each one's).
// v7: the anchor angle of the calibration noise (EngineRunOptions::calibration_noise) and the
// engine sample's calibration variance.
constexpr std::uint32_t kRunnerTag = 0x52554e07;

void SaveEngineSample(ArchiveWriter* w, const EngineSample& s) {
  for (double v : {s.t_s, s.omega_rad_s, s.alpha_rad_s2, s.omega_gyro_rad_s, s.psi_rad}) w->F64(v);
  w->Matrix(s.f1_in_a1);
  w->Matrix(s.f2_in_a1);
  w->Bool(s.is_static);
  w->Matrix(s.calibration_variance);
}
Status LoadEngineSample(ArchiveReader* r, EngineSample* s) {
  for (double* v :
       {&s->t_s, &s->omega_rad_s, &s->alpha_rad_s2, &s->omega_gyro_rad_s, &s->psi_rad}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "engine sample"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&s->f1_in_a1, "engine sample f1"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&s->f2_in_a1, "engine sample f2"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&s->is_static, "engine sample static"));
  return r->Matrix(&s->calibration_variance, "engine sample calibration variance");
}
}  // namespace

void EngineRunner::Save(ArchiveWriter* w) const {
  w->Tag(kRunnerTag);
  w->I64(static_cast<std::int64_t>(slots_.size()));
  for (const Slot& slot : slots_) w->I64(static_cast<std::int64_t>(slot.kind));
  w->Bool(anchored_);
  w->I64(static_cast<std::int64_t>(static_raw_.size()));
  for (const StaticRaw& s : static_raw_) {
    w->F64(s.t_s);
    const float v[5] = {s.gyro, s.a1.x(), s.a1.y(), s.a2.x(), s.a2.y()};
    w->Floats(v, 5);
  }
  for (const Converted& c : delay_) {
    w->F64(c.t_s);
    w->F64(c.omega);
    w->Matrix(c.f1);
    w->Matrix(c.f2);
    w->F64(c.psi_bridge);
    w->F64(c.psi_raw);
  }
  w->I64(raw_count_);
  sg_->Save(w);
  w->I64(static_aligned_n_);
  w->Matrix(static_mean_);
  w->Matrix(static_scatter_);
  w->F64(static_alpha_mean_);
  w->F64(static_alpha_scatter_);
  w->F64(static_omega_mean_);
  w->F64(static_omega_scatter_);
  w->F64(hold_threshold_rad_s_);
  for (double v : {psi_, prev_omega_, prev_t_, gyro_offset_, last_t_s_, anchor_psi_rad_}) {
    w->F64(v);
  }
  w->Bool(have_prev_);
  w->Bool(engine_started_);
  for (long long v : {aligned_count_, engine_samples_, estimates_}) w->I64(v);
  SaveEngineSample(w, last_sample_);
  w->Matrix(r_);
  for (const Slot& slot : slots_) {
    const EngineEstimate& e = slot.last_estimate;
    w->Bool(e.valid);
    w->Matrix(e.l_in_a1);
    w->Matrix(e.r_in_a1);
    w->Matrix(e.cov_rl);
    w->I64(e.samples);
    slot.monitor->Save(w);
    w->Bool(slot.analytic.has_value());
    if (slot.analytic) slot.analytic->Save(w);
    w->Bool(slot.ekf.has_value());
    if (slot.ekf) slot.ekf->Save(w);
    w->Bool(slot.ekf_aug.has_value());
    if (slot.ekf_aug) slot.ekf_aug->Save(w);
    w->Bool(slot.rls.has_value());
    if (slot.rls) slot.rls->Save(w);
  }
  for (const auto& f : rls_sg_) f.Save(w);
  for (double v :
       {omega_raw_var_, psi_raw_, prev_raw_omega_, prev_raw_t_, rls_prev_omega_, rls_prev_t_,
        rls_cur_omega_, rls_cur_t_, rls_alpha_n_, rls_alpha_sum_, rls_alpha_sum_sq_}) {
    w->F64(v);
  }
  w->Bool(have_prev_raw_);
  w->I64(rls_outputs_);
  w->F64(rls_cur_.omega_sq_rad2_s2);
  w->F64(rls_cur_.alpha_rad_s2);
  w->Matrix(rls_cur_.d_mps2);
  w->Matrix(rls_cur_.s_minus_g_mps2);
  w->Bool(rls_cur_.is_static);
  w->Doubles(rls_latest_, 5);
  w->Bool(rls_latest_ready_);
  w->I64(holds_used_);
  for (const Vec2* v : {&d_correction_, &m_correction_}) w->Matrix(*v);
  for (double v : {pool_n_, pool_sum_raw_, pool_sum_t_, omega_correction_}) w->F64(v);
  SaveHoldSums(w, hold_);
  SaveHoldSums(w, hold_start_);
  for (const HoldSums& h : hold_snap_) SaveHoldSums(w, h);
  w->Doubles(hold_ref_.data(), hold_ref_.size());
  w->Doubles(hold_prev_.data(), hold_prev_.size());
  for (double v : {psi_bridge_, bridge_prev_t_, bridge_prev_omega_, last_output_psi_bridge_}) {
    w->F64(v);
  }
  w->Bool(have_bridge_prev_);
  w->Bool(stretch_start_);
  w->Bool(awaiting_hold_);
  w->Bool(reanchor_engines_);
  SaveRefinement(w);
}

Status EngineRunner::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(kRunnerTag, "engine runner"));
  std::int64_t n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "engine count"));
  if (n != static_cast<std::int64_t>(slots_.size())) {
    return DataLoss("checkpoint: the engine list differs from the session's configuration");
  }
  for (const Slot& slot : slots_) {
    std::int64_t kind = 0;
    ACCELPOS_RETURN_IF_ERROR(r->I64(&kind, "engine kind"));
    if (kind != static_cast<std::int64_t>(slot.kind)) {
      return DataLoss("checkpoint: the engine differs from the session's configuration");
    }
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&anchored_, "anchored"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "static buffer size"));
  if (n < 0 || static_cast<size_t>(n) > static_needed_) {
    return DataLoss("checkpoint: static buffer larger than the configuration allows");
  }
  static_raw_.clear();
  if (!anchored_) static_raw_.reserve(static_needed_);
  for (std::int64_t i = 0; i < n; ++i) {
    StaticRaw s;
    float v[5];
    ACCELPOS_RETURN_IF_ERROR(r->F64(&s.t_s, "static buffer"));
    ACCELPOS_RETURN_IF_ERROR(r->Floats(v, 5, "static buffer"));
    s.gyro = v[0];
    s.a1 = Eigen::Vector2f(v[1], v[2]);
    s.a2 = Eigen::Vector2f(v[3], v[4]);
    static_raw_.push_back(s);
  }
  for (Converted& c : delay_) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(&c.t_s, "delay line"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&c.omega, "delay line"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&c.f1, "delay line"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&c.f2, "delay line"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&c.psi_bridge, "delay line"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&c.psi_raw, "delay line"));
  }
  std::int64_t raw_count = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&raw_count, "raw count"));
  raw_count_ = raw_count;
  ACCELPOS_RETURN_IF_ERROR(sg_->Load(r));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "aligned static count"));
  if (n < 0 || static_cast<size_t>(n) > static_needed_) {
    return DataLoss("checkpoint: aligned static count too large");
  }
  static_aligned_n_ = n;
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&static_mean_, "aligned static mean"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&static_scatter_, "aligned static scatter"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&static_alpha_mean_, "aligned static alpha"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&static_alpha_scatter_, "aligned static alpha"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&static_omega_mean_, "aligned static omega"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&static_omega_scatter_, "aligned static omega"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&hold_threshold_rad_s_, "hold threshold"));
  for (double* v : {&psi_, &prev_omega_, &prev_t_, &gyro_offset_, &last_t_s_, &anchor_psi_rad_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "runner state"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_prev_, "runner have_prev"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&engine_started_, "runner engine_started"));
  for (long long* v : {&aligned_count_, &engine_samples_, &estimates_}) {
    std::int64_t x = 0;
    ACCELPOS_RETURN_IF_ERROR(r->I64(&x, "runner counters"));
    *v = x;
  }
  ACCELPOS_RETURN_IF_ERROR(LoadEngineSample(r, &last_sample_));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&r_, "runner R"));
  for (Slot& slot : slots_) ACCELPOS_RETURN_IF_ERROR(LoadSlot(r, &slot));
  for (auto& f : rls_sg_) ACCELPOS_RETURN_IF_ERROR(f.Load(r));
  for (double* v :
       {&omega_raw_var_, &psi_raw_, &prev_raw_omega_, &prev_raw_t_, &rls_prev_omega_, &rls_prev_t_,
        &rls_cur_omega_, &rls_cur_t_, &rls_alpha_n_, &rls_alpha_sum_, &rls_alpha_sum_sq_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "rls front end"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_prev_raw_, "rls front end"));
  std::int64_t outputs = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&outputs, "rls outputs"));
  rls_outputs_ = outputs;
  ACCELPOS_RETURN_IF_ERROR(r->F64(&rls_cur_.omega_sq_rad2_s2, "rls sample"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&rls_cur_.alpha_rad_s2, "rls sample"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&rls_cur_.d_mps2, "rls sample"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&rls_cur_.s_minus_g_mps2, "rls sample"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&rls_cur_.is_static, "rls sample"));
  ACCELPOS_RETURN_IF_ERROR(r->Doubles(rls_latest_, 5, "rls latest"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&rls_latest_ready_, "rls latest ready"));
  std::int64_t holds_used = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&holds_used, "holds used"));
  holds_used_ = static_cast<int>(holds_used);
  for (Vec2* v : {&d_correction_, &m_correction_}) {
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(v, "hold re-anchoring"));
  }
  for (double* v : {&pool_n_, &pool_sum_raw_, &pool_sum_t_, &omega_correction_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "hold re-anchoring"));
  }
  ACCELPOS_RETURN_IF_ERROR(LoadHoldSums(r, &hold_));
  ACCELPOS_RETURN_IF_ERROR(LoadHoldSums(r, &hold_start_));
  for (HoldSums& h : hold_snap_) ACCELPOS_RETURN_IF_ERROR(LoadHoldSums(r, &h));
  ACCELPOS_RETURN_IF_ERROR(r->Doubles(hold_ref_.data(), hold_ref_.size(), "hold reference"));
  ACCELPOS_RETURN_IF_ERROR(r->Doubles(hold_prev_.data(), hold_prev_.size(), "hold reference"));
  for (double* v : {&psi_bridge_, &bridge_prev_t_, &bridge_prev_omega_, &last_output_psi_bridge_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "gap bridge"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_bridge_prev_, "gap bridge"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&stretch_start_, "gap bridge"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&awaiting_hold_, "long gap"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&reanchor_engines_, "long gap"));
  ACCELPOS_RETURN_IF_ERROR(LoadRefinement(r));
  calibration_noise_ = CalibrationNoiseOf();  // of the calibration in force, as ApplyCalibration
  return Status::Ok();
}

Status EngineRunner::LoadSlot(ArchiveReader* r, Slot* slot) const {
  EngineEstimate& e = slot->last_estimate;
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&e.valid, "last estimate"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&e.l_in_a1, "last estimate"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&e.r_in_a1, "last estimate"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&e.cov_rl, "last estimate"));
  std::int64_t est_samples = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&est_samples, "last estimate"));
  e.samples = est_samples;
  ACCELPOS_RETURN_IF_ERROR(slot->monitor->Load(r));
  bool has = false;
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&has, "analytic present"));
  if (has != slot->analytic.has_value()) return DataLoss("checkpoint: analytic engine mismatch");
  if (slot->analytic) ACCELPOS_RETURN_IF_ERROR(slot->analytic->Load(r));
  // The filters a checkpoint holds are the ones this slot's kind creates: anything else is not
  // this session's.
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&has, "ekf present"));
  slot->ekf.reset();
  if (has) {
    if (slot->kind != EngineKind::kEkf) return DataLoss("checkpoint: ekf engine mismatch");
    // The warm start's alpha variance is part of the saved filter state.
    ACCELPOS_ASSIGN_OR_RETURN(EkfSeed f,
                              CreateFilter<EkfSeed>(options_.ekf, r_, gravity_mps2_,
                                                    options_.ekf.warm_start.alpha_noise_variance));
    ACCELPOS_RETURN_IF_ERROR(f.Load(r));
    slot->ekf = std::move(f);
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&has, "ekf-aug present"));
  slot->ekf_aug.reset();
  if (has) {
    if (slot->kind != EngineKind::kEkfAugmented) {
      return DataLoss("checkpoint: ekf-aug engine mismatch");
    }
    ACCELPOS_ASSIGN_OR_RETURN(
        EkfAugmented f,
        CreateFilter<EkfAugmented>(options_.ekf_aug, r_, gravity_mps2_,
                                   options_.ekf_aug.warm_start.alpha_noise_variance));
    ACCELPOS_RETURN_IF_ERROR(f.Load(r));
    slot->ekf_aug = std::move(f);
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&has, "rls present"));
  slot->rls.reset();
  if (has) {
    if (slot->kind != EngineKind::kRls) return DataLoss("checkpoint: rls engine mismatch");
    ACCELPOS_ASSIGN_OR_RETURN(RlsEngine f, RlsEngine::Create(options_.rls));
    ACCELPOS_RETURN_IF_ERROR(f.Load(r));
    slot->rls = std::move(f);
  }
  return Status::Ok();
}

void EngineRunner::SaveHoldSums(ArchiveWriter* w, const HoldSums& h) {
  w->I64(h.n);
  w->Matrix(h.m);
  w->Matrix(h.d);
  for (double v : {h.psi, h.w, h.psi_raw, h.c0, h.c1, h.t_s}) w->F64(v);
  for (const auto* a : {&h.raw_sum, &h.raw_sq}) {
    for (double v : *a) w->F64(v);
  }
  for (const auto* a : {&h.raw_lag, &h.raw_prev_sum}) {
    for (double v : *a) w->F64(v);
  }
}

Status EngineRunner::LoadHoldSums(ArchiveReader* r, HoldSums* h) {
  std::int64_t n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "hold sums"));
  h->n = n;
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&h->m, "hold sums"));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&h->d, "hold sums"));
  for (double* v : {&h->psi, &h->w, &h->psi_raw, &h->c0, &h->c1, &h->t_s}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "hold sums"));
  }
  for (auto* a : {&h->raw_sum, &h->raw_sq}) {
    for (double& v : *a) ACCELPOS_RETURN_IF_ERROR(r->F64(&v, "hold sums"));
  }
  for (auto* a : {&h->raw_lag, &h->raw_prev_sum}) {
    for (double& v : *a) ACCELPOS_RETURN_IF_ERROR(r->F64(&v, "hold sums"));
  }
  return Status::Ok();
}

namespace {
// The refinement's holds and steps: the fields RefineSession reads.
void SaveStep(ArchiveWriter* w, const calibration::GyroStep& s) {
  for (double v : {s.t_begin_s, s.t_end_s, s.raw_integral, s.weight_integral_s, s.time_moment_s2,
                   s.weight_sq_integral_s}) {
    w->F64(v);
  }
  w->Bool(s.usable);
}
Status LoadStep(ArchiveReader* r, calibration::GyroStep* s) {
  for (double* v : {&s->t_begin_s, &s->t_end_s, &s->raw_integral, &s->weight_integral_s,
                    &s->time_moment_s2, &s->weight_sq_integral_s}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "refinement step"));
  }
  return r->Bool(&s->usable, "refinement step");
}
// The refinement in force, as CBOR (exact doubles): the calibration and the report.
std::string RefinementToCbor(const calibration::SessionRefinementResult& x) {
  nlohmann::json j = x.ReportJson();
  j["calibration"] = CalibrationToJsonValue(x.calibration);
  j["psi_rad"] = x.psi_rad;
  const std::vector<std::uint8_t> bytes = nlohmann::json::to_cbor(j);
  return {bytes.begin(), bytes.end()};
}
Result<calibration::SessionRefinementResult> RefinementFromCbor(const std::string& blob) {
  const nlohmann::json j = nlohmann::json::from_cbor(blob, true, false);
  if (j.is_discarded() || !j.contains("refinement") || !j.contains("calibration")) {
    return DataLoss("checkpoint: the refinement in force is unreadable");
  }
  calibration::SessionRefinementResult x;
  ACCELPOS_ASSIGN_OR_RETURN(x.calibration, CalibrationFromJson(j["calibration"]));
  try {
    const nlohmann::json& f = j["refinement"];
    calibration::SessionRefinementSummary& s = x.summary;
    s.accepted = f.at("accepted").get<bool>();
    s.converged = f.at("converged").get<bool>();
    s.holds = f.at("holds").get<int>();
    s.steps_used = f.at("steps_used").get<int>();
    s.hold_angle_spread_rad = f.at("hold_angle_spread_rad").get<double>();
    s.max_step_rad = f.at("max_step_rad").get<double>();
    s.iterations = f.at("iterations").get<int>();
    s.residual_rms = f.at("residual_rms").get<double>();
    s.residual_rms_accel = f.at("residual_rms_accel").get<double>();
    s.residual_rms_steps = f.at("residual_rms_steps").get<double>();
    s.residual_rms_gyro_means = f.at("residual_rms_gyro_means").get<double>();
    s.chi2 = f.at("chi2").get<double>();
    s.dof = f.at("dof").get<int>();
    s.message = f.at("message").get<std::string>();
    s.warnings = f.at("warnings").get<std::vector<std::string>>();
    x.t_ref_s = f.at("t_ref_s").get<double>();
    for (const nlohmann::json& p : f.at("parameters")) {
      calibration::RefinedParameter q;
      q.name = p.at("name").get<std::string>();
      q.unit = p.at("unit").get<std::string>();
      q.prior = p.at("prior").get<double>();
      q.refined = p.at("refined").get<double>();
      q.prior_sigma = p.at("prior_sigma").get<double>();
      q.posterior_sigma = p.at("posterior_sigma").get<double>();
      q.prior_dominated = p.at("prior_dominated").get<bool>();
      x.parameters.push_back(q);
    }
    x.psi_rad = j.at("psi_rad").get<std::vector<double>>();
  } catch (const nlohmann::json::exception& e) {
    return DataLoss(std::string("checkpoint: the refinement in force: ") + e.what());
  }
  return x;
}
}  // namespace

void EngineRunner::SaveRefinement(ArchiveWriter* w) const {
  w->Tag(0x52454601);  // "REF" v1
  for (double v : {t0_s_, gyro_c0_, gyro_c1_, gyro_prev_t_, gyro_prev_v_}) w->F64(v);
  w->Bool(have_t0_);
  w->Bool(have_gyro_prev_);
  w->I64(static_cast<std::int64_t>(ref_holds_.size()));
  for (const RefHold& h : ref_holds_) {
    w->I64(h.samples);
    for (double v : {h.t_begin_s, h.t_end_s, h.mean_gyro, h.var_gyro, h.accel_effective_samples,
                     h.gyro_effective_samples}) {
      w->F64(v);
    }
    for (int k = 0; k < 2; ++k) {
      w->Matrix(h.mean_accel[k]);
      w->Matrix(h.var_accel[k]);
    }
  }
  w->I64(static_cast<std::int64_t>(ref_steps_.size()));
  for (const calibration::GyroStep& st : ref_steps_) SaveStep(w, st);
  for (double v : {last_hold_moments_.t_begin_s, last_hold_moments_.t_end_s, last_hold_moments_.m0,
                   last_hold_moments_.m1}) {
    w->F64(v);
  }
  w->Bool(last_hold_moments_.usable);
  SaveHoldSums(w, last_hold_end_);
  w->Bool(have_last_hold_);
  w->Bool(gap_since_hold_);
  w->I64(calibration_updates_);
  w->Bool(last_refinement_ != nullptr);
  if (last_refinement_) w->Bytes(last_refinement_cbor_);
}

Status EngineRunner::LoadRefinement(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x52454601, "refinement"));
  for (double* v : {&t0_s_, &gyro_c0_, &gyro_c1_, &gyro_prev_t_, &gyro_prev_v_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "refinement integrals"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_t0_, "refinement integrals"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_gyro_prev_, "refinement integrals"));
  const auto max_holds = static_cast<std::int64_t>(options_.refinement_max_holds);
  std::int64_t n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "refinement holds"));
  if (n < 0 || n > max_holds) return DataLoss("checkpoint: too many refinement holds");
  ref_holds_.assign(static_cast<size_t>(n), RefHold{});
  for (RefHold& h : ref_holds_) {
    std::int64_t samples = 0;
    ACCELPOS_RETURN_IF_ERROR(r->I64(&samples, "refinement hold"));
    h.samples = samples;
    for (double* v : {&h.t_begin_s, &h.t_end_s, &h.mean_gyro, &h.var_gyro,
                      &h.accel_effective_samples, &h.gyro_effective_samples}) {
      ACCELPOS_RETURN_IF_ERROR(r->F64(v, "refinement hold"));
    }
    for (int k = 0; k < 2; ++k) {
      ACCELPOS_RETURN_IF_ERROR(r->Matrix(&h.mean_accel[k], "refinement hold"));
      ACCELPOS_RETURN_IF_ERROR(r->Matrix(&h.var_accel[k], "refinement hold"));
    }
  }
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "refinement steps"));
  if (n < 0 || n > max_holds) return DataLoss("checkpoint: too many refinement steps");
  ref_steps_.assign(static_cast<size_t>(n), calibration::GyroStep{});
  for (calibration::GyroStep& st : ref_steps_) ACCELPOS_RETURN_IF_ERROR(LoadStep(r, &st));
  for (double* v : {&last_hold_moments_.t_begin_s, &last_hold_moments_.t_end_s,
                    &last_hold_moments_.m0, &last_hold_moments_.m1}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(v, "refinement last hold"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&last_hold_moments_.usable, "refinement last hold"));
  ACCELPOS_RETURN_IF_ERROR(LoadHoldSums(r, &last_hold_end_));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&have_last_hold_, "refinement last hold"));
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&gap_since_hold_, "refinement last hold"));
  std::int64_t updates = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&updates, "refinement updates"));
  calibration_updates_ = static_cast<int>(updates);
  bool has = false;
  ACCELPOS_RETURN_IF_ERROR(r->Bool(&has, "refinement in force"));
  last_refinement_.reset();
  last_refinement_cbor_.clear();
  conv_ = SensorConverter::Create(prior_, units_, channels_).value();
  delta_rad_.reset();
  if (prior_.accelerometers[1]) delta_rad_ = prior_.accelerometers[1]->delta_rad;
  if (has) {
    std::string blob;
    ACCELPOS_RETURN_IF_ERROR(r->Bytes(&blob, 1 << 20, "refinement in force"));
    ACCELPOS_ASSIGN_OR_RETURN(calibration::SessionRefinementResult x, RefinementFromCbor(blob));
    auto conv = SensorConverter::Create(x.calibration, units_, channels_);
    if (!conv.ok()) return DataLoss("checkpoint: the refined calibration does not convert");
    conv_ = *conv;
    if (x.calibration.accelerometers[1]) delta_rad_ = x.calibration.accelerometers[1]->delta_rad;
    last_refinement_ = std::make_unique<const calibration::SessionRefinementResult>(std::move(x));
    last_refinement_cbor_ = std::move(blob);  // what RefinementToCbor gave when it was saved
  }
  return Status::Ok();
}

}  // namespace accelpos::positioning
