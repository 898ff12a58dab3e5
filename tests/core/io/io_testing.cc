#include "tests/core/io/io_testing.h"

#include <cmath>
#include <fstream>
#include <numbers>
#include <random>

namespace accelpos::testing {

ScratchDir::ScratchDir() {
  std::random_device rd;
  dir_ = std::filesystem::temp_directory_path() /
         ("accelpos-io-test-" + std::to_string(rd()) + std::to_string(rd()));
  std::filesystem::create_directories(dir_);
}

ScratchDir::~ScratchDir() {
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

Recording MakeRealisticRecording(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise_v(0.0, 2e-4);  // DAQ noise, V
  Recording rec;
  rec.header.units = RawUnits::kVolts;
  rec.header.sensor_set = "pendulum-1";
  rec.header.metadata = {{"units", "volts"}, {"sensor_set", "pendulum-1"}, {"operator", "lab-2"}};
  rec.header.channels.gyro = true;
  rec.header.channels.encoder = true;
  rec.header.channels.accel[0] = rec.header.channels.accel[1] = true;
  for (int i = 0; i < n; ++i) {
    Sample s;
    s.t_s = i * 1e-3;
    const double psi = 0.8 * std::sin(2 * std::numbers::pi * 0.6 * s.t_s);
    s.encoder_rad = psi;
    s.gyro =
        2.40733 +
        1.4324 * 0.8 * 2 * std::numbers::pi * 0.6 * std::cos(2 * std::numbers::pi * 0.6 * s.t_s) +
        noise_v(rng);
    s.accel[0] = Vec2(1.3582 - 0.143 * std::sin(psi), 1.3477 - 0.145 * std::cos(psi)) +
                 Vec2(noise_v(rng), noise_v(rng));
    s.accel[1] = Vec2(1.3594 - 0.145 * std::sin(psi), 1.3550 - 0.144 * std::cos(psi)) +
                 Vec2(noise_v(rng), noise_v(rng));
    rec.samples.push_back(s);
  }
  return rec;
}

void WriteTextFile(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

}  // namespace accelpos::testing
