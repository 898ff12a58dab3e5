// `accelpos analyze RECORDING [--calibration FILE] [--channel gyro|a1x|a1y|...] [--json]`:
// noise analysis of one channel over the static part of a recording (positioning-math.md
// §8): Welch PSD peaks, the overlapping Allan deviation with χ² error bars, the IEEE
// coefficients, the runs (stationarity) and Jarque–Bera tests, the ARMA candidates with
// their AIC and the selected model. With --json the last line is the noise-analysis JSON
// of formats.md.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include "client/cli_common.h"
#include "client/command_registry.h"
#include "core/common/sensor_model.h"
#include "core/io/recording_csv.h"
#include "core/noise/allan_coefficients.h"
#include "core/noise/noise_analysis.h"
#include "core/signal/static_detector.h"

namespace accelpos::cli {
namespace {

struct AnalyzeCliOptions {
  std::string recording;
  std::string calibration;
  std::string channel = "gyro";
  bool json = false;
  int max_arma_samples = 100000;
};

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "accelpos analyze: %s: %s\n", what.c_str(), status.message().c_str());
  return kExitFailed;
}

// Which channel: -1 gyro, else accelerometer index * 2 + axis.
std::optional<int> ParseChannel(const std::string& name) {
  if (name == "gyro") return -1;
  if (name.size() == 3 && name[0] == 'a' && name[1] >= '1' && name[1] <= '8' &&
      (name[2] == 'x' || name[2] == 'y')) {
    return (name[1] - '1') * 2 + (name[2] == 'y' ? 1 : 0);
  }
  return std::nullopt;
}

// The static part: one static period covering most of the data → all of it; otherwise
// the longest static period (the detector needs a1 and the gyro).
std::pair<std::size_t, std::size_t> StaticRange(const Recording& rec, double rate_hz,
                                                std::string* note) {
  const std::size_t n = rec.samples.size();
  const ChannelSet& ch = rec.header.channels;
  if (!ch.gyro || !ch.accel[0]) {
    *note = "no a1 or gyro column: the whole recording is taken as static";
    return {0, n};
  }
  signal::StaticDetectorOptions o;
  o.sample_rate_hz = rate_hz;
  auto r = signal::DetectStaticPeriods(rec.samples, ch, o);
  if (!r.ok() || r->periods.empty()) {
    *note = "no static period detected: the whole recording is used";
    return {0, n};
  }
  const auto it =
      std::max_element(r->periods.begin(), r->periods.end(),
                       [](const auto& a, const auto& b) { return a.samples() < b.samples(); });
  constexpr double kStaticRecordingFraction = 0.9;
  if (static_cast<double>(it->samples()) >= kStaticRecordingFraction * static_cast<double>(n)) {
    *note = "static recording: all samples used";
    return {0, n};
  }
  *note = fmt::format("longest static period used: [{:.3f}, {:.3f}] s", it->t_begin_s, it->t_end_s);
  return {static_cast<std::size_t>(it->begin_index), static_cast<std::size_t>(it->end_index + 1)};
}

nlohmann::json CoefficientsJson(const noise::IeeeNoiseCoefficients& c, bool gyro) {
  if (gyro) {
    return {{"quantization_q_rad", c.quantization_q_rad},
            {"angle_random_walk_n_rad_per_sqrt_s", c.angle_random_walk_n_rad_per_sqrt_s},
            {"bias_instability_b_rad_s", c.bias_instability_b_rad_s},
            {"rate_random_walk_k_rad_per_s_sqrt_s", c.rate_random_walk_k_rad_per_s_sqrt_s},
            {"rate_ramp_r_rad_s2", c.rate_ramp_r_rad_s2}};
  }
  // An accelerometer channel in m/s²: the same terms one derivative up.
  return {{"quantization_q_m_s", c.quantization_q_rad},
          {"velocity_random_walk_n_m_per_s_sqrt_s", c.angle_random_walk_n_rad_per_sqrt_s},
          {"bias_instability_b_m_s2", c.bias_instability_b_rad_s},
          {"acceleration_random_walk_k_m_per_s2_sqrt_s", c.rate_random_walk_k_rad_per_s_sqrt_s},
          {"ramp_r_m_s3", c.rate_ramp_r_rad_s2}};
}

int RunAnalyze(const AnalyzeCliOptions& cli) {
  const std::optional<int> channel = ParseChannel(cli.channel);
  if (!channel) {
    std::fprintf(stderr, "accelpos analyze: --channel: '%s' is not gyro or a<k>x/a<k>y\n",
                 cli.channel.c_str());
    return kExitUsage;
  }
  auto rec = ReadRecordingCsv(cli.recording);
  if (!rec.ok()) return Fail(cli.recording, rec.status());
  const ChannelSet& ch = rec->header.channels;
  const bool gyro = *channel < 0;
  const int accel = gyro ? 0 : *channel / 2;
  if (gyro ? !ch.gyro : !ch.accel[accel]) {
    std::fprintf(stderr, "accelpos analyze: recording has no column '%s'\n", cli.channel.c_str());
    return kExitFailed;
  }
  Calibration cal;
  if (auto rc = LoadCalibrationFor("analyze", cli.calibration, *rec, &cal)) return *rc;
  ChannelSet need;
  need.gyro = gyro;
  if (!gyro) need.accel[accel] = true;
  auto conv = SensorConverter::Create(cal, rec->header.units, need);
  if (!conv.ok()) return Fail("calibration", conv.status());
  auto tb = AnalyzeTimeBase(*rec);
  if (!tb.ok()) return Fail(cli.recording, tb.status());
  const double rate_hz = tb->rate_hz;

  std::string static_note;
  auto [first, last] = StaticRange(*rec, rate_hz, &static_note);
  // formats.md: nothing is computed across a gap (an Allan cluster or a PSD segment spanning
  // one would mix two unrelated stretches): the longest gap-free part of the range is used.
  const SampleRange part = LongestGapFreePart(*tb, {first, last});
  if (part.size() != last - first) {
    std::vector<std::string> inside;
    for (const Gap& g : tb->gaps) {
      if (g.index > first && g.index < last) inside.push_back(DescribeGap(g));
    }
    static_note +=
        fmt::format("; gap(s) at {}: only the longest gap-free part, samples [{}, {}), used",
                    fmt::join(inside, ", "), part.begin, part.end);
    first = part.begin;
    last = part.end;
  }
  std::vector<double> x;
  x.reserve(last - first);
  for (std::size_t i = first; i < last; ++i) {
    const Sample& s = rec->samples[i];
    x.push_back(gyro ? conv->OmegaRadPerS(s.gyro, s.t_s)
                     : conv->SpecificForceInSensor(accel, s.accel[accel])(*channel % 2));
  }
  if (x.size() < 1000) {
    std::fprintf(stderr, "accelpos analyze: only %zu static samples (need 1000)\n", x.size());
    return kExitFailed;
  }
  noise::NoiseAnalysisOptions nao;
  nao.sample_rate_hz = rate_hz;
  nao.max_arma_samples = static_cast<std::size_t>(cli.max_arma_samples);
  auto na = noise::AnalyzeNoise(x, nao);
  if (!na.ok()) return Fail("noise analysis", na.status());
  const double mean = na->mean;
  const std::string unit = gyro ? "rad/s" : "m/s^2";

  nlohmann::json out;
  out["format"] = "accelpos-noise-analysis-v1";
  out["channel"] = cli.channel;
  out["unit"] = unit;
  out["samples"] = x.size();
  out["rate_hz"] = rate_hz;
  out["mean"] = mean;
  out["static_part"] = static_note;
  if (!cli.json) {
    std::printf("%s: %s, %zu samples at %g Hz (%s)\nmean %.6g %s\n", cli.recording.c_str(),
                cli.channel.c_str(), x.size(), rate_hz, static_note.c_str(), mean, unit.c_str());
  }

  // PSD peaks (Welch, segments of NoiseAnalysisWelchSegment).
  nlohmann::json periodic = nlohmann::json::array();
  for (const auto& c : na->periodic.components) {
    periodic.push_back(
        {{"hz", c.frequency_hz}, {"amplitude", c.amplitude}, {"prominence", c.prominence}});
  }
  out["periodic"] = periodic;
  if (!cli.json) {
    std::printf("\nPSD peaks (Welch, nperseg %d):\n", na->welch_nperseg);
    for (const auto& p : periodic) {
      std::printf("  %8.4f Hz  amplitude %.4g %s\n", p["hz"].get<double>(),
                  p["amplitude"].get<double>(), unit.c_str());
    }
    if (periodic.empty()) std::printf("  none\n");
  }

  // Allan deviation (overlapping, octave τ grid) and the IEEE coefficients.
  nlohmann::json aj = nlohmann::json::array();
  if (!cli.json) {
    std::printf("\nAllan deviation (overlapping, %.1f %% intervals):\n",
                100 * nao.allan.confidence);
    std::printf("  %12s %14s %14s %14s %14s\n", "tau_s", "adev", "error", "lo", "hi");
  }
  for (const auto& p : na->allan.points) {
    const double err = 0.5 * (p.adev_hi - p.adev_lo);
    aj.push_back({{"tau_s", p.tau_s},
                  {"adev", p.adev},
                  {"error", err},
                  {"adev_lo", p.adev_lo},
                  {"adev_hi", p.adev_hi}});
    if (!cli.json) {
      std::printf("  %12.6g %14.6g %14.4g %14.6g %14.6g\n", p.tau_s, p.adev, err, p.adev_lo,
                  p.adev_hi);
    }
  }
  out["allan"] = aj;
  if (na->ieee_status.ok()) {
    out["coefficients"] = CoefficientsJson(na->ieee.Coefficients(), gyro);
    if (!cli.json) {
      std::printf("\nIEEE coefficients (NNLS):\n");
      for (const auto& [k, v] : out["coefficients"].items()) {
        std::printf("  %-44s %.6g\n", k.c_str(), v.get<double>());
      }
      if (na->ieee.white_noise_corner_hz > 0.0) {
        std::printf("  %-44s %.6g\n", "white-noise band limit (one pole), Hz",
                    na->ieee.white_noise_corner_hz);
      }
      for (const auto& st : na->ieee.sinusoids) {
        std::printf("  sinusoid %-35.4f amplitude %.6g %s\n", st.frequency_hz, st.amplitude_rad_s,
                    unit.c_str());
      }
    }
  } else {
    out["coefficients"] = nlohmann::json::object();
  }

  // Stationarity (runs test on group RMS) and normality.
  if (na->runs_status.ok()) {
    const auto& r = na->runs.runs;
    out["runs_test"] = {{"groups", r.n},
                        {"runs", r.runs},
                        {"mu_r", r.mu_r},
                        {"sigma_r", r.sigma_r},
                        {"kappa", r.kappa},
                        {"p_value", r.p_value},
                        {"lower_bound", r.lower_bound},
                        {"upper_bound", r.upper_bound},
                        {"stationary", r.accepted}};
  } else {
    out["runs_test"] = {{"error", na->runs_status.message()}};
  }
  if (na->normality_status.ok()) {
    const auto& jb = na->normality;
    out["normality"] = {{"jarque_bera", jb.statistic},
                        {"p_value", jb.p_value},
                        {"skewness", jb.skewness},
                        {"kurtosis", jb.kurtosis}};
  } else {
    out["normality"] = {{"error", na->normality_status.message()}};
  }
  if (!cli.json) {
    std::printf("\nRuns test: %s\nJarque-Bera: %s\n", out["runs_test"].dump().c_str(),
                out["normality"].dump().c_str());
  }

  // ARMA identification over the seed's candidates (on at most max_arma_samples).
  if (na->arma_status.ok()) {
    const auto& sel = na->arma;
    nlohmann::json cands = nlohmann::json::array();
    if (!cli.json) {
      std::printf("\nARMA candidates (%zu samples, AIC = -2 ln L + 2k):\n", na->arma_samples);
    }
    for (std::size_t i = 0; i < sel.fits.size(); ++i) {
      const auto& f = sel.fits[i];
      cands.push_back(
          {{"p", f.model.p}, {"q", f.model.q}, {"aic", f.aic}, {"sigma2", f.model.sigma2}});
      if (!cli.json) {
        std::printf("  ARMA(%d,%d)  AIC %.3f  sigma2 %.4g%s\n", f.model.p, f.model.q, f.aic,
                    f.model.sigma2, i == sel.best ? "  <- selected" : "");
      }
    }
    const auto& b = sel.fits[sel.best];
    out["arma"] = {{"p", b.model.p},   {"q", b.model.q},           {"ar", b.model.ar},
                   {"ma", b.model.ma}, {"sigma2", b.model.sigma2}, {"aic", b.aic}};
    out["arma_candidates"] = cands;
  } else {
    out["arma"] = nlohmann::json::object();
  }
  if (cli.json) {
    std::printf("%s\n", out.dump().c_str());
  }
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(analyze, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<AnalyzeCliOptions>();
  auto* cmd = app.add_subcommand("analyze",
                                 "Noise analysis of one channel: PSD peaks, Allan deviation, IEEE "
                                 "coefficients, runs/normality tests, ARMA identification");
  cmd->footer(
      "Example: accelpos sim --scenario gyro_static --duration 120 --seed 3 --out out/gs "
      "--units si\n"
      "         accelpos analyze out/gs/recording.csv --channel gyro --json\n"
      "Volts recordings need --calibration (converts to SI); SI recordings need none.");
  cmd->add_option("recording", options->recording, "recording CSV")->required();
  cmd->add_option("--calibration", options->calibration, "calibration JSON (volts -> SI)");
  cmd->add_option("--channel", options->channel, "gyro, a1x, a1y, a2x, ...")->capture_default_str();
  cmd->add_flag("--json", options->json, "print only the noise-analysis JSON (one line)");
  cmd->add_option("--max-arma-samples", options->max_arma_samples,
                  "samples used for the ARMA identification")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  return [options] { return RunAnalyze(*options); };
});

}  // namespace
}  // namespace accelpos::cli
