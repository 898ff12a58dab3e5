// accelpos: the command-line client. Subcommands register themselves (command_registry.h).
#include <algorithm>
#include <cstdio>
#include <exception>
#include <map>

#include <CLI/CLI.hpp>

#include "client/command_registry.h"

namespace accelpos::cli {
std::vector<CommandEntry>& CommandRegistry() {
  static std::vector<CommandEntry> registry;
  return registry;
}
}  // namespace accelpos::cli

int main(int argc, char** argv) {
  using namespace accelpos::cli;
  CLI::App app{"accelpos: inertial sensors that find out where they are mounted"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "accelpos 0.1.0");
  auto& registry = CommandRegistry();
  std::sort(registry.begin(), registry.end(),
            [](const CommandEntry& a, const CommandEntry& b) { return a.name < b.name; });
  std::map<CLI::App*, std::function<int()>> runners;
  for (auto& entry : registry) {
    const size_t before = app.get_subcommands({}).size();
    auto run = entry.factory(app);
    auto subs = app.get_subcommands({});
    if (subs.size() > before) runners[subs.back()] = std::move(run);
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "accelpos: %s (see --help)\n", e.what());
    return kExitUsage;
  }
  for (auto& [sub, run] : runners) {
    if (sub->parsed()) {
      try {
        return run();
      } catch (const std::exception& e) {
        std::fprintf(stderr, "accelpos %s: %s\n", sub->get_name().c_str(), e.what());
        return kExitFailed;
      }
    }
  }
  return kExitUsage;
}
