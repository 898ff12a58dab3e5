// `accelpos calib`: the calibration commands. This file registers `calib` and its local
// `compute KIND RECORDING [--calibration EXISTING] --out FILE`, which runs one calibration
// procedure (formats.md KIND list) and writes the existing calibration with the new
// components merged in (each with its provenance and sigma). The networked sub-subcommands
// (get, list, history, put, accept, pin, compute --store) come from net_calib.cc through
// CalibExtensions() (calib_command.h) when the service is built.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "client/calib_command.h"
#include "client/command_registry.h"
#include "core/calibration/compute.h"
#include "core/io/calibration_json.h"
#include "core/io/file_util.h"
#include "core/io/recording_csv.h"
#include "core/io/sha256.h"

namespace accelpos::cli {
namespace {

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "accelpos calib compute: %s: %s\n", what.c_str(), status.message().c_str());
  return kExitFailed;
}

int RunCompute(const CalibComputeArgs& cli) {
  if (cli.out.empty()) {
    // --store exists only when net_calib.cc is built (with the service).
    std::fprintf(stderr, "accelpos calib compute: --out FILE is required%s\n",
                 CalibExtensions().empty() ? "" : " (or --store --sensor-set ID)");
    return kExitUsage;
  }
  auto kind = calibration::ParseCalibrationKind(cli.kind);
  if (!kind.ok()) {
    std::fprintf(stderr, "accelpos calib compute: %s\n", kind.status().message().c_str());
    return kExitUsage;
  }
  auto rec = ReadRecordingCsv(cli.recording);
  if (!rec.ok()) return Fail(cli.recording, rec.status());
  auto sha = Sha256FileHex(cli.recording);
  if (!sha.ok()) return Fail(cli.recording, sha.status());
  std::optional<Calibration> existing;
  if (!cli.calibration.empty()) {
    auto c = ReadCalibrationFile(cli.calibration);
    if (!c.ok()) return Fail(cli.calibration, c.status());
    existing = std::move(c).value();
  }
  calibration::ComputeOptions o;
  o.recording_sha256 = *sha;
  o.adc_step = cli.adc_step;
  o.gyro_saturation_raw = cli.gyro_saturation;
  o.sweep_window_s = cli.sweep_window_s;
  auto out = calibration::ComputeCalibrationComponent(*kind, *rec, existing, o);
  if (!out.ok()) {
    std::fprintf(stderr, "accelpos calib compute: %s\n", out.status().message().c_str());
    return kExitFailed;
  }
  if (Status st = WriteCalibrationFile(cli.out, out->calibration); !st.ok()) {
    return Fail(cli.out, st);
  }
  if (!cli.report.empty()) {
    if (Status st = WriteFileAtomically(cli.report, out->report.dump(1) + "\n"); !st.ok()) {
      return Fail(cli.report, st);
    }
  }
  if (cli.json) {
    std::printf("%s\n", out->report.dump().c_str());
    std::printf("%s\n", CalibrationToJsonValue(out->calibration).dump().c_str());
    return kExitOk;
  }
  std::printf("%s: %s -> %s\n", cli.kind.c_str(), cli.recording.c_str(), cli.out.c_str());
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(calib, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<CalibComputeArgs>();
  auto* calib =
      app.add_subcommand("calib", "Sensor calibrations: compute, and the server's versions");
  calib->require_subcommand(1);
  auto* compute = calib->add_subcommand(
      "compute", "Compute one calibration component from a recording, merged into EXISTING");
  compute->footer(fmt::format(
      "KIND: {}\nExample: accelpos calib compute dual-position rec.csv --calibration cal.json "
      "--out cal2.json",
      fmt::join(calibration::CalibrationKindNames(), ", ")));
  compute->add_option("KIND", options->kind, "calibration procedure")->required();
  compute->add_option("RECORDING", options->recording, "recording CSV")->required();
  compute->add_option("--calibration", options->calibration,
                      "existing calibration JSON: the start (converts volts) and merge target");
  compute->add_option("--out", options->out, "output calibration JSON (required unless --store)");
  compute->add_option("--report", options->report, "write what was found (JSON) to this file");
  compute->add_option("--adc-step", options->adc_step,
                      "ADC step in raw units (default: 20 V/2^14 for volts, 0 for si)");
  compute->add_option("--gyro-saturation", options->gyro_saturation,
                      "gyro |V - offset| at saturation, raw units (default: 75 deg/s)");
  compute
      ->add_option("--sweep-window", options->sweep_window_s, "window of the sweep regression, s")
      ->capture_default_str();
  compute->add_flag("--json", options->json,
                    "one JSON object per line: what was found (the report), then the calibration "
                    "written (the last line)");
  std::vector<std::function<std::optional<int>()>> extension_runners;
  for (const auto& extension : CalibExtensions()) {
    extension_runners.push_back(extension(*calib, *compute, options));
  }
  return [options, calib, compute, extension_runners]() -> int {
    for (const auto& run : extension_runners) {
      if (std::optional<int> code = run()) return *code;
    }
    if (compute->parsed()) return RunCompute(*options);
    std::fprintf(stderr, "%s", calib->help().c_str());
    return kExitUsage;
  };
});

}  // namespace
}  // namespace accelpos::cli
