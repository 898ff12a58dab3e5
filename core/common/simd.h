#pragma once
// Run-time choice between a kernel's clones. The portable build targets baseline x86-64
// (SSE2); the hottest kernels also have an AVX2 clone (no FMA), chosen at their first call by
// the CPU: the EKFs' measurement update (positioning/sequential_update.h) and the
// Savitzky–Golay window's dot products (signal/savitzky_golay.h). Every clone performs the
// same IEEE operations in the same order (only the vector width differs, nothing is contracted
// into an FMA), so results are the same bits on every CPU (each kernel's test compares its
// clones): a checkpoint restored on another machine continues bit for bit.

namespace accelpos {

enum class SimdLevel { kBaseline, kAvx2 };

bool CpuSupports(SimdLevel level);
// AVX2 where the CPU has it, unless the environment sets ACCELPOS_SIMD=baseline (the
// benchmarks' A/B of the clones). Read at every call; the kernels call it once, at first use.
SimdLevel SelectedSimdLevel();
const char* SimdLevelName(SimdLevel level);  // "baseline", "avx2"

}  // namespace accelpos
