#include "core/common/simd.h"

#include <cstdlib>
#include <string_view>

namespace accelpos {
namespace {

bool DetectAvx2() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") != 0;
#else
  return false;
#endif
}

}  // namespace

bool CpuSupports(SimdLevel level) {
  static const bool avx2 = DetectAvx2();
  return level == SimdLevel::kBaseline || avx2;
}

SimdLevel SelectedSimdLevel() {
  const char* forced = std::getenv("ACCELPOS_SIMD");
  if (forced != nullptr && std::string_view(forced) == "baseline") return SimdLevel::kBaseline;
  return CpuSupports(SimdLevel::kAvx2) ? SimdLevel::kAvx2 : SimdLevel::kBaseline;
}

const char* SimdLevelName(SimdLevel level) {
  return level == SimdLevel::kAvx2 ? "avx2" : "baseline";
}

}  // namespace accelpos
