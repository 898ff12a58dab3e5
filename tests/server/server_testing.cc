#include "tests/server/server_testing.h"

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <utility>

#include <gtest/gtest.h>
#include <unistd.h>

#include "core/io/calibration_json.h"
#include "server/sample_batch.h"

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

v1::GatewayMessage GatewayOpen(const std::string& sensor_set, const Calibration* calibration,
                               std::uint32_t estimate_every) {
  v1::GatewayMessage m;
  v1::SessionOpen* o = m.mutable_open();
  o->set_sensor_set(sensor_set);
  o->set_units(v1::UNITS_VOLTS);
  o->set_nominal_rate_hz(1000.0);
  o->set_create_sensor_set(true);
  o->add_engines("rls");
  if (estimate_every > 0) o->set_estimate_every_samples(estimate_every);
  if (calibration != nullptr) o->set_calibration_json(CalibrationToJson(*calibration));
  return m;
}

v1::GatewayMessage GatewayBatch(const std::vector<Sample>& samples, std::uint64_t seq,
                                std::size_t begin, std::size_t n) {
  v1::GatewayMessage m;
  v1::SampleBatch* b = m.mutable_batch();
  b->set_seq(seq);
  for (std::size_t i = begin; i < begin + n && i < samples.size(); ++i) {
    server::AppendSample(samples[i], b);
  }
  return m;
}

v1::GatewayMessage GatewayClose() {
  v1::GatewayMessage m;
  m.mutable_close();
  return m;
}

}  // namespace accelpos::server_testing
