// `accelpos filter RECORDING [--calibration FILE] --out FILTERED.csv`: the complementary-
// filtered gyro (seed Figure 5-3, core/filter/complementary_filter.h, batch: zero-phase
// band-stop) and the Savitzky–Golay angular acceleration, written as the extra columns
// `omega_filtered_rad_s`, `alpha_filtered_rad_s2` (formats.md) beside the input columns.
// The core CSV writer writes the canonical columns only, so this file has its own small
// writer with the same comment block and the same shortest round-trip number form
// (std::to_chars); the core reader ignores the extra columns.
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "client/cli_common.h"
#include "client/command_registry.h"
#include "core/common/sensor_model.h"
#include "core/filter/complementary_filter.h"
#include "core/io/file_util.h"
#include "core/io/recording_csv.h"
#include "core/noise/arma_fit.h"
#include "core/noise/noise_analysis.h"
#include "core/signal/psd.h"
#include "core/signal/savitzky_golay.h"
#include "core/signal/static_detector.h"

namespace accelpos::cli {
namespace {

struct FilterCliOptions {
  std::string recording;
  std::string calibration;
  std::string out;
  bool no_offset = false;
  bool json = false;
};

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "accelpos filter: %s: %s\n", what.c_str(), status.message().c_str());
  return kExitFailed;
}

void AppendNumber(double v, std::string* out) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out->append(buf, r.ptr);
}

std::string FilteredCsv(const Recording& rec, const Eigen::VectorXd& omega,
                        const Eigen::VectorXd& alpha) {
  const RecordingHeader& h = rec.header;
  std::string out = "# accelpos-recording v1\n# units: ";
  out += RawUnitsName(h.units);
  out += '\n';
  if (!h.sensor_set.empty()) out += "# sensor_set: " + h.sensor_set + "\n";
  for (const auto& [key, value] : h.metadata) {
    if (key == "units" || key == "sensor_set") continue;
    out.append("# ").append(key).append(": ").append(value).append("\n");
  }
  const std::vector<std::string> cols = CanonicalColumns(h.channels);
  for (const auto& c : cols) out += c + ",";
  out += "omega_filtered_rad_s,alpha_filtered_rad_s2\n";
  const ChannelSet& ch = h.channels;
  for (std::size_t i = 0; i < rec.samples.size(); ++i) {
    const Sample& s = rec.samples[i];
    AppendNumber(s.t_s, &out);
    for (int k = 0; k < kMaxAccelerometers; ++k) {
      if (!ch.accel[k]) continue;
      out += ',';
      AppendNumber(s.accel[k].x(), &out);
      out += ',';
      AppendNumber(s.accel[k].y(), &out);
    }
    if (ch.gyro) {
      out += ',';
      AppendNumber(s.gyro, &out);
    }
    if (ch.encoder) {
      out += ',';
      AppendNumber(s.encoder_rad, &out);
    }
    if (ch.temp_c) {
      out += ',';
      AppendNumber(s.temp_c, &out);
    }
    out += ',';
    AppendNumber(omega(static_cast<Eigen::Index>(i)), &out);
    out += ',';
    AppendNumber(alpha(static_cast<Eigen::Index>(i)), &out);
    out += '\n';
  }
  return out;
}

int RunFilter(const FilterCliOptions& cli) {
  auto rec = ReadRecordingCsv(cli.recording);
  if (!rec.ok()) return Fail(cli.recording, rec.status());
  const ChannelSet& ch = rec->header.channels;
  if (!ch.gyro) {
    std::fprintf(stderr, "accelpos filter: recording has no column 'gyro'\n");
    return kExitFailed;
  }
  Calibration cal;
  if (auto rc = LoadCalibrationFor("filter", cli.calibration, *rec, &cal)) return *rc;
  ChannelSet need;
  need.gyro = true;
  auto conv = SensorConverter::Create(cal, rec->header.units, need);
  if (!conv.ok()) return Fail("calibration", conv.status());
  auto tb = AnalyzeTimeBase(*rec);
  if (!tb.ok()) return Fail(cli.recording, tb.status());
  const double rate_hz = tb->rate_hz;
  const std::size_t n = rec->samples.size();
  Eigen::VectorXd omega(static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    omega(static_cast<Eigen::Index>(i)) =
        conv->OmegaRadPerS(rec->samples[i].gyro, rec->samples[i].t_s);
  }

  filter::ComplementaryFilterOptions o =
      cal.gyro ? filter::ComplementaryFilterOptions::FromCalibration(*cal.gyro, rate_hz)
               : filter::ComplementaryFilterOptions{};
  o.sample_rate_hz = rate_hz;
  // formats.md: the two sides of a gap are separate stretches (no filtering or
  // differentiation across it), each filtered on its own.
  const std::vector<SampleRange> stretches = GapFreeStretches(*tb, n);
  for (std::size_t k = 0; k < stretches.size(); ++k) {
    if (o.sg_window > static_cast<int>(stretches[k].size())) {
      std::fprintf(stderr,
                   "accelpos filter: samples [%zu, %zu)%s: %zu samples, the SG window needs %d\n",
                   stretches[k].begin, stretches[k].end,
                   stretches.size() > 1 ? " (a stretch between gaps)" : "", stretches[k].size(),
                   o.sg_window);
      return kExitFailed;
    }
  }

  // Static periods: fresh offsets (the mean rate of each hold, applied from its start) and,
  // when the calibration has no noise model, the data for an ARMA(2,1) fit of the HF noise.
  filter::OffsetSchedule offsets;
  std::pair<std::int64_t, std::int64_t> first_static{0, std::min<std::int64_t>(n, 2 * rate_hz)};
  // The longest static period, for the periodic error's frequency (none: no notch is guessed).
  std::pair<std::int64_t, std::int64_t> longest_static{0, 0};
  if (ch.accel[0]) {
    signal::StaticDetectorOptions so;
    so.sample_rate_hz = rate_hz;
    auto det = signal::DetectStaticPeriods(rec->samples, ch, so);
    if (det.ok() && !det->periods.empty()) {
      first_static = {det->periods[0].begin_index, det->periods[0].end_index + 1};
      for (const auto& p : det->periods) {
        if (p.end_index + 1 - p.begin_index > longest_static.second - longest_static.first) {
          longest_static = {p.begin_index, p.end_index + 1};
        }
      }
      for (const auto& p : det->periods) {
        const double t_mid = 0.5 * (p.t_begin_s + p.t_end_s);
        offsets.emplace_back(p.begin_index, conv->OmegaRadPerS(p.mean_gyro, t_mid));
      }
    }
  }
  // The band-stop sits at the gyro's periodic error: the calibration's notch frequency, else
  // the strongest periodic component of the longest static period (Welch + peak finder, as
  // `accelpos analyze` reports it), else none rather than a guessed frequency.
  const bool notch_from_calibration =
      cal.gyro && ((cal.gyro->noise_model && cal.gyro->noise_model->notch_hz) ||
                   (cal.gyro->filter && cal.gyro->filter->notch_hz));
  std::string notch_note = "from the calibration";
  if (!notch_from_calibration) {
    o.notch = false;
    notch_note = longest_static.second > longest_static.first
                     ? "no periodic component found in the longest static period"
                     : "no static period to look for a periodic component in";
    const SampleRange longest =
        LongestGapFreePart(*tb, {static_cast<std::size_t>(longest_static.first),
                                 static_cast<std::size_t>(longest_static.second)});
    signal::WelchOptions wo;
    wo.sample_rate_hz = rate_hz;
    wo.nperseg = noise::NoiseAnalysisWelchSegment(longest.size());
    if (longest.size() >= 2 * static_cast<std::size_t>(wo.nperseg)) {
      const Eigen::VectorXd x = omega
                                    .segment(static_cast<Eigen::Index>(longest.begin),
                                             static_cast<Eigen::Index>(longest.size()))
                                    .array() -
                                omega
                                    .segment(static_cast<Eigen::Index>(longest.begin),
                                             static_cast<Eigen::Index>(longest.size()))
                                    .mean();
      auto psd = signal::Welch(x, wo);
      if (psd.ok()) {
        auto peaks = signal::FindPeriodicComponents(*psd, signal::PeakFinderOptions{});
        if (peaks.ok() && !peaks->components.empty()) {
          o.notch = true;
          o.notch_hz = peaks->components.front().frequency_hz;
          notch_note =
              fmt::format("detected in the static samples [{}, {})", longest.begin, longest.end);
        }
      }
    }
  }
  o.offset_correction = !cli.no_offset && !offsets.empty();
  std::string model_note = "ARMA from the calibration";
  if (!o.arma) {
    filter::ComplementaryFilterOptions split = o;
    split.hf_method = filter::HfMethod::kPass;
    split.notch = false;
    const SampleRange fit_range =
        LongestGapFreePart(*tb, {static_cast<std::size_t>(first_static.first),
                                 static_cast<std::size_t>(first_static.second)});
    const auto a = static_cast<Eigen::Index>(fit_range.begin);
    const auto len = static_cast<Eigen::Index>(fit_range.size());
    if (len >= o.sg_window) {
      auto r = filter::ComplementaryFilterBatch(omega.segment(a, len), split);
      if (r.ok()) {
        std::vector<double> hf(r->hf_rad_s.data(), r->hf_rad_s.data() + r->hf_rad_s.size());
        auto fit = noise::FitArma(hf, 2, 1, noise::ArmaFitOptions{});
        if (fit.ok()) {
          o.arma = fit->model;
          o.hf_method = filter::HfMethod::kKalman;
          model_note = fmt::format("ARMA(2,1) fitted on {} static samples", len);
        }
      }
    }
    if (!o.arma) model_note = "no ARMA model: HF passed unfiltered";
  }
  Eigen::VectorXd omega_filtered(static_cast<Eigen::Index>(n));
  Eigen::VectorXd alpha_filtered(static_cast<Eigen::Index>(n));
  for (const SampleRange& stretch : stretches) {
    // The stretch's own schedule, indices from its start; the offset in force where it
    // begins (the last fresh offset before it) applies from its first sample.
    filter::OffsetSchedule local;
    std::optional<double> carried;
    for (const auto& [index, offset] : offsets) {
      const auto i = static_cast<std::size_t>(index);
      if (i <= stretch.begin) {
        carried = offset;
      } else if (i < stretch.end) {
        local.emplace_back(static_cast<std::int64_t>(i - stretch.begin), offset);
      }
    }
    if (carried) local.insert(local.begin(), {0, *carried});
    const auto begin = static_cast<Eigen::Index>(stretch.begin);
    const auto size = static_cast<Eigen::Index>(stretch.size());
    auto r = filter::ComplementaryFilterBatch(omega.segment(begin, size), o, local);
    if (!r.ok()) {
      return Fail(fmt::format("filter, samples [{}, {})", stretch.begin, stretch.end), r.status());
    }
    omega_filtered.segment(begin, size) = r->omega_rad_s;
    alpha_filtered.segment(begin, size) = r->alpha_rad_s2;
  }
  const Status st = WriteFileAtomically(cli.out, FilteredCsv(*rec, omega_filtered, alpha_filtered));
  if (!st.ok()) return Fail(cli.out, st);
  // The SG low-pass's −3 dB point both ways (gyro issue): Schafer's formula and the first
  // frequency where the computed response falls to 1/√2.
  signal::SavitzkyGolayOptions sg;
  sg.window_length = o.sg_window;
  sg.polynomial_order = o.sg_order;
  sg.delta_s = 1.0 / rate_hz;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto schafer = signal::SchaferCutoffHz(sg, rate_hz);
  const auto computed = signal::SavitzkyGolayCutoffHz(sg, rate_hz);
  const double schafer_hz = schafer.ok() ? *schafer : nan;
  const double computed_hz = computed.ok() && computed->converged ? computed->cutoff_hz : nan;
  if (cli.json) {
    const nlohmann::ordered_json j = {
        {"recording", cli.recording},
        {"out", cli.out},
        {"samples", n},
        {"gap_free_stretches", stretches.size()},
        {"sg_window", o.sg_window},
        {"sg_order", o.sg_order},
        {"sg_cutoff_hz_computed", computed_hz},
        {"sg_cutoff_hz_schafer", schafer_hz},
        {"notch_hz", o.notch ? nlohmann::ordered_json(o.notch_hz) : nlohmann::ordered_json()},
        {"notch", notch_note},
        {"hf_method", filter::HfMethodName(o.hf_method)},
        {"hf_model", model_note},
        {"fresh_offsets", offsets.size()}};
    std::printf("%s\n", j.dump().c_str());
    return kExitOk;
  }
  std::printf(
      "%s: %zu samples filtered in %zu gap-free stretch(es) (SG %d/%d, -3 dB at %.3f Hz "
      "computed, %.3f Hz Schafer; notch %s, HF %s; %s; %zu fresh offsets) -> %s\n",
      cli.recording.c_str(), n, stretches.size(), o.sg_window, o.sg_order, computed_hz, schafer_hz,
      o.notch ? fmt::format("{:.4g} Hz {}", o.notch_hz, notch_note).c_str()
              : fmt::format("off: {}", notch_note).c_str(),
      filter::HfMethodName(o.hf_method), model_note.c_str(), offsets.size(), cli.out.c_str());
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(filter, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<FilterCliOptions>();
  auto* cmd = app.add_subcommand(
      "filter", "Complementary-filter the gyro: adds omega_filtered_rad_s, alpha_filtered_rad_s2");
  cmd->footer(
      "Example: accelpos sim --scenario thesis --seed 1 --out out/thesis --units si\n"
      "         accelpos filter out/thesis/recording.csv --out out/thesis/filtered.csv\n"
      "The filter settings (gyro.filter, gyro.noise_model) come from --calibration; without a\n"
      "noise model an ARMA(2,1) is fitted on the first static hold.");
  cmd->add_option("recording", options->recording, "recording CSV")->required();
  cmd->add_option("--calibration", options->calibration, "calibration JSON");
  cmd->add_option("--out", options->out, "filtered CSV to write")->required();
  cmd->add_flag("--no-offset", options->no_offset,
                "do not subtract the static periods' fresh offsets");
  cmd->add_flag("--json", options->json, "one JSON object: what was filtered and how");
  return [options] { return RunFilter(*options); };
});

}  // namespace
}  // namespace accelpos::cli
