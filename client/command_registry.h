#pragma once
// Each CLI subcommand lives in its own client/cmd_<name>.cc and registers itself here, so
// adding a command touches no shared file:
//   ACCELPOS_REGISTER_COMMAND(sim, [](CLI::App& app) -> std::function<int()> { ... });
// The factory adds the subcommand to `app` and returns the function that runs it (its exit
// code: 0 ok, 1 failed, 2 usage, 3 server unreachable, 4 refused by the server).

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace accelpos::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailed = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitUnreachable = 3;
inline constexpr int kExitRefused = 4;

struct CommandEntry {
  std::string name;
  std::function<std::function<int()>(CLI::App&)> factory;
};

std::vector<CommandEntry>& CommandRegistry();

struct CommandRegistrar {
  CommandRegistrar(std::string name, std::function<std::function<int()>(CLI::App&)> factory) {
    CommandRegistry().push_back({std::move(name), std::move(factory)});
  }
};

}  // namespace accelpos::cli

// Variadic so that a lambda with top-level commas (captures, template arguments) passes whole.
#define ACCELPOS_REGISTER_COMMAND(name, ...) \
  static ::accelpos::cli::CommandRegistrar accelpos_command_registrar_##name(#name, __VA_ARGS__)
