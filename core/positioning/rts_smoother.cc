#include "core/positioning/rts_smoother.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include <fmt/format.h>
#include <Eigen/Cholesky>

#include "core/io/recording_csv.h"
#include "core/positioning/batch_channels.h"
#include "core/positioning/measurement_noise.h"

namespace accelpos::positioning {
namespace {

void PackState(const Vec8& x, double* out) {
  for (int i = 0; i < 8; ++i) out[i] = x[i];
}
Vec8 UnpackState(const double* in) {
  Vec8 x;
  for (int i = 0; i < 8; ++i) x[i] = in[i];
  return x;
}
// Upper triangle, row-major: 36 doubles.
void PackSym(const Mat8& p, double* out) {
  int k = 0;
  for (int i = 0; i < 8; ++i) {
    for (int j = i; j < 8; ++j) out[k++] = p(i, j);
  }
}
Mat8 UnpackSym(const double* in) {
  Mat8 p;
  int k = 0;
  for (int i = 0; i < 8; ++i) {
    for (int j = i; j < 8; ++j) p(i, j) = p(j, i) = in[k++];
  }
  return p;
}

// One Gauss–Newton forward pass (rts_smoother.h): the augmented EKF's prediction with the
// measurement linearised about the previous smoothed trajectory, read from steps[k].x_post
// before step k is overwritten. r, l of the steps before `anchor` are replaced by anchor's
// (pass 1 has no information on them before its warm start). Returns the mean NIS.
double GaussNewtonForwardPass(const std::vector<EngineSample>& samples,
                              const EkfAugmentedOptions& o, const Mat5& r_noise, size_t anchor,
                              std::vector<RtsStep>* steps, std::vector<float>* innovations) {
  const double g = o.gravity_mps2;
  const Vec4 rl_anchor = UnpackState((*steps)[anchor].x_post).segment<4>(2);
  Vec8 x = Vec8::Zero();
  Mat8 p = Mat8::Zero();
  double nis_sum = 0.0;
  for (size_t k = 0; k < samples.size(); ++k) {
    const EngineSample& s = samples[k];
    RtsStep& st = (*steps)[k];
    Vec8 lin = UnpackState(st.x_post);
    if (k < anchor) lin.segment<4>(2) = rl_anchor;
    if (k == 0) {
      // The prior EkfAugmented::Reset() and its first Push() use.
      x.setZero();
      x[0] = s.omega_gyro_rad_s;
      x.segment<4>(2) = o.initial_rl_m;
      x[6] = s.psi_rad;
      p = EkfAugmented::InitialCovariance(o, r_noise(4, 4));
      st.dt_s = 0.0;
    } else {
      st.dt_s = s.t_s - samples[k - 1].t_s;
      const Mat8 f = EkfAugmented::Transition(st.dt_s);
      x = f * x;
      p = f * p * f.transpose() + EkfAugmented::ProcessNoise(st.dt_s, st.q_jerk, o);
    }
    st.flags = 0;
    PackState(x, st.x_prior);
    PackSym(p, st.p_prior);
    const Mat58 h = EkfAugmented::MeasurementJacobian(lin, g);
    const Vec5 innovation =
        EkfAugmented::Observe(s) - EkfAugmented::Measurement(lin, g) - h * (x - lin);
    const Mat85 pht = p * h.transpose();
    Mat5 sm = h * pht + r_noise;
    sm = 0.5 * (sm + sm.transpose());
    const Eigen::LDLT<Mat5> ldlt(sm);
    const Mat85 gain = ldlt.solve(pht.transpose()).transpose();
    nis_sum += innovation.dot(ldlt.solve(innovation));
    if (innovations != nullptr) {
      for (int c = 0; c < 4; ++c) {
        (*innovations)[4 * k + static_cast<size_t>(c)] =
            static_cast<float>(innovation[c] / std::sqrt(sm(c, c)));
      }
    }
    x.noalias() += gain * innovation;
    const Mat8 ikh = Mat8::Identity() - gain * h;
    p = ikh * p * ikh.transpose() + gain * r_noise * gain.transpose();
    p = 0.5 * (p + p.transpose());
    PackState(x, st.x_post);
    PackSym(p, st.p_post);
  }
  return nis_sum / static_cast<double>(samples.size());
}

// RtsSmootherSummary::inflation_r/_l from the last forward pass's normalised innovations
// (4 per sample, sample-major).
void InnovationInflation(const std::vector<float>& innovations, int max_lag, double* inflation_r,
                         double* inflation_l) {
  const size_t n = innovations.size() / 4;
  if (n < 2) return;
  double factor[4];
  std::vector<double> e(n);
  for (int c = 0; c < 4; ++c) {
    double sum2 = 0.0;
    for (size_t k = 0; k < n; ++k) {
      e[k] = innovations[4 * k + static_cast<size_t>(c)];
      sum2 += e[k] * e[k];
    }
    factor[c] =
        std::max(1.0, sum2 / static_cast<double>(n)) * IntegratedAutocorrelationTime(e, max_lag);
  }
  *inflation_l = std::max(factor[0], factor[1]);
  *inflation_r = std::max(factor[2], factor[3]);
}

std::vector<Vec8> PosteriorStates(const std::vector<RtsStep>& steps) {
  std::vector<Vec8> out;
  out.reserve(steps.size());
  for (const RtsStep& s : steps) out.push_back(UnpackState(s.x_post));
  return out;
}

}  // namespace

Status RtsSmootherOptions::Validate() const {
  if (gauss_newton_iterations < 0) {
    return InvalidArgument("rts: gauss_newton_iterations must be >= 0");
  }
  if (min_samples < 2) return InvalidArgument("rts: min_samples must be >= 2");
  if (residual_max_lag < 0) return InvalidArgument("rts: residual_max_lag must be >= 0");
  return Status::Ok();
}

Status RtsSolveOptions::Validate() const {
  ACCELPOS_RETURN_IF_ERROR(engine.Validate());
  return smoother.Validate();
}

Status RtsBackwardPass(std::vector<RtsStep>* steps) {
  const size_t n = steps->size();
  if (n < 2) return Status::Ok();
  for (size_t k = n - 1; k-- > 0;) {
    RtsStep& cur = (*steps)[k];
    const RtsStep& next = (*steps)[k + 1];
    const Mat8 p_f = UnpackSym(cur.p_post);
    const Mat8 p_pred = UnpackSym(next.p_prior);
    // G = cov(x_k, x⁻_{k+1}): zero for the components the filter re-set (header).
    Mat8 g = p_f * EkfAugmented::Transition(next.dt_s).transpose();
    if (next.flags & kRtsWarmStart) g.middleCols<4>(2).setZero();
    if (next.flags & kRtsPsiInput) g.col(6).setZero();
    const Eigen::LDLT<Mat8> ldlt(p_pred);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
      return Internal(fmt::format("rts: predicted covariance not positive at step {}", k + 1));
    }
    const Mat8 c = ldlt.solve(g.transpose()).transpose();
    const Vec8 x_s =
        UnpackState(cur.x_post) + c * (UnpackState(next.x_post) - UnpackState(next.x_prior));
    Mat8 p_s = p_f + c * (UnpackSym(next.p_post) - p_pred) * c.transpose();
    p_s = 0.5 * (p_s + p_s.transpose());
    PackState(x_s, cur.x_post);
    PackSym(p_s, cur.p_post);
  }
  return Status::Ok();
}

Result<RtsSmootherResult> SmoothEngineSamples(const std::vector<EngineSample>& samples,
                                              const EkfAugmentedOptions& ekf,
                                              const RtsSmootherOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(ekf.Validate());
  const long long n = static_cast<long long>(samples.size());
  if (n < options.min_samples) {
    return FailedPrecondition(
        fmt::format("rts: {} engine samples after the initial static period, need at least {}", n,
                    options.min_samples));
  }
  for (long long k = 1; k < n; ++k) {
    if (!(samples[k].t_s > samples[k - 1].t_s)) {
      return InvalidArgument(
          fmt::format("rts: sample {}: time {} s does not increase", k, samples[k].t_s));
    }
  }
  RtsSmootherResult out;
  std::vector<RtsStep> steps(samples.size());

  // Pass 1: the augmented EKF itself, its distances free from the first sample (the later
  // passes relinearise at the smoothed trajectory:
  // EkfWarmStartOptions::hold_distances_until_ready).
  EkfAugmentedOptions forward_options = ekf;
  forward_options.warm_start.hold_distances_until_ready = false;
  ACCELPOS_ASSIGN_OR_RETURN(EkfAugmented filter, EkfAugmented::Create(forward_options));
  size_t anchor = 0;
  bool warm_started = false;
  double nis_sum = 0.0;
  for (size_t k = 0; k < samples.size(); ++k) {
    EkfAugmentedPrior prior;
    nis_sum += filter.PushWithPrior(samples[k], &prior).nis;
    RtsStep& st = steps[k];
    st.dt_s = prior.dt_s;
    st.q_jerk = static_cast<float>(prior.q_jerk);
    st.flags =
        (prior.warm_start_applied ? kRtsWarmStart : 0u) | (prior.psi_input ? kRtsPsiInput : 0u);
    if (prior.warm_start_applied && !warm_started) {
      anchor = k;
      warm_started = true;
    }
    PackState(prior.x, st.x_prior);
    PackSym(prior.p, st.p_prior);
    PackState(filter.state(), st.x_post);
    PackSym(filter.covariance(), st.p_post);
  }
  out.summary.nis_mean_first = nis_sum / static_cast<double>(n);
  out.summary.nis_mean_last = out.summary.nis_mean_first;
  if (options.keep_trajectory) {
    out.trajectory.t_s.reserve(samples.size());
    for (const EngineSample& s : samples) out.trajectory.t_s.push_back(s.t_s);
    out.trajectory.ekf_filtered = PosteriorStates(steps);
    out.trajectory.filtered = out.trajectory.ekf_filtered;
  }
  ACCELPOS_RETURN_IF_ERROR(RtsBackwardPass(&steps));
  out.summary.passes = 1;

  const Mat5 r_noise = RegularisedMeasurementNoise(ekf.r, ekf.r_floor);
  Vec4 rl_before = UnpackState(steps.back().x_post).segment<4>(2);
  // The last pass's normalised innovations of the four accelerometer channels, for the
  // covariance correction (RtsSmootherSummary::inflation_r).
  std::vector<float> innovations;
  const bool correct = options.residual_max_lag > 0 && options.gauss_newton_iterations > 0;
  if (correct) innovations.resize(4 * samples.size());
  for (int it = 0; it < options.gauss_newton_iterations; ++it) {
    const bool last = it + 1 == options.gauss_newton_iterations;
    out.summary.nis_mean_last = GaussNewtonForwardPass(samples, ekf, r_noise, anchor, &steps,
                                                       correct && last ? &innovations : nullptr);
    anchor = 0;
    if (options.keep_trajectory) out.trajectory.filtered = PosteriorStates(steps);
    ACCELPOS_RETURN_IF_ERROR(RtsBackwardPass(&steps));
    ++out.summary.passes;
    const Vec4 rl = UnpackState(steps.back().x_post).segment<4>(2);
    out.summary.last_rl_change_m = (rl - rl_before).cwiseAbs().maxCoeff();
    rl_before = rl;
  }
  if (options.keep_trajectory) out.trajectory.smoothed = PosteriorStates(steps);

  out.x_final = UnpackState(steps.back().x_post);
  out.p_final = UnpackSym(steps.back().p_post);
  out.x_first_smoothed = UnpackState(steps.front().x_post);
  out.p_first_smoothed = UnpackSym(steps.front().p_post);
  if (!out.x_final.allFinite() || !out.p_final.allFinite()) {
    return Internal("rts: the smoother diverged (non-finite state)");
  }
  EngineEstimate& e = out.estimate;
  e.valid = true;
  e.samples = n;
  e.r_in_a1 = out.x_final.segment<2>(2);
  e.l_in_a1 = out.x_final.segment<2>(4);
  e.cov_rl = out.p_final.block<4, 4>(2, 2);
  RtsSmootherSummary& m = out.summary;
  if (correct) {
    InnovationInflation(innovations, options.residual_max_lag, &m.inflation_r, &m.inflation_l);
    Vec4 scale;
    scale << std::sqrt(m.inflation_r), std::sqrt(m.inflation_r), std::sqrt(m.inflation_l),
        std::sqrt(m.inflation_l);
    e.cov_rl = scale.asDiagonal() * e.cov_rl * scale.asDiagonal();
  }
  m.samples = n;
  m.bytes_per_sample = sizeof(RtsStep) + sizeof(EngineSample) + (correct ? 4 * sizeof(float) : 0);
  m.message = fmt::format(
      "{} samples, {} passes (1 EKF + RTS, {} Gauss-Newton), NIS mean {:.2f} -> {:.2f}, last "
      "r/l change {:.2g} m, covariance x{:.1f} (r), x{:.1f} (l) for the innovations, {} "
      "bytes/sample",
      n, m.passes, m.passes - 1, m.nis_mean_first, m.nis_mean_last, m.last_rl_change_m,
      m.inflation_r, m.inflation_l, m.bytes_per_sample);
  return out;
}

Result<RtsSolveResult> SolveRts(const Recording& recording, const Calibration& calibration,
                                const RtsSolveOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  // The samples kept for the smoother's passes must share one conversion: no calibration change
  // mid-run (the caller refines from the whole recording first, solve_methods.cc).
  EngineRunOptions engine = options.engine;
  engine.refine_calibration = false;
  engine.ekf_aug.warm_start.hold_distances_until_ready = false;  // as SmoothEngineSamples' pass 1
  RtsSmootherOptions smoother = options.smoother;
  if (options.correct_covariance && smoother.residual_max_lag == 0) {
    smoother.residual_max_lag =
        2 * static_cast<int>(std::lround(engine.sg_window_s / time_base.median_dt_s));
  }
  ACCELPOS_ASSIGN_OR_RETURN(
      auto runner,
      EngineRunner::Create(calibration, recording.header.units, recording.header.channels,
                           time_base.median_dt_s, EngineKind::kEkfAugmented, engine));
  std::vector<EngineSample> samples;
  samples.reserve(recording.samples.size());  // the stream is never longer than the recording
  runner->set_sample_observer([&samples](const EngineSample& s) { samples.push_back(s); });
  ACCELPOS_RETURN_IF_ERROR(runner->PushSamples(recording.samples.data(), recording.samples.size()));
  auto forward = runner->Finish();
  if (!forward.ok()) {
    return Status(forward.status().code(), "rts: front end: " + forward.status().message());
  }
  const EkfAugmented* ekf = runner->ekf_augmented_engine();
  if (!ekf) return FailedPrecondition("rts: the recording ends during the alignment");
  ACCELPOS_ASSIGN_OR_RETURN(RtsSmootherResult smoothed,
                            SmoothEngineSamples(samples, ekf->options(), smoother));
  RtsSolveResult out;
  PositioningResult& r = out.result;
  r.method = "rts";
  FillResult(smoothed.estimate, &r);
  r.delta_rad = calibration.accelerometers[1] ? calibration.accelerometers[1]->delta_rad : 0.0;
  // Converged: §12's uncertainty rule on the smoothed covariance, and — because that covariance
  // is the EKF's, far too small (ekf_augmented.h, NEES) — the forward filter converged by §12
  // (its estimates held still over the last 10 s of motion) and the Gauss–Newton pass moved
  // r, l by no more than the same bound. Before, the covariance alone marked every bench case
  // converged, `slow` at 2.8 % and `long_arm` at 85 % among them.
  const RtsSmootherSummary& m = smoothed.summary;
  auto small = [](double sigma, double value) { return sigma <= std::max(0.01 * value, 0.002); };
  const double shortest =
      std::min({r.distance_a1_a2_m, r.distance_joint_a1_m, r.distance_joint_a2_m});
  r.converged = small(*r.sigma.distance_a1_a2_m, r.distance_a1_a2_m) &&
                small(*r.sigma.distance_joint_a1_m, r.distance_joint_a1_m) &&
                small(*r.sigma.distance_joint_a2_m, r.distance_joint_a2_m) &&
                forward->result.converged && small(m.last_rl_change_m, shortest);
  r.extra["passes"] = m.passes;
  r.extra["nis_mean"] = m.nis_mean_last;
  r.extra["bytes_per_sample"] = m.bytes_per_sample;
  r.extra["gyro_bias_rad_s"] = smoothed.x_final[7];
  out.summary = m;
  out.front_end = forward->summary;
  out.ekf_result = std::move(forward->result);
  out.message = fmt::format("{}; front end: {} holds re-anchored, E = {:.1f}", m.message,
                            out.front_end.holds_used, out.front_end.excitation);
  return out;
}

}  // namespace accelpos::positioning
