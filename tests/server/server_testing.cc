#include "tests/server/server_testing.h"

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <utility>

#include <gtest/gtest.h>
#include <unistd.h>

namespace accelpos::server_testing {

std::string TempDbPath(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("accelpos_server_tests_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto path = dir / (name + ".sqlite");
  std::filesystem::remove(path);
  return path.string();
}

const sim::SimulationOutput& CachedThesis(std::uint64_t seed, double duration_s) {
  static std::mutex mu;
  static std::map<std::pair<std::uint64_t, double>, std::unique_ptr<sim::SimulationOutput>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto& slot = cache[{seed, duration_s}];
  if (!slot) {
    sim::ScenarioOptions options;
    options.name = "thesis";
    options.seed = seed;
    options.duration_s = duration_s;
    auto out = sim::Simulate(options);
    EXPECT_TRUE(out.ok()) << out.status().ToString();
    slot = std::make_unique<sim::SimulationOutput>(out.ok() ? std::move(out).value()
                                                            : sim::SimulationOutput{});
  }
  return *slot;
}

}  // namespace accelpos::server_testing
