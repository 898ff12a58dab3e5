// The streaming complementary filter allocates nothing per sample (gyro issue: "no allocation
// per sample"): every global operator new of this test binary is counted while the filter runs
// in steady state, and the count must stay 0. Counting is per thread and off outside the
// measured loop, so gtest and the other tests of the binary are unaffected.
#include <cmath>
#include <cstdlib>
#include <new>
#include <vector>

#include <gtest/gtest.h>

#include "core/filter/complementary_filter.h"
#include "tests/core/filter/filter_testing.h"

namespace {
thread_local bool g_counting = false;
thread_local long g_allocations = 0;

void* CountedAlloc(std::size_t n) {
  if (g_counting) ++g_allocations;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
}  // namespace

// Every form that allocates through malloc is replaced (the nothrow ones too: the library's
// std::get_temporary_buffer uses them, and their memory reaches the delete below, so a
// sanitizer would see a new/free mismatch otherwise). The aligned forms stay the library's,
// new and delete alike.
void* operator new(std::size_t n) { return CountedAlloc(n); }
void* operator new[](std::size_t n) { return CountedAlloc(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  if (g_counting) ++g_allocations;
  return std::malloc(n == 0 ? 1 : n);
}
void* operator new[](std::size_t n, const std::nothrow_t& tag) noexcept {
  return operator new(n, tag);
}
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace accelpos::filter {
namespace {

TEST(ComplementaryFilterAllocation, SteadyStateStreamingAllocatesNothing) {
  ComplementaryFilterOptions o;
  o.sample_rate_hz = 1000.0;  // every stage on: SG 301/4, band-stop, offset, Kalman on ARMA(2,1)
  o.arma = testing::Arma21();
  o.hf_method = HfMethod::kKalman;
  auto f = StreamingComplementaryFilter::Create(o);
  ASSERT_TRUE(f.ok()) << f.status().ToString();
  ComplementaryFilterSample out;
  // Warm-up: the rings fill and the band-stop primes (allocations at creation are allowed).
  constexpr int kWarmUp = 2000, kMeasured = 20000;
  for (int i = 0; i < kWarmUp; ++i) f->Push(0.01 * std::sin(0.01 * i), &out);
  f->SetOffset(0.002);  // a fresh offset arriving mid-stream
  g_allocations = 0;
  g_counting = true;
  int outputs = 0;
  for (int i = kWarmUp; i < kWarmUp + kMeasured; ++i) {
    outputs += f->Push(0.01 * std::sin(0.01 * i), &out) ? 1 : 0;
  }
  g_counting = false;
  EXPECT_EQ(outputs, kMeasured);
  EXPECT_EQ(g_allocations, 0) << "allocations in " << kMeasured << " pushes";
  // The counter works: a vector's growth is seen.
  g_counting = true;
  std::vector<double> grows;
  grows.push_back(1.0);
  g_counting = false;
  EXPECT_GE(g_allocations, 1);
}

}  // namespace
}  // namespace accelpos::filter
