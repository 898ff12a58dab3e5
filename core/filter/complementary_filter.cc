#include "core/filter/complementary_filter.h"

#include <cmath>

#include <fmt/format.h>

namespace accelpos::filter {
namespace {

Result<signal::ButterworthDesign> DesignNotch(const ComplementaryFilterOptions& o) {
  signal::ButterworthOptions b;
  b.band = signal::FilterBand::kBandStop;
  b.order = o.notch_order;
  b.cutoff_hz = o.notch_hz - 0.5 * o.notch_bandwidth_hz;
  b.cutoff_high_hz = o.notch_hz + 0.5 * o.notch_bandwidth_hz;
  b.sample_rate_hz = o.sample_rate_hz;
  return signal::DesignButterworth(b);
}

signal::SavitzkyGolayOptions SgOptions(const ComplementaryFilterOptions& o) {
  signal::SavitzkyGolayOptions sg;
  sg.window_length = o.sg_window;
  sg.polynomial_order = o.sg_order;
  sg.delta_s = 1.0 / o.sample_rate_hz;
  return sg;
}

HfModelOptions HfModel(const ComplementaryFilterOptions& o) {
  HfModelOptions m;
  m.arma = *o.arma;
  m.q_s = o.EffectiveHfQ();
  m.measurement_variance = o.measurement_variance;
  return m;
}

ComplementaryFilterSummary BaseSummary(const ComplementaryFilterOptions& o) {
  ComplementaryFilterSummary s;
  s.latency_samples = o.latency_samples();
  s.sg_cutoff_hz =
      signal::SchaferCutoffNyquist(o.sg_order, o.sg_window / 2) * 0.5 * o.sample_rate_hz;
  s.hf_method = o.hf_method;
  s.hf_q = (o.hf_method == HfMethod::kKalman || o.hf_method == HfMethod::kWiener) ? o.EffectiveHfQ()
                                                                                  : 0.0;
  return s;
}

}  // namespace

const char* HfMethodName(HfMethod method) {
  switch (method) {
    case HfMethod::kPass:
      return "pass";
    case HfMethod::kDrop:
      return "drop";
    case HfMethod::kKalman:
      return "kalman";
    case HfMethod::kWiener:
      return "wiener";
  }
  return "?";
}

Status ComplementaryFilterOptions::Validate() const {
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz)) {
    return InvalidArgument("sample_rate_hz: must be > 0");
  }
  ACCELPOS_RETURN_IF_ERROR(SgOptions(*this).Validate());
  if (notch) {
    if (!(notch_bandwidth_hz > 0.0) || !(notch_hz - 0.5 * notch_bandwidth_hz > 0.0) ||
        !(notch_hz + 0.5 * notch_bandwidth_hz < 0.5 * sample_rate_hz)) {
      return InvalidArgument(
          "notch_hz/notch_bandwidth_hz: the stop band must lie within (0, Nyquist)");
    }
    if (notch_order < 1 || notch_order > signal::kMaxButterworthOrder / 2) {
      return InvalidArgument("notch_order: must be in [1, 8]");
    }
  }
  if (!std::isfinite(initial_offset_rad_s)) {
    return InvalidArgument("initial_offset_rad_s: must be finite");
  }
  if (hf_method == HfMethod::kKalman || hf_method == HfMethod::kWiener) {
    if (!arma) return InvalidArgument("arma: the HF Kalman/Wiener filter needs an ARMA model");
    ACCELPOS_RETURN_IF_ERROR(HfModel(*this).Validate());
  }
  if (!std::isfinite(hf_q)) return InvalidArgument("hf_q: must be finite");
  if (!(measurement_variance >= 0.0)) return InvalidArgument("measurement_variance: must be >= 0");
  return Status::Ok();
}

double ComplementaryFilterOptions::EffectiveHfQ() const {
  if (hf_q > 0.0) return hf_q;
  constexpr double kDefaultQOverSigma2 = 1e-3;  // see the field's comment
  return arma ? kDefaultQOverSigma2 * arma->sigma2 : 0.0;
}

ComplementaryFilterOptions ComplementaryFilterOptions::FromCalibration(const GyroCalibration& gyro,
                                                                       double sample_rate_hz) {
  ComplementaryFilterOptions o;
  o.sample_rate_hz = sample_rate_hz;
  std::optional<double> notch_hz;
  if (gyro.noise_model) {
    o.arma = gyro.noise_model->arma;
    notch_hz = gyro.noise_model->notch_hz;
  }
  if (gyro.filter) {
    o.sg_order = gyro.filter->sg_order;
    o.sg_window = gyro.filter->sg_window;
    o.notch_bandwidth_hz = gyro.filter->notch_bandwidth_hz;
    if (gyro.filter->notch_hz) notch_hz = gyro.filter->notch_hz;
    if (gyro.filter->hf_q) o.hf_q = *gyro.filter->hf_q;
  }
  o.notch = notch_hz.has_value();
  if (notch_hz) o.notch_hz = *notch_hz;
  o.hf_method = o.arma ? HfMethod::kKalman : HfMethod::kPass;
  return o;
}

Result<StreamingComplementaryFilter> StreamingComplementaryFilter::Create(
    const ComplementaryFilterOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (options.hf_method == HfMethod::kWiener) {
    return InvalidArgument("hf_method: the Wiener filter is batch only");
  }
  StreamingComplementaryFilter f;
  f.options_ = options;
  f.summary_ = BaseSummary(options);
  ACCELPOS_ASSIGN_OR_RETURN(signal::StreamingSavitzkyGolay sg,
                            signal::StreamingSavitzkyGolay::Create(SgOptions(options)));
  f.sg_.emplace(std::move(sg));
  f.latency_ = f.sg_->latency_samples();
  if (options.notch) {
    ACCELPOS_ASSIGN_OR_RETURN(signal::ButterworthDesign d, DesignNotch(options));
    ACCELPOS_ASSIGN_OR_RETURN(signal::SosFilter sos, signal::SosFilter::Create(d.sections));
    f.notch_.emplace(sos);
    f.summary_.notch_sections = static_cast<int>(d.sections.size());
  }
  if (options.hf_method == HfMethod::kKalman) {
    ACCELPOS_ASSIGN_OR_RETURN(HfKalmanFilter k, HfKalmanFilter::Create(HfModel(options)));
    f.summary_.kalman = k.summary();
    f.kalman_.emplace(k);
  }
  f.delay_.assign(f.latency_ + 1, 0.0);
  f.offset_rad_s_ = options.initial_offset_rad_s;
  f.summary_.message =
      fmt::format("latency {} samples, HF {}", f.latency_, HfMethodName(options.hf_method));
  return f;
}

void StreamingComplementaryFilter::Reset() {
  sg_->Reset();
  if (notch_) notch_->Reset();
  if (kalman_) kalman_->Reset();
  std::fill(delay_.begin(), delay_.end(), 0.0);
  delay_write_ = 0;
  notch_primed_ = false;
  offset_rad_s_ = options_.initial_offset_rad_s;
}

bool StreamingComplementaryFilter::Push(double omega_rad_s, ComplementaryFilterSample* out) {
  // delay_ holds the last latency_ + 1 inputs; after the write, the slot after the newest is
  // the oldest: the sample latency_ pushes earlier, the one the SG estimate belongs to.
  delay_[delay_write_] = omega_rad_s;
  delay_write_ = delay_write_ + 1 == static_cast<int>(delay_.size()) ? 0 : delay_write_ + 1;
  signal::SavitzkyGolayEstimate e;
  if (!sg_->Push(omega_rad_s, &e)) return false;
  const double delayed = delay_[delay_write_];
  double lf = e.value;
  const double hf = delayed - lf;
  if (notch_) {
    if (!notch_primed_) {
      notch_->ResetToSteadyState(lf);
      notch_primed_ = true;
    }
    lf = notch_->Process(lf);
  }
  if (options_.offset_correction) lf -= offset_rad_s_;
  double hf_out = hf;
  switch (options_.hf_method) {
    case HfMethod::kPass:
      break;
    case HfMethod::kDrop:
      hf_out = 0.0;
      break;
    case HfMethod::kKalman:
      hf_out = kalman_->Process(hf);
      break;
    case HfMethod::kWiener:
      break;  // refused by Create()
  }
  out->omega_rad_s = lf + hf_out;
  out->alpha_rad_s2 = e.first_derivative;
  out->lf_rad_s = lf;
  out->hf_rad_s = hf;
  out->hf_filtered_rad_s = hf_out;
  return true;
}

Result<ComplementaryFilterBatchResult> ComplementaryFilterBatch(
    const Eigen::Ref<const Eigen::VectorXd>& omega, const ComplementaryFilterOptions& options,
    const OffsetSchedule& offsets) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const Eigen::Index n = omega.size();
  if (n < options.sg_window) {
    return InvalidArgument(
        fmt::format("omega: {} samples, the SG window needs {}", n, options.sg_window));
  }
  if (!omega.allFinite()) return InvalidArgument("omega: contains NaN or inf");
  for (std::size_t i = 1; i < offsets.size(); ++i) {
    if (offsets[i].first < offsets[i - 1].first) {
      return InvalidArgument(fmt::format("offsets[{}]: indices must increase", i));
    }
  }
  ComplementaryFilterBatchResult r;
  r.summary = BaseSummary(options);
  const signal::SavitzkyGolayOptions sg = SgOptions(options);
  ACCELPOS_ASSIGN_OR_RETURN(signal::SavitzkyGolayBatchResult lf,
                            signal::SavitzkyGolayFilter(omega, sg, 0));
  ACCELPOS_ASSIGN_OR_RETURN(signal::SavitzkyGolayBatchResult d1,
                            signal::SavitzkyGolayFilter(omega, sg, 1));
  r.alpha_rad_s2 = std::move(d1.output);
  r.hf_rad_s = omega - lf.output;
  if (options.notch) {
    ACCELPOS_ASSIGN_OR_RETURN(signal::ButterworthDesign d, DesignNotch(options));
    if (n <= signal::DefaultSosFiltFiltPadlen(d.sections)) {
      return InvalidArgument("omega: too short for the band-stop's zero-phase padding");
    }
    ACCELPOS_ASSIGN_OR_RETURN(r.lf_rad_s, signal::SosFiltFilt(d.sections, lf.output));
    r.summary.notch_sections = static_cast<int>(d.sections.size());
  } else {
    r.lf_rad_s = std::move(lf.output);
  }
  if (options.offset_correction) {
    double current = options.initial_offset_rad_s;
    std::size_t next = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      while (next < offsets.size() && offsets[next].first <= i) current = offsets[next++].second;
      r.lf_rad_s(i) -= current;
    }
  }
  Eigen::VectorXd hf = r.hf_rad_s;
  if (options.hf_remove_mean) hf.array() -= hf.mean();
  switch (options.hf_method) {
    case HfMethod::kPass:
      r.hf_filtered_rad_s = hf;
      break;
    case HfMethod::kDrop:
      r.hf_filtered_rad_s = Eigen::VectorXd::Zero(n);
      break;
    case HfMethod::kKalman: {
      ACCELPOS_ASSIGN_OR_RETURN(HfKalmanFilter k, HfKalmanFilter::Create(HfModel(options)));
      r.summary.kalman = k.summary();
      r.hf_filtered_rad_s.resize(n);
      for (Eigen::Index i = 0; i < n; ++i) r.hf_filtered_rad_s(i) = k.Process(hf(i));
      break;
    }
    case HfMethod::kWiener: {
      ACCELPOS_ASSIGN_OR_RETURN(r.hf_filtered_rad_s, HfWiener(hf, HfModel(options)));
      break;
    }
  }
  r.omega_rad_s = r.lf_rad_s + r.hf_filtered_rad_s;
  r.summary.message = fmt::format("batch, HF {}", HfMethodName(options.hf_method));
  return r;
}

}  // namespace accelpos::filter
