#include "tests/core/sim/sim_testing.h"

#include <cstring>

namespace accelpos::sim::testing {

namespace {

void Mix(std::uint64_t* h, double v) {
  unsigned char bytes[sizeof(double)];
  std::memcpy(bytes, &v, sizeof(double));
  for (unsigned char b : bytes) {
    *h ^= b;
    *h *= 0x100000001B3ULL;
  }
}

void MixSample(std::uint64_t* h, const Sample& s, const ChannelSet& ch) {
  Mix(h, s.t_s);
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    Mix(h, s.accel[k].x());
    Mix(h, s.accel[k].y());
  }
  if (ch.gyro) Mix(h, s.gyro);
  if (ch.encoder) Mix(h, s.encoder_rad);
  if (ch.temp_c) Mix(h, s.temp_c);
}

constexpr std::uint64_t kFnvOffset = 0xCBF29CE484222325ULL;

}  // namespace

std::uint64_t HashSamples(Simulator& sim) {
  std::uint64_t h = kFnvOffset;
  Sample s;
  while (sim.Next(&s)) MixSample(&h, s, sim.header().channels);
  return h;
}

std::uint64_t HashRecording(const Recording& recording) {
  std::uint64_t h = kFnvOffset;
  for (const auto& s : recording.samples) MixSample(&h, s, recording.header.channels);
  return h;
}

std::vector<Sample> Collect(Simulator& sim) {
  std::vector<Sample> out;
  out.reserve(static_cast<std::size_t>(sim.sample_count()));
  Sample s;
  while (sim.Next(&s)) out.push_back(s);
  return out;
}

}  // namespace accelpos::sim::testing
