#include "core/common/simd.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

namespace accelpos {
namespace {

TEST(Simd, SelectsTheWidestLevelTheCpuSupportsUnlessTold) {
  EXPECT_TRUE(CpuSupports(SimdLevel::kBaseline));
  // A copy: setenv below may invalidate getenv's pointer.
  const char* env = std::getenv("ACCELPOS_SIMD");
  const bool was_set = env != nullptr;
  const std::string forced = was_set ? env : "";
  const bool baseline_forced = forced == "baseline";
  EXPECT_EQ(SelectedSimdLevel(), CpuSupports(SimdLevel::kAvx2) && !baseline_forced
                                     ? SimdLevel::kAvx2
                                     : SimdLevel::kBaseline);
  ASSERT_EQ(setenv("ACCELPOS_SIMD", "baseline", 1), 0);
  EXPECT_EQ(SelectedSimdLevel(), SimdLevel::kBaseline);
  if (was_set) {
    setenv("ACCELPOS_SIMD", forced.c_str(), 1);
  } else {
    unsetenv("ACCELPOS_SIMD");
  }
}

}  // namespace
}  // namespace accelpos
