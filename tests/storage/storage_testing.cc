#include "tests/storage/storage_testing.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace accelpos::storage::testing {

TempDir::TempDir() {
  const char* base = std::getenv("TMPDIR");
  std::string pattern = std::string(base != nullptr ? base : "/tmp") + "/accelpos-storage-XXXXXX";
  char* made = mkdtemp(pattern.data());
  EXPECT_NE(made, nullptr) << "mkdtemp failed for " << pattern;
  path_ = pattern;
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

Provenance ExampleProvenance(const std::string& method) {
  Provenance p;
  p.method = method;
  p.recording_sha256 = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08";
  p.samples = 120000;
  p.spread = 0.0021;
  p.created_at = "2026-01-01T00:00:00.000000Z";
  p.by = "accelpos calib compute";
  p.details = {{"segments", 4}, {"warnings", nlohmann::json::array({"short rest segment"})}};
  return p;
}

Calibration ExampleCalibration(const std::string& sensor_set) {
  Calibration c;
  c.sensor_set = sensor_set;
  c.raw_units = RawUnits::kVolts;
  GyroCalibration g;
  g.offset = 2.40733;
  g.offset_drift_per_s = 1.5e-6;
  g.offset_sigma = 0.0004;
  g.offset_provenance = ExampleProvenance("integral-correction");
  g.sensitivity_per_rad_s = 1.4324;
  g.sensitivity_sigma = 0.002;
  GyroNoiseModel noise;
  noise.arma = ArmaModel{2, 1, {0.61, -0.12}, {0.33}, 1.7e-6};
  noise.notch_hz = 12.5;
  noise.allan = {{"angle_random_walk_rad_per_sqrt_s", 3.1e-4}};
  noise.provenance = ExampleProvenance("noise-model");
  g.noise_model = noise;
  GyroFilterSettings filter;
  filter.sg_window = 201;
  filter.hf_q = 2.5e-7;
  g.filter = filter;
  c.gyro = g;

  AccelCalibration a1;
  a1.bias = Vec2(1.3582, 1.3477);
  a1.bias_sigma = Vec2(0.0003, 0.0004);
  a1.bias_provenance = ExampleProvenance("accel-bias");
  a1.sensitivity_per_g << -0.143378, -0.000160, -0.000160, -0.145368;
  c.accelerometers[0] = a1;
  AccelCalibration a2;
  a2.bias = Vec2(1.3594, 1.3550);
  a2.sensitivity_per_g << -0.145674, 0.000316, 0.000316, -0.144904;
  Mat2 s_sigma;
  s_sigma << 1e-4, 2e-5, 2e-5, 1.1e-4;
  a2.sensitivity_sigma = s_sigma;
  a2.sensitivity_provenance = ExampleProvenance("dual-position");
  a2.delta_rad = 0.0132;
  a2.delta_sigma_rad = 0.0007;
  a2.alignment_provenance = ExampleProvenance("alignment");
  c.accelerometers[1] = a2;
  return c;
}

SensorSet ExampleSensorSet(const std::string& id) {
  SensorSet s;
  s.id = id;
  s.description = "pendulum rig, lab 2";
  s.raw_units = RawUnits::kVolts;
  s.gravity_mps2 = kStandardGravityMps2;
  s.sensors = {
      {"a1", "ADXL203", "A-1001"}, {"a2", "ADXL203", "A-1002"}, {"gyro", "ADXRS614", "G-77"}};
  return s;
}

std::unique_ptr<SqliteStore> OpenStoreWithSet(const std::string& path, const StoreOptions& options,
                                              const std::string& sensor_set) {
  auto store = SqliteStore::Open(path, options);
  EXPECT_TRUE(store.ok()) << store.status().ToString();
  if (!store.ok()) return nullptr;
  const Status s = (*store)->CreateSensorSet(ExampleSensorSet(sensor_set));
  EXPECT_TRUE(s.ok()) << s.ToString();
  return std::move(store).value();
}

std::string ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

}  // namespace accelpos::storage::testing
