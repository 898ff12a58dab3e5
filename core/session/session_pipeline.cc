#include "core/session/session_pipeline.h"

#include <cmath>
#include <cstring>
#include <memory>

#include <fmt/format.h>
#include <zstd.h>

#include "core/io/recording_csv.h"

namespace accelpos::session {

using positioning::ConvergenceState;

Status SessionOptions::Validate() const {
  if (engines.empty()) return InvalidArgument("session: engines must not be empty");
  for (size_t i = 0; i < engines.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if (engines[i] == engines[j]) {
        return InvalidArgument(fmt::format("session: engine '{}' listed twice",
                                           positioning::EngineKindName(engines[i])));
      }
    }
  }
  if (estimate_every_samples < 1) {
    return InvalidArgument("session: estimate_every_samples must be >= 1");
  }
  if (!(max_period_factor > 1.0)) return InvalidArgument("session: max_period_factor must be > 1");
  if (!(max_bridged_gap_s >= 0.0)) {
    return InvalidArgument("session: max_bridged_gap_s must be >= 0");
  }
  if (!(max_gap_s >= max_bridged_gap_s)) {
    return InvalidArgument("session: max_gap_s must be >= max_bridged_gap_s");
  }
  return engine.Validate();
}

Result<std::unique_ptr<SessionPipeline>> SessionPipeline::Create(const Calibration& calibration,
                                                                 RawUnits units,
                                                                 const ChannelSet& channels,
                                                                 double nominal_rate_hz,
                                                                 const SessionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (!(nominal_rate_hz > 0.0) || !std::isfinite(nominal_rate_hz)) {
    return InvalidArgument("session: nominal_rate_hz must be a positive number");
  }
  std::unique_ptr<SessionPipeline> p(new SessionPipeline());
  p->options_ = options;
  p->channels_ = channels;
  p->nominal_period_s_ = 1.0 / nominal_rate_hz;
  positioning::EngineRunOptions ro = options.engine;
  ro.estimate_every = options.estimate_every_samples;
  ro.gap_factor = options.max_period_factor;  // what Validate lets through as a gap
  ro.reanchor_gap_s = options.max_bridged_gap_s;
  // One runner for every engine: one front end (conversion, smoothing, holds, refinement) feeds
  // them all (engine_runner.h).
  ACCELPOS_ASSIGN_OR_RETURN(
      p->runner_, positioning::EngineRunner::Create(calibration, units, channels,
                                                    p->nominal_period_s_, options.engines, ro));
  for (size_t e = 0; e < p->runner_->engine_count(); ++e) {
    p->states_.push_back(p->runner_->state(e));
  }
  return p;
}

Status SessionPipeline::Validate(const Sample* samples, size_t n) const {
  const double lo = nominal_period_s_ / options_.max_period_factor;
  const double hi = nominal_period_s_ * options_.max_period_factor;
  double prev = last_t_s_;
  bool have_prev = samples_ > 0;
  for (size_t i = 0; i < n; ++i) {
    const Sample& s = samples[i];
    if (!std::isfinite(s.t_s)) {
      return InvalidArgument(fmt::format("sample {}: t_s is not finite", i));
    }
    if (!std::isfinite(s.gyro)) {
      return InvalidArgument(
          fmt::format("sample {} (t = {} s): gyro is missing or not finite", i, s.t_s));
    }
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!channels_.accel[k]) continue;
      if (!s.accel[k].allFinite()) {
        return InvalidArgument(fmt::format("sample {} (t = {} s): {} is missing or not finite", i,
                                           s.t_s, AccelName(k)));
      }
    }
    if (have_prev) {
      const double dt = s.t_s - prev;
      if (!(dt > 0.0)) {
        return InvalidArgument(
            fmt::format("sample {}: t_s = {} s does not increase (previous {} s)", i, s.t_s, prev));
      }
      if (dt < lo) {
        return InvalidArgument(fmt::format(
            "sample {}: t_s step {:.6g} s is far below the nominal period {:.6g} s (duplicate or "
            "wrong rate)",
            i, dt, nominal_period_s_));
      }
      if (dt > hi && dt > options_.max_gap_s) {
        return InvalidArgument(fmt::format(
            "sample {}: a gap of {:.6g} s after t = {:.6f} s, longer than the {:.6g} s a session "
            "goes on after (nominal period {:.6g} s; a clock jump? open a new session, or solve "
            "the recording with batch-ls)",
            i, dt, prev, options_.max_gap_s, nominal_period_s_));
      }
    }
    prev = s.t_s;
    have_prev = true;
  }
  return Status::Ok();
}

Status SessionPipeline::Push(const Sample* samples, size_t n, SessionSink* sink) {
  ACCELPOS_RETURN_IF_ERROR(Validate(samples, n));
  positioning::EngineRunner& r = *runner_;
  for (size_t i = 0; i < n; ++i) {
    ++samples_;
    last_t_s_ = samples[i].t_s;
    // Validated above, so the runner cannot refuse the sample.
    (void)r.PushSamples(&samples[i], 1);
    // Per sample: the calibration update first (in force from this sample on), then each
    // engine's state change and estimate, in the configuration's order.
    if (r.calibration_updates() != calibration_updates_seen_) {
      calibration_updates_seen_ = r.calibration_updates();
      if (sink && r.last_refinement()) {
        CalibrationUpdateEvent ev;
        ev.sample_count = samples_;
        ev.t_s = samples[i].t_s;
        ev.update = calibration_updates_seen_;
        ev.refinement = r.last_refinement();
        sink->OnCalibrationUpdate(ev);
      }
    }
    const bool new_estimates = r.estimates() != estimates_seen_;
    estimates_seen_ = r.estimates();
    for (size_t e = 0; e < states_.size(); ++e) {
      const ConvergenceState now = r.state(e);
      if (now != states_[e]) {
        if (sink) {
          ConvergenceEvent ev;
          ev.engine = r.kind(e);
          ev.sample_count = samples_;
          ev.t_s = samples[i].t_s;
          ev.from = states_[e];
          ev.to = now;
          sink->OnConvergence(ev);
        }
        states_[e] = now;
      }
      if (new_estimates) {
        const positioning::EngineEstimate est = r.CurrentEstimate(e);
        if (sink && est.valid) {
          EstimateEvent ev;
          ev.engine = r.kind(e);
          ev.sample_count = samples_;
          ev.t_s = r.last_sample().t_s;
          ev.omega_rad_s = r.last_sample().omega_rad_s;
          ev.alpha_rad_s2 = r.last_sample().alpha_rad_s2;
          ev.estimate = est;
          ev.distances = positioning::DistancesOf(est);
          ev.state = now;
          sink->OnEstimate(ev);
        }
      }
    }
  }
  return Status::Ok();
}

namespace {
constexpr char kCheckpointMagic[4] = {'A', 'P', 'C', 'K'};
// The stored form: "APCS", the payload's size (u64), then the payload as one zstd frame
// (level 1: the default engines' 56 kB payload in ≈ 0.25 ms, to ≈ 39 kB; zlib's level 1, used
// before, took 3–4 times longer for 38 kB, and a checkpoint every 5 s of data was a third of
// the service layer's cost per sample, README "Pipeline and service speed"). Restore()
// decompresses at most kMaxCheckpointBytes.
constexpr char kCompressedMagic[4] = {'A', 'P', 'C', 'S'};
constexpr std::uint64_t kMaxCheckpointBytes = 64ULL << 20;
constexpr int kZstdLevel = 1;

struct ZstdCCtxFree {
  void operator()(ZSTD_CCtx* c) const { ZSTD_freeCCtx(c); }
};

std::string Compress(const std::string& payload) {
  // One compression context per thread, reused: ZSTD_compress would allocate and initialise a
  // fresh one (its tables) for every checkpoint. Per thread rather than per session, so a
  // session's memory does not grow by the context's size (issue #5's 256 KB per session).
  thread_local std::unique_ptr<ZSTD_CCtx, ZstdCCtxFree> cctx(ZSTD_createCCtx());
  if (!cctx) return {};
  const size_t bound = ZSTD_compressBound(payload.size());
  std::string out(4 + 8 + bound, '\0');
  std::memcpy(out.data(), kCompressedMagic, 4);
  const std::uint64_t size = payload.size();
  std::memcpy(out.data() + 4, &size, 8);
  const size_t n = ZSTD_compressCCtx(cctx.get(), out.data() + 12, bound, payload.data(),
                                     payload.size(), kZstdLevel);
  if (ZSTD_isError(n)) return {};  // only on memory exhaustion; Restore() refuses an empty blob
  out.resize(12 + n);
  return out;
}

Result<std::string> Decompress(const std::string& blob) {
  if (blob.size() < 12 || std::memcmp(blob.data(), kCompressedMagic, 4) != 0) {
    return DataLoss("checkpoint: not an accelpos session checkpoint");
  }
  std::uint64_t size = 0;
  std::memcpy(&size, blob.data() + 4, 8);
  if (size > kMaxCheckpointBytes) return DataLoss("checkpoint: implausible size");
  std::string payload(static_cast<size_t>(size), '\0');
  // Writes at most `size` bytes: a frame that claims or holds more is an error, not an overrun.
  const size_t got =
      ZSTD_decompress(payload.data(), payload.size(), blob.data() + 12, blob.size() - 12);
  if (ZSTD_isError(got) || got != size) {
    return DataLoss("checkpoint: truncated or corrupt (its compressed data does not decompress)");
  }
  return payload;
}
// 2: the engine runners' gap bridge (psi across gaps). 3: the EKF warm start's motion time.
// 4: the analytic engine's window of paired samples and float reservoir; bounded runner and
// convergence buffers. 5: in-session calibration refinement (the runners' holds and the
// calibration in force).
// 6: deflated (zlib). 7: one runner, one front end for every engine. 8: zstd (kCompressedMagic).
// 9: rls's residual correlation by batch means (rls_engine.h). 10: the analytic engine's
// prefilter ring (analytic_engine.h). 11: the analytic engine's window sum (its differenced
// moments). 12: the convergence monitor's sds-within-bound flag (the jump test's gate). 13: the
// jump test's scale and its delay line.
constexpr std::uint32_t kCheckpointVersion = 13;
}  // namespace

std::string SessionPipeline::Checkpoint() const {
  ArchiveWriter w;
  std::uint32_t magic = 0;
  std::memcpy(&magic, kCheckpointMagic, 4);
  w.U32(magic);
  w.U32(kCheckpointVersion);
  w.I64(samples_);
  w.F64(last_t_s_);
  w.I64(calibration_updates_seen_);
  w.I64(static_cast<std::int64_t>(states_.size()));
  for (ConvergenceState state : states_) w.I64(static_cast<std::int64_t>(state));
  w.I64(estimates_seen_);
  runner_->Save(&w);
  return Compress(w.Release());
}

Status SessionPipeline::Restore(const std::string& blob) {
  ACCELPOS_ASSIGN_OR_RETURN(const std::string payload, Decompress(blob));
  ArchiveReader r(payload);
  std::uint32_t magic = 0, version = 0, expected = 0;
  std::memcpy(&expected, kCheckpointMagic, 4);
  ACCELPOS_RETURN_IF_ERROR(r.U32(&magic, "magic"));
  if (magic != expected) return DataLoss("checkpoint: not an accelpos session checkpoint");
  ACCELPOS_RETURN_IF_ERROR(r.U32(&version, "version"));
  if (version != kCheckpointVersion) {
    return DataLoss(fmt::format("checkpoint: format version {} (this build reads {})", version,
                                kCheckpointVersion));
  }
  std::int64_t samples = 0, engines = 0;
  ACCELPOS_RETURN_IF_ERROR(r.I64(&samples, "samples"));
  ACCELPOS_RETURN_IF_ERROR(r.F64(&last_t_s_, "last t"));
  std::int64_t updates = 0;
  ACCELPOS_RETURN_IF_ERROR(r.I64(&updates, "calibration updates"));
  calibration_updates_seen_ = static_cast<int>(updates);
  ACCELPOS_RETURN_IF_ERROR(r.I64(&engines, "engines"));
  if (engines != static_cast<std::int64_t>(states_.size())) {
    return DataLoss("checkpoint: the engine list differs from the session's configuration");
  }
  samples_ = samples;
  for (ConvergenceState& s : states_) {
    std::int64_t state = 0;
    ACCELPOS_RETURN_IF_ERROR(r.I64(&state, "engine state"));
    if (state < 0 || state > static_cast<std::int64_t>(ConvergenceState::kDiverged)) {
      return DataLoss("checkpoint: bad engine state");
    }
    s = static_cast<ConvergenceState>(state);
  }
  std::int64_t seen = 0;
  ACCELPOS_RETURN_IF_ERROR(r.I64(&seen, "estimates seen"));
  estimates_seen_ = seen;
  ACCELPOS_RETURN_IF_ERROR(runner_->Load(&r));
  if (!r.AtEnd()) return DataLoss("checkpoint: trailing bytes");
  return Status::Ok();
}

std::vector<EngineOutcome> SessionPipeline::Results() {
  std::vector<EngineOutcome> out;
  for (size_t e = 0; e < runner_->engine_count(); ++e) {
    EngineOutcome o;
    o.engine = runner_->kind(e);
    auto run = runner_->Finish(e);
    if (run.ok()) {
      o.run = std::move(run).value();
    } else {
      o.status = run.status();
    }
    out.push_back(std::move(o));
  }
  return out;
}

Result<std::vector<EngineOutcome>> RunSessionOnRecording(const Recording& recording,
                                                         const Calibration& calibration,
                                                         const SessionOptions& options,
                                                         SessionSink* sink) {
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  ACCELPOS_ASSIGN_OR_RETURN(
      auto pipeline,
      SessionPipeline::Create(calibration, recording.header.units, recording.header.channels,
                              1.0 / time_base.median_dt_s, options));
  ACCELPOS_RETURN_IF_ERROR(
      pipeline->Push(recording.samples.data(), recording.samples.size(), sink));
  return pipeline->Results();
}

}  // namespace accelpos::session
