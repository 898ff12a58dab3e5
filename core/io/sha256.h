#pragma once
// SHA-256 (FIPS 180-4) for provenance `recording_sha256` (formats.md, "Calibration (JSON)").
// Streaming: Update() any number of times, then Final() once. Small and dependency-free
// because core links Eigen, nlohmann-json and fmt only.

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/common/status.h"

namespace accelpos {

class Sha256 {
 public:
  using Digest = std::array<std::uint8_t, 32>;

  Sha256();
  void Update(const void* data, std::size_t size);
  void Update(std::string_view bytes) { Update(bytes.data(), bytes.size()); }
  // Pads and returns the digest; the object must not be updated afterwards (Reset() first).
  Digest Final();
  void Reset();

  static std::string ToHex(const Digest& digest);  // 64 lower-case hex characters

 private:
  void Compress(const std::uint8_t* block);

  std::array<std::uint32_t, 8> state_;
  std::array<std::uint8_t, 64> block_;
  std::size_t block_size_ = 0;
  std::uint64_t total_bytes_ = 0;
};

// Hex digest of a byte string.
std::string Sha256Hex(std::string_view bytes);
// Hex digest of a file's bytes, read in blocks (constant memory).
Result<std::string> Sha256FileHex(const std::string& path);

}  // namespace accelpos
