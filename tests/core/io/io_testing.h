#pragma once
// Shared fixtures of the io tests: a scratch directory and a realistic recording.

#include <filesystem>
#include <string>

#include "core/common/recording.h"

namespace accelpos::testing {

// A fresh directory under the system temp dir, removed with everything in it on destruction.
class ScratchDir {
 public:
  ScratchDir();
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
};

// A 1 kHz pendulum-like recording in volts (formats.md example values, a1 and a2, gyro,
// encoder) with `n` samples and measurement-noise-like digits.
Recording MakeRealisticRecording(int n, unsigned seed = 7);

void WriteTextFile(const std::string& path, const std::string& text);

}  // namespace accelpos::testing
