// `accelpos sim`: runs a named simulator scenario (scenarios.md) and writes
// DIR/recording.csv, DIR/calibration.json (the true calibration),
// DIR/calibration_perturbed.json (what a user would really have) and DIR/truth.json.
// The recording is streamed sample by sample, so the 1 h gyro_static scenario runs in
// constant memory.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "client/command_registry.h"
#include "core/io/calibration_json.h"
#include "core/io/file_util.h"
#include "core/io/recording_csv.h"
#include "core/sim/simulator.h"

namespace accelpos::cli {
namespace {

struct SimCliOptions {
  std::string scenario;
  std::uint64_t seed = 1;
  std::string out_dir;
  std::string units = "volts";
  std::optional<double> duration_s;
  std::optional<double> rate_hz;
  bool ideal = false;
  std::vector<std::string> without;  // imperfections switched off, by Imperfections field name
  int accelerometers = 2;
  bool mirror_a2 = false;
  std::optional<double> peak_rate_deg_s;
  std::string slip;  // "SENSOR:AT_S:DX:DY", empty: none
  bool list = false;
  bool json = false;
};

// --slip a2:20:0.03:-0.05 moves a2 by (0.03, -0.05) m (a1 axes) at t = 20 s. Relative to the
// drawn position, which the user does not know before the run.
Status ApplySlip(const std::string& text, sim::ScenarioOptions* o) {
  int sensor = 0;
  double at_s = 0.0, dx = 0.0, dy = 0.0;
  char tail = 0;
  if (std::sscanf(text.c_str(), "a%d:%lf:%lf:%lf%c", &sensor, &at_s, &dx, &dy, &tail) != 4) {
    return InvalidArgument("--slip: expected SENSOR:AT_S:DX_M:DY_M, e.g. a2:20:0.03:-0.05 (got '" +
                           text + "')");
  }
  ACCELPOS_ASSIGN_OR_RETURN(const sim::ScenarioSpec drawn, sim::BuildScenario(*o));
  if (sensor < 1 || sensor > static_cast<int>(drawn.placements.size())) {
    return InvalidArgument("--slip: sensor a" + std::to_string(sensor) + " is not in the scenario");
  }
  o->slip = sim::SensorSlip{sensor - 1, at_s,
                            drawn.placements[sensor - 1].p_from_joint_in_a1 + Vec2(dx, dy)};
  return Status::Ok();
}

// --without adc,drift: the scenario with those imperfections off and the others as the
// scenario has them (noisy keeps its noise scale), to see what one effect costs an estimator.
// The names are Imperfections' fields, as truth.json lists them.
constexpr std::pair<const char*, bool sim::Imperfections::*> kSwitches[] = {
    {"noise", &sim::Imperfections::noise},
    {"filters", &sim::Imperfections::filters},
    {"adc", &sim::Imperfections::adc},
    {"drift", &sim::Imperfections::drift},
    {"periodic", &sim::Imperfections::periodic},
    {"saturation", &sim::Imperfections::saturation},
    {"out_of_plane", &sim::Imperfections::out_of_plane},
    {"encoder_quantisation", &sim::Imperfections::encoder_quantisation}};

Status SwitchOff(const std::vector<std::string>& names, sim::ScenarioOptions* o) {
  ACCELPOS_ASSIGN_OR_RETURN(const sim::ScenarioSpec drawn, sim::BuildScenario(*o));
  sim::Imperfections on = drawn.imperfections;
  for (const std::string& name : names) {
    for (const auto& [switch_name, field] : kSwitches) {
      if (name == switch_name) on.*field = false;
    }
  }
  o->imperfections = on;
  return Status::Ok();
}

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "accelpos sim: %s: %s\n", what.c_str(), status.message().c_str());
  return kExitFailed;
}

int RunSim(const SimCliOptions& cli) {
  if (cli.list) {
    for (const auto& s : sim::ListScenarios()) {
      std::printf("%-14s %-11s %s\n", s.name.c_str(), s.calibration ? "calibration" : "positioning",
                  s.summary.c_str());
    }
    return kExitOk;
  }
  if (cli.scenario.empty() || cli.out_dir.empty()) {
    std::fprintf(stderr, "accelpos sim: --scenario and --out are required (see --help)\n");
    return kExitUsage;
  }
  sim::ScenarioOptions o;
  o.name = cli.scenario;
  o.seed = cli.seed;
  o.duration_s = cli.duration_s;
  o.rate_hz = cli.rate_hz;
  o.ideal = cli.ideal;
  o.accel_count = cli.accelerometers;
  o.mirror_a2 = cli.mirror_a2;
  if (cli.peak_rate_deg_s) o.peak_rate_rad_s = *cli.peak_rate_deg_s * sim::kDegToRad;
  o.units = cli.units == "si" ? RawUnits::kSi : RawUnits::kVolts;
  o.sensor_set = "sim-" + cli.scenario;
  if (!cli.without.empty()) {
    if (cli.ideal) {
      std::fprintf(stderr, "accelpos sim: --without and --ideal exclude each other\n");
      return kExitUsage;
    }
    if (Status v = SwitchOff(cli.without, &o); !v.ok()) {
      std::fprintf(stderr, "accelpos sim: %s\n", v.message().c_str());
      return kExitUsage;
    }
  }
  if (!cli.slip.empty()) {
    if (Status v = ApplySlip(cli.slip, &o); !v.ok()) {
      std::fprintf(stderr, "accelpos sim: %s\n", v.message().c_str());
      return kExitUsage;
    }
  }
  if (Status v = o.Validate(); !v.ok()) {
    std::fprintf(stderr, "accelpos sim: %s\n", v.message().c_str());
    return kExitUsage;
  }
  auto created = sim::Simulator::Create(o);
  if (!created.ok()) return Fail("scenario " + cli.scenario, created.status());
  sim::Simulator& simulator = *created;

  std::error_code ec;
  std::filesystem::create_directories(cli.out_dir, ec);
  if (ec) {
    std::fprintf(stderr, "accelpos sim: cannot create %s: %s\n", cli.out_dir.c_str(),
                 ec.message().c_str());
    return kExitFailed;
  }
  const std::filesystem::path dir(cli.out_dir);
  const std::string csv_path = (dir / "recording.csv").string();
  auto writer = RecordingCsvWriter::Open(csv_path, simulator.header());
  if (!writer.ok()) return Fail(csv_path, writer.status());
  Sample s;
  while (simulator.Next(&s)) {
    if (Status w = writer->Write(s); !w.ok()) return Fail(csv_path, w);
  }
  if (Status c = writer->Close(); !c.ok()) return Fail(csv_path, c);

  const std::string cal_path = (dir / "calibration.json").string();
  if (Status st = WriteCalibrationFile(cal_path, simulator.true_calibration()); !st.ok()) {
    return Fail(cal_path, st);
  }
  const std::string pert_path = (dir / "calibration_perturbed.json").string();
  if (Status st = WriteCalibrationFile(pert_path, simulator.perturbed_calibration()); !st.ok()) {
    return Fail(pert_path, st);
  }
  const std::string truth_path = (dir / "truth.json").string();
  if (Status st = WriteFileAtomically(truth_path, simulator.truth().dump(1) + "\n"); !st.ok()) {
    return Fail(truth_path, st);
  }
  if (cli.json) {
    const nlohmann::ordered_json j = {{"scenario", cli.scenario},
                                      {"seed", cli.seed},
                                      {"samples", simulator.sample_count()},
                                      {"rate_hz", simulator.rate_hz()},
                                      {"duration_s", simulator.spec().duration_s},
                                      {"recording", csv_path},
                                      {"calibration", cal_path},
                                      {"calibration_perturbed", pert_path},
                                      {"truth", truth_path}};
    std::printf("%s\n", j.dump().c_str());
    return kExitOk;
  }
  std::printf("%s: %lld samples at %g Hz (%.1f s) -> %s\n", cli.scenario.c_str(),
              static_cast<long long>(simulator.sample_count()), simulator.rate_hz(),
              simulator.spec().duration_s, cli.out_dir.c_str());
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(sim, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<SimCliOptions>();
  auto* cmd = app.add_subcommand(
      "sim", "Simulate a named scenario: recording, true and perturbed calibration, truth");
  cmd->footer(
      "Example: accelpos sim --scenario thesis --seed 1 --out out/thesis\n"
      "         accelpos solve out/thesis/recording.csv --calibration "
      "out/thesis/calibration_perturbed.json --truth out/thesis/truth.json\n"
      "Scenarios: accelpos sim --list");
  cmd->add_option("--scenario", options->scenario, "scenario name (see --list)");
  cmd->add_option("--seed", options->seed, "random seed (same seed, same bytes)")
      ->capture_default_str();
  cmd->add_option("--out", options->out_dir, "output directory (created if missing)");
  cmd->add_option("--units", options->units,
                  "volts (raw DAQ values) or si (m/s² in each sensor's axes, rad/s)")
      ->check(CLI::IsMember({"volts", "si"}))
      ->capture_default_str();
  cmd->add_option("--duration", options->duration_s,
                  "seconds (default: drawn from the scenario's range)");
  cmd->add_option("--rate", options->rate_hz, "sample rate in Hz (default 1000; gyro_static 500)");
  cmd->add_flag("--ideal", options->ideal,
                "every imperfection off: no noise, filters, ADC, drift, saturation");
  std::vector<std::string> switch_names;
  for (const auto& entry : kSwitches) switch_names.emplace_back(entry.first);
  cmd->add_option(
         "--without", options->without,
         fmt::format("imperfections to switch off, the others stay on (comma separated): {}",
                     fmt::join(switch_names, ", ")))
      ->delimiter(',')
      ->check(CLI::IsMember(switch_names));
  cmd->add_option("--accelerometers", options->accelerometers, "number of accelerometers, 1..8")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  cmd->add_option("--peak-rate", options->peak_rate_deg_s,
                  "positioning scenarios: peak rate limit in deg/s (gyro saturates at 75)");
  cmd->add_flag("--mirror-a2", options->mirror_a2, "mount a2 face down relative to a1");
  cmd->add_option("--slip", options->slip,
                  "SENSOR:AT_S:DX:DY: the sensor slips by (DX, DY) m (a1 axes) at AT_S s "
                  "(truth.json \"slip\" holds the geometry after it)");
  cmd->add_flag("--list", options->list, "list the scenarios, one line each");
  cmd->add_flag("--json", options->json, "one JSON object: what was written where");
  return [options] { return RunSim(*options); };
});

}  // namespace
}  // namespace accelpos::cli
