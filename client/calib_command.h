#pragma once
// `accelpos calib` is one CLI11 subcommand with sub-subcommands. cmd_calib.cc registers it
// (with the local `compute`); networked parts (net_calib.cc, built with the service) extend
// that same registration through CalibExtensions() instead of registering `calib` twice.
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace accelpos::cli {

// What `calib compute KIND RECORDING ...` was given (filled by CLI11 before any runner runs).
struct CalibComputeArgs {
  std::string kind;
  std::string recording;
  std::string calibration;
  std::string out;
  std::string report;
  double adc_step = -1.0;
  double gyro_saturation = -1.0;
  double sweep_window_s = 0.5;
  bool json = false;  // one JSON object per line, the last line the result
};

// Adds subcommands to `calib` (and options to `compute`) and returns the runner of what it
// added: it returns the exit code when one of its commands (or options, e.g. compute --store)
// was parsed, nullopt otherwise (then the next extension, or the local compute, runs).
using CalibExtension = std::function<std::function<std::optional<int>()>(
    CLI::App& calib, CLI::App& compute,
    const std::shared_ptr<const CalibComputeArgs>& compute_args)>;

inline std::vector<CalibExtension>& CalibExtensions() {
  static std::vector<CalibExtension> extensions;
  return extensions;
}

struct CalibExtensionRegistrar {
  explicit CalibExtensionRegistrar(CalibExtension extension) {
    CalibExtensions().push_back(std::move(extension));
  }
};

}  // namespace accelpos::cli
