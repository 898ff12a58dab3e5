#pragma once
// Runs streaming positioning engines over raw samples (positioning-math.md §3, §5, §12), one
// front end for all of them (SessionPipeline: a session's engines):
// raw → SI (SensorConverter), the gyro through a StreamingSavitzkyGolay (value and first
// derivative), the accelerometers and the raw gyro delayed by the smoother's latency m so
// that every EngineSample refers to one instant, psi = psi0 + ∫ omega_smoothed dt (trapezoid)
// anchored at the initial static period, which also gives R (the static covariance of the
// five EKF channels) and a fresh gyro offset (its mean, §6 "static detector").
//
// The recording must start with `initial_static_s` of static data (every scenario does,
// scenarios.md: 2.5–4 s); it is buffered (preallocated), then replayed.
// Estimates are taken every `estimate_every` samples (by sample count, never wall clock),
// so the result never depends on how the samples are batched into PushSamples() calls.
// No allocation per sample.

#include <array>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/calibration/session_refinement.h"
#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/sensor_model.h"
#include "core/common/status.h"
#include "core/positioning/analytic_engine.h"
#include "core/positioning/convergence.h"
#include "core/positioning/ekf_augmented.h"
#include "core/positioning/ekf_seed.h"
#include "core/positioning/rls_engine.h"
#include "core/signal/savitzky_golay.h"

namespace accelpos::positioning {

enum class EngineKind { kAnalytic, kEkf, kEkfAugmented, kRls };
// "analytic", "ekf", "ekf-aug" (formats.md), "rls" (the streaming least squares, rls_engine.h)
const char* EngineKindName(EngineKind k);
Result<EngineKind> ParseEngineKind(const std::string& name);

struct EngineRunOptions {
  double sg_window_s = 0.301;  // seed: 301 samples at 1 kHz, order 4
  int sg_order = 4;
  double initial_static_s = 1.0;
  // The initial period counts as static when the smoothed gyro stays below this (rad/s);
  // otherwise the runner stays in "waiting for a static period" and fails at the end.
  double static_omega_rad_s = 0.05;
  int estimate_every = 1000;  // samples
  AnalyticEngineOptions analytic;
  EkfSeedOptions ekf;           // r is replaced by the static-period covariance
  EkfAugmentedOptions ekf_aug;  // idem
  RlsEngineOptions rls;         // noise variances are replaced by the static period's
  ConvergenceOptions convergence;
  bool detect_slips = true;  // run the innovation test; re-open the EKF's distances on a hit
  // sd (m) the distances are re-opened to on a detection. A strap that slides moves a sensor
  // by centimetres (a larger move is a re-mount: a new session); re-opened to the prior's 1 m
  // instead, the EKF linearises far from the geometry and re-converges short by the
  // errors-in-variables ratio, as at a cold start (ekf_seed.h, warm start): measured on the
  // thesis with the perturbed calibration, |A1A2| ended at 0.27 m for 0.44 m.
  double reopen_sigma_m = 0.1;
  // Static-hold re-anchoring of the smoothed path (EngineSample::psi_rad and the gyro
  // offset the smoother sees; the rls front end keeps its own open-loop angle): the angle
  // integrated from an offset measured over initial_static_s drifts by (offset error)·t, on
  // the thesis 0.02–0.06 rad after 80 s (measured against the simulator's hold angles), which
  // puts g·0.05 ≈ 0.5 m/s² into the mean equation (§3, §10) and made the seed EKF's NIS
  // ≈ 600. At the end of every static hold with at least hold_min_s of samples whose smoothed
  // |omega| stays below hold_strict_rad_s (rad/s; 5× its noise sd on the thesis, and at the end
  // of a minimum-jerk move the residual tangential acceleration then averages to < 0.5 mrad
  // over a 2 s hold; with a noisier gyro the threshold is 5 sd of the smoothed omega measured in
  // the initial static period, e.g. `noisy`'s ×3 noise), psi is reset to the
  // hold's accelerometer angle atan2(mx, my) of m = (f1 + f2_in_a1)/2 (§2 at rest), and the
  // gyro offset to the pooled mean of the gyro over all holds so far (the initial static
  // period included), with older holds forgotten after offset_memory_s of hold time. The same
  // hold also zeroes the accelerometers' static residue on the smoothed path: at rest d must
  // be 0 and |m| = g (§3), so the hold's mean d and the radial excess of its mean m are
  // subtracted from later samples (a 3 mV bias error, the perturbed calibration's, is
  // ≈ 0.2 m/s² in d: as large as the swing's difference signal on the short arms).
  bool reanchor_at_holds = true;
  double hold_min_s = 1.0;
  double hold_strict_rad_s = 0.01;
  double offset_memory_s = 60.0;
  double hold_edge_s = 0.3;  // dropped at both ends of a hold (≥ the smoother's half window)
  // Gaps (formats.md: the two sides of a gap are separate stretches). A step of t longer than
  // gap_factor nominal periods (SessionPipeline sets its max_period_factor) starts a new
  // stretch: the smoothers restart (their windows
  // would straddle the gap; the last half window before it gets no output), a hold in progress
  // ends, the rls front end's derivative restarts, and the engines keep their state (the EKFs
  // predict across the gap with its real dt). The gravity angle is carried across by the
  // trapezoid of the raw rates on both sides, an error of gap³·|ω''|/12: 0.1 s of gap at the
  // thesis motion's ω'' ≈ 10 rad/s³ is 1 mrad, 0.3 s already 20 mrad.
  double gap_factor = 2.0;
  // A longer gap than reanchor_gap_s loses the gravity angle: with the engines running, they
  // get no samples (state kWaitingForStatic) until the next static hold re-anchors psi on both
  // paths (HoldStep), then go on with their state (the EKFs' kinematic states and psi restart
  // at that sample, EkfSeed/EkfAugmented::Reanchor); before the engines started, the initial
  // static period is collected afresh. SessionPipeline sets it to its max_bridged_gap_s.
  double reanchor_gap_s = 0.1;
  // In-session calibration refinement (positioning-math.md §10, §11; the positioning issue's
  // "it decides the accuracy"): every hold that re-anchors (above) is also summarised in the
  // calibration's raw units (its mean, variance and effective samples per channel, as FindHolds'
  // Hold) and the raw gyro is integrated between holds (GyroStep), so that at each hold's end
  // RefineSession re-solves biases, sensitivities, delta, gyro offset, drift and scale over the
  // last refinement_max_holds holds, with the stored calibration as its prior. An accepted
  // solution (≥ 3 holds over ≥ 30°, RefineSession's policy) that moves some parameter by more
  // than refinement_min_change_sigmas of its posterior sd from the calibration in force
  // replaces it: the converter, the hold corrections and the angles are re-based at once. The
  // change's size c (relative: the largest of the accelerometers' sensitivity change, twice the
  // gyro scale's, delta's in rad; what it does to the distances, §3) sets what happens to the
  // engines' past: the rls sums keep min(1, refinement_rls_tolerance / c) of their weight (their
  // data were converted with the old calibration; the estimate stands until newer data outweigh
  // it), the augmented EKF's distance variances grow by (refinement_reopen_factor · c ·
  // |distance|)² when c ≥ refinement_reopen_min_change. Smaller changes leave the EKFs alone: the
  // filter is overconfident (its NEES, docs/accuracy.md), and re-opened it wanders by its model
  // errors more than such a change biases it (measured: thesis seed 41, true calibration, a
  // 0.13 % change re-opened by 2×: |A1A2| swung by ±0.5 % for 15 s, against a 0.1 % bias
  // left). The seed's EKF is never re-opened (see ApplyCalibration).
  bool refine_calibration = true;
  calibration::SessionRefinementOptions refinement;
  // The calibration in force is uncertain, and its errors put gravity into d and s where no
  // hold correction removes it: the hold's d and m are subtracted (reanchor_at_holds above),
  // which is exact at the hold's angle only. Away from it, with the link turned by
  // Δ = psi − psi_anchor (the anchor: the last hold's angle), a constant error c of m (the
  // biases, link frame) leaves |c|·|u(psi) − u(anchor)| (u = (sin, cos); |u − u_a|² =
  // 2 − 2 cos Δ), a relative sensitivity error ε leaves ε g |u − u_a| in both channels (in d the
  // two sensors' errors and delta's, since the biases cancel in d), and a gyro scale error k
  // turns the integrated angle by k Δ (g k Δ in s). Given to the seed EKF as measurement noise
  // (EngineSample::calibration_variance; white, which a slowly varying leak is not, so it
  // de-weights the samples far from the hold rather than modelling the leak), with the
  // refinement's posterior sds of the calibration in force, or its prior sds before the first
  // refinement (or without one). Without it, a 3 mV bias left 0.2 m/s² in s over a slow 104°
  // move whose centripetal signal is 0.03 m/s² (slow seed 7, only the biases perturbed: seed
  // EKF 5.0 → 2.0 %, engine_runner_test.cc); on the accuracy bench the seed EKF's worst of ten
  // seeds on `slow` went 9.9 → 5.7 % (perturbed) and 12.2 → 4.7 % (true), docs/accuracy.md.
  // Not for the augmented EKF, whose psi is a state (ekf_augmented.cc says what it did there).
  bool calibration_noise = true;
  // The ADC step for the refinement's quantisation term; unset: calibration::DefaultAdcLsb.
  std::optional<double> refinement_adc_lsb;
  int refinement_max_holds = 16;  // ≈ 4 min of the thesis' holds; older ones are forgotten
  double refinement_min_change_sigmas = 1.0;
  double refinement_rls_tolerance = 1e-3;
  double refinement_reopen_factor = 2.0;
  double refinement_reopen_min_change = 5e-3;
  Status Validate() const;
};

struct EngineRunSummary {
  long long samples = 0;
  long long estimates = 0;
  double psi0_rad = 0.0;
  double gyro_offset_rad_s = 0.0;  // initial static mean removed from the gyro
  double excitation = 0.0;
  double motion_time_s = 0.0;
  int slips_detected = 0;
  int holds_used = 0;           // static holds that re-anchored psi (reanchor_at_holds)
  int calibration_updates = 0;  // refined calibrations put in force (refine_calibration)
  // The last refinement put in force (its report: what moved and by how much).
  std::optional<calibration::SessionRefinementResult> refinement;
  ConvergenceState state = ConvergenceState::kWaitingForStatic;
  double last_nis_mean = 0.0;
  Mat5 r = Mat5::Zero();
  std::string message;
};

struct EngineRunResult {
  PositioningResult result;
  EngineRunSummary summary;
};

class EngineRunner {
 public:
  // dt_s: the nominal sample period (sizes the smoother and the static buffer).
  static Result<std::unique_ptr<EngineRunner>> Create(const Calibration& calibration,
                                                      RawUnits units, const ChannelSet& channels,
                                                      double dt_s, EngineKind kind,
                                                      const EngineRunOptions& options = {});
  // Several engines behind one front end (SessionPipeline: one runner per session). The front
  // end (conversion, smoothing, delay alignment, the static period, the holds and the in-session
  // refinement) does not depend on the engine, so every engine sees exactly the samples and the
  // calibration updates it sees alone; the rls smoothers run when `kinds` has rls. Each engine
  // keeps its own filter, convergence monitor and estimate. `kinds`: not empty, no repeats.
  static Result<std::unique_ptr<EngineRunner>> Create(const Calibration& calibration,
                                                      RawUnits units, const ChannelSet& channels,
                                                      double dt_s,
                                                      const std::vector<EngineKind>& kinds,
                                                      const EngineRunOptions& options = {});
  // Feeds raw samples in time order; any batching gives the same result.
  Status PushSamples(const Sample* samples, size_t n);
  // `engine` indexes the kinds given to Create() (0 for a runner of one engine).
  // The current result (formats.md) with convergence and sigmas.
  Result<EngineRunResult> Finish(size_t engine = 0);
  size_t engine_count() const { return slots_.size(); }
  EngineKind kind(size_t engine = 0) const { return slots_[engine].kind; }
  ConvergenceState state(size_t engine = 0) const { return slots_[engine].monitor->state(); }
  // After a gap longer than reanchor_gap_s, until the next static hold (EngineRunOptions).
  bool awaiting_hold() const { return awaiting_hold_; }
  // The convergence monitor (its innovation statistics, for tests and reports).
  const ConvergenceMonitor& monitor(size_t engine = 0) const { return *slots_[engine].monitor; }
  EngineEstimate CurrentEstimate(size_t engine = 0) const { return slots_[engine].last_estimate; }
  // Estimates taken so far, by every engine at the same samples (one every
  // options.estimate_every engine samples).
  long long estimates() const { return estimates_; }
  // The last time-aligned sample the engines consumed (omega, alpha, t of the estimate).
  const EngineSample& last_sample() const { return last_sample_; }
  // Refined calibrations put in force so far, and the last one (EngineRunOptions::
  // refine_calibration); null before the first.
  int calibration_updates() const { return calibration_updates_; }
  const calibration::SessionRefinementResult* last_refinement() const {
    return last_refinement_ ? &*last_refinement_ : nullptr;
  }
  // The calibration in force (the stored one until a refinement replaces it).
  const Calibration& calibration_in_force() const {
    return last_refinement_ ? last_refinement_->calibration : prior_;
  }
  // The refinement's holds (raw-unit summaries, time order) and the gyro steps between them.
  std::vector<calibration::Hold> refinement_holds() const;
  const std::vector<calibration::GyroStep>& refinement_steps() const { return ref_steps_; }
  // The analytic engine itself (its density, for reports); null without one.
  const AnalyticEngine* analytic_engine() const;
  // The augmented EKF (its options with R and the warm start's alpha noise filled in); null
  // without one and before the initial static period has ended.
  const EkfAugmented* ekf_augmented_engine() const;
  // Called with every time-aligned sample the engine consumes (after the initial static
  // period), just before the engine's update: batch engines that need the whole stream (rts,
  // rts_smoother.h) collect it here. Observing changes nothing in the runner's results; the
  // observer is not part of the checkpoint.
  using SampleObserver = std::function<void(const EngineSample&)>;
  void set_sample_observer(SampleObserver observer) { observer_ = std::move(observer); }
  // Checkpoint: the whole streaming state. Load() needs a runner created with the same
  // calibration, units, channels, dt and options; continuing after Load() gives bit-identical
  // estimates to never having stopped.
  void Save(ArchiveWriter* w) const;
  Status Load(ArchiveReader* r);

 private:
  EngineRunner() = default;
  struct Converted {
    double t_s = 0.0;
    double omega = 0.0;
    Vec2 f1 = Vec2::Zero(), f2 = Vec2::Zero();
    double psi_bridge = 0.0;  // psi_bridge_ at this sample (used across gaps only)
    double psi_raw = 0.0;     // psi_raw_ at this sample (the rls path's, for its holds)
  };
  void ProcessAligned(const EngineSample& s);
  // Accumulates a strict-static sample, or ends a hold (options_.reanchor_at_holds).
  // psi_raw: the rls path's gravity angle at the same sample (Converted::psi_raw).
  void HoldStep(const EngineSample& s, const Converted& c);
  // The refinement's side of a hold that ended (its window's sums): records it and its gyro
  // step, re-solves, and puts a material change in force (EngineRunOptions::refine_calibration).
  struct HoldSums;
  void RefineAtHold(const HoldSums& begin, const HoldSums& end);
  void ApplyCalibration(calibration::SessionRefinementResult refined,
                        const calibration::Hold& hold);
  double PriorGyroOffset() const;
  // The raw readings (gyro, a1 x y, a2 x y) of a converted sample, through the calibration in
  // force: the conversion is affine and invertible, so the delay line need not keep them.
  std::array<double, 5> RawOf(const Converted& c) const;
  // omega_correction_ from the pooled raw gyro mean through the calibration in force.
  void UpdateOmegaCorrection();
  static void SaveHoldSums(ArchiveWriter* w, const HoldSums& h);
  static Status LoadHoldSums(ArchiveReader* r, HoldSums* h);
  void SaveRefinement(ArchiveWriter* w) const;
  Status LoadRefinement(ArchiveReader* r);
  // Forgets the running hold (its sums and snapshots).
  void ResetHold();
  void ProcessRaw(const Sample& raw);
  void Anchor();
  // A step of t beyond gap_factor periods: a new stretch (EngineRunOptions::gap_factor).
  void BeginStretch();
  // The rls front end (rls_engine.h): every §3 term through the same smoother.
  void ProcessRawForRls(const Converted& c);
  void RlsStep(double omega_smoothed, double t_s);
  void ProcessRls(const RlsSample& s);

  // One engine behind the front end: its filter (the one its kind uses; the EKFs and rls are
  // created when the initial static period ends), its convergence monitor and its estimate.
  struct Slot {
    EngineKind kind = EngineKind::kEkf;
    std::optional<ConvergenceMonitor> monitor;
    std::optional<AnalyticEngine> analytic;
    std::optional<EkfSeed> ekf;
    std::optional<EkfAugmented> ekf_aug;
    std::optional<RlsEngine> rls;
    EngineEstimate last_estimate;
    EngineEstimate Estimate();  // the analytic engine updates its search hints
    bool has_engine() const { return analytic || ekf || ekf_aug || rls; }
  };
  Status LoadSlot(ArchiveReader* r, Slot* slot) const;
  // Every engine's monitor to the phase the front end is in.
  void SetPhase(ConvergenceState phase);

  std::vector<Slot> slots_;
  SampleObserver observer_;
  EngineRunOptions options_;
  double dt_s_ = 0.0;
  double gravity_mps2_ = 9.80665;
  std::optional<SensorConverter> conv_;
  std::optional<signal::StreamingSavitzkyGolay> sg_;
  std::optional<double> delta_rad_;

  // Initial static buffer (the raw channels the engines read), then the anchored state. The
  // readings in float (32 bytes a sample, not 160 for a Sample): exact for counts and for a
  // 14- or 16-bit ADC's volts (multiples of 2^-k V with < 24 significant bits), 6e-8
  // relative for SI inputs (6e-7 m/s² at 1 g, far below any accelerometer's noise).
  struct StaticRaw {
    double t_s = 0.0;
    float gyro = 0.0F;
    Eigen::Vector2f a1 = Eigen::Vector2f::Zero(), a2 = Eigen::Vector2f::Zero();
  };
  std::vector<StaticRaw> static_raw_;
  size_t static_needed_ = 0;
  bool anchored_ = false;
  // Delay line of the converted, unsmoothed channels (latency m + 1 slots).
  std::vector<Converted> delay_;
  long long raw_count_ = 0;
  // Alignment phase: running mean and scatter (Welford) of the five measurement channels
  // (R, §5) and of the smoothed alpha (its noise variance) over the aligned static samples;
  // O(1) instead of the samples themselves. Then running integration.
  long long static_aligned_n_ = 0;
  Vec5 static_mean_ = Vec5::Zero();
  Mat5 static_scatter_ = Mat5::Zero();
  double static_alpha_mean_ = 0.0, static_alpha_scatter_ = 0.0;
  double static_omega_mean_ = 0.0, static_omega_scatter_ = 0.0;  // the smoothed omega's
  double hold_threshold_rad_s_ = 0.0;  // hold_strict_rad_s, or 5 sd of the smoothed omega at rest
  double psi_ = 0.0;
  double prev_omega_ = 0.0, prev_t_ = 0.0;
  bool have_prev_ = false;
  double gyro_offset_ = 0.0;
  bool engine_started_ = false;
  long long aligned_count_ = 0;
  long long engine_samples_ = 0;
  long long estimates_ = 0;
  double last_t_s_ = 0.0;
  EngineSample last_sample_;
  Mat5 r_ = Mat5::Zero();
  // Static-hold re-anchoring (EngineRunOptions::reanchor_at_holds): the running hold's sums,
  // the pooled residual gyro offset and the correction in use on the smoothed path.
  // Cumulative sums over the running hold; only the part at least hold_edge_s from both of its
  // ends is used (snapshots), since the smoothed omega reaches the threshold while the
  // minimum-jerk moves' alpha is still ≈ 0.5 rad/s² (their ends are not rest).
  struct HoldSums {
    long long n = 0;
    Vec2 m = Vec2::Zero(), d = Vec2::Zero();
    double psi = 0.0, w = 0.0;
    double psi_raw = 0.0;
    // The refinement's sums over the raw channels (gyro, a1 x y, a2 x y) minus the hold's first
    // reading (hold_ref_: no cancellation in the variances), lag-1 products of a1 x and the
    // gyro and the sums of their lagged readings; the cumulative gyro integrals and the time at
    // this sample (gyro_c0_, gyro_c1_).
    std::array<double, 5> raw_sum{}, raw_sq{};
    std::array<double, 2> raw_lag{}, raw_prev_sum{};
    double c0 = 0.0, c1 = 0.0, t_s = 0.0;
  };
  static constexpr int kHoldSnapshots = 8;
  HoldSums hold_, hold_start_, hold_snap_[kHoldSnapshots];  // running, window start, snapshots
  std::array<double, 5> hold_ref_{}, hold_prev_{};
  Vec2 d_correction_ = Vec2::Zero(), m_correction_ = Vec2::Zero();  // m/s², a1 axes
  // The gravity angle those corrections were taken at (the last re-anchoring), and the
  // calibration's uncertainty as the seed EKF's measurement noise away from it
  // (EngineRunOptions::calibration_noise; CalibrationNoiseOf in engine_runner.cc).
  double anchor_psi_rad_ = 0.0;
  struct CalibrationNoise {
    double m_per_chord2 = 0.0;  // (m/s²)² per |u(psi) − u(anchor)|², mean channel
    double d_per_chord2 = 0.0;  // the same, difference channel
    double m_per_rad2 = 0.0;  // (m/s²)² per rad² of (psi − anchor), mean channel (gyro scale)
  } calibration_noise_;
  CalibrationNoise CalibrationNoiseOf() const;       // of the calibration in force
  Vec4 CalibrationVarianceAt(double psi_rad) const;  // EngineSample::calibration_variance
  // The pooled gyro offset in raw units: Σ (raw − the stored offset) and Σ (t − t0) over the
  // pooled hold samples, so that any calibration in force converts it (ApplyCalibration).
  double pool_n_ = 0.0, pool_sum_raw_ = 0.0, pool_sum_t_ = 0.0;
  double omega_correction_ = 0.0;  // rad/s, subtracted from the smoother's input
  int holds_used_ = 0;

  // rls front end: smoothers of dx, dy, (s − g)x, (s − g)y, omega² − var; the raw-rate
  // gravity angle; the last two smoothed omegas for alpha = D(SG(omega)); the static-period
  // sums of alpha for its noise variance (errors in variables).
  std::vector<signal::StreamingSavitzkyGolay> rls_sg_;
  double omega_raw_var_ = 0.0;
  double psi_raw_ = 0.0, prev_raw_omega_ = 0.0, prev_raw_t_ = 0.0;
  bool have_prev_raw_ = false;
  long long rls_outputs_ = 0;
  double rls_prev_omega_ = 0.0, rls_prev_t_ = 0.0;  // output j − 1
  double rls_cur_omega_ = 0.0, rls_cur_t_ = 0.0;    // output j
  RlsSample rls_cur_;                               // output j (alpha filled one step later)
  double rls_latest_[5] = {0, 0, 0, 0, 0};          // the five smoothers' newest outputs
  bool rls_latest_ready_ = false;
  double rls_alpha_n_ = 0.0, rls_alpha_sum_ = 0.0, rls_alpha_sum_sq_ = 0.0;

  // Gaps: the raw-rate trapezoid integral of the smoother's input rate (rad), kept at every
  // raw sample so that the first output after a gap continues psi_ by the integral between it
  // and the last output before (BeginStretch); the previous raw sample's time and rate.
  double psi_bridge_ = 0.0, bridge_prev_t_ = 0.0, bridge_prev_omega_ = 0.0;
  bool have_bridge_prev_ = false;
  // Long gaps (EngineRunOptions::reanchor_gap_s): no engine samples until a hold re-anchors,
  // then the EKFs restart their kinematics at the next engine sample.
  bool awaiting_hold_ = false;
  bool reanchor_engines_ = false;
  void RestartAlignment();
  double last_output_psi_bridge_ = 0.0;  // psi_bridge of the last smoothed output's sample
  bool stretch_start_ = false;           // the next smoothed output is a stretch's first

  // In-session refinement (EngineRunOptions::refine_calibration). The stored calibration (the
  // prior) and the one in force; the units and channels to rebuild the converter; t0_s_, the
  // first raw sample's time (the gyro integrals' origin: t_s may be Unix time).
  Calibration prior_;
  RawUnits units_ = RawUnits::kVolts;
  ChannelSet channels_;
  double adc_lsb_ = 0.0;
  double t0_s_ = 0.0;
  bool have_t0_ = false;
  // ∫ (raw − stored offset) dt and ∫ (raw − stored offset)(t − t0) dt over the aligned samples
  // (trapezoid), at the last one.
  double gyro_c0_ = 0.0, gyro_c1_ = 0.0, gyro_prev_t_ = 0.0, gyro_prev_v_ = 0.0;
  bool have_gyro_prev_ = false;
  // The holds (time order, at most refinement_max_holds) and the gyro steps between neighbours
  // (ref_steps_[j] joins ref_holds_[j] and [j + 1]); the last hold's window end (its gyro
  // moments and cumulative integrals) for the next step; a gap since then spoils that step.
  // Compact: the two accelerometers only (a calibration::Hold has room for eight, 352 bytes).
  struct RefHold {
    double t_begin_s = 0.0, t_end_s = 0.0, mean_gyro = 0.0, var_gyro = 0.0;
    double accel_effective_samples = 0.0, gyro_effective_samples = 0.0;
    std::int64_t samples = 0;
    std::array<Vec2, 2> mean_accel{Vec2::Zero(), Vec2::Zero()};
    std::array<Vec2, 2> var_accel{Vec2::Zero(), Vec2::Zero()};
  };
  static calibration::Hold ToHold(const RefHold& h);
  std::vector<RefHold> ref_holds_;
  std::vector<calibration::GyroStep> ref_steps_;
  calibration::GyroMoments last_hold_moments_;
  HoldSums last_hold_end_;
  bool have_last_hold_ = false, gap_since_hold_ = false;
  int calibration_updates_ = 0;
  std::unique_ptr<const calibration::SessionRefinementResult> last_refinement_;  // null: none
  // last_refinement_ as the checkpoint stores it (CBOR), made once per update: building the JSON
  // at every checkpoint was a third of a checkpoint's cost.
  std::string last_refinement_cbor_;
};

// Offline: the whole recording through one engine.
Result<EngineRunResult> RunEngineOnRecording(const Recording& recording,
                                             const Calibration& calibration, EngineKind kind,
                                             const EngineRunOptions& options = {});

}  // namespace accelpos::positioning
