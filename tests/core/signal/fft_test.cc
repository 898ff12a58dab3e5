#include "core/signal/fft.h"

#include <cmath>
#include <complex>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace accelpos::signal {
namespace {

using Complex = std::complex<double>;

// Against a direct O(n²) DFT in long double: FFT rounding is O(log n · eps) times the
// signal's l2 norm; 1e-12 relative to the largest bin covers n up to a few thousand.
constexpr double kFftRelTol = 1e-12;
// Forward then inverse of unit-variance data: two transforms' rounding, O(log n · eps).
constexpr double kRoundTripAbsTol = 1e-12;

std::vector<Complex> NaiveDft(const std::vector<Complex>& x) {
  const size_t n = x.size();
  std::vector<Complex> out(n);
  for (size_t j = 0; j < n; ++j) {
    std::complex<long double> s = 0.0L;
    for (size_t k = 0; k < n; ++k) {
      const long double arg = -2.0L * 3.141592653589793238462643383279L *
                              static_cast<long double>((j * k) % n) / static_cast<long double>(n);
      s += std::complex<long double>(x[k].real(), x[k].imag()) *
           std::complex<long double>(std::cos(arg), std::sin(arg));
    }
    out[j] = Complex(static_cast<double>(s.real()), static_cast<double>(s.imag()));
  }
  return out;
}

TEST(Fft, MatchesDirectDftForPowersOfTwoAndOtherLengths) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int n : {1, 2, 3, 5, 8, 12, 64, 100, 250, 256, 300, 1000, 1024}) {
    std::vector<Complex> x(n);
    for (auto& v : x) v = Complex(normal(rng), normal(rng));
    auto fft = Fft::Create(n);
    ASSERT_TRUE(fft.ok());
    EXPECT_EQ(fft->uses_bluestein(), (n & (n - 1)) != 0) << n;
    std::vector<Complex> got(n);
    fft->Forward(x.data(), got.data());
    const auto want = NaiveDft(x);
    double scale = 0.0, err = 0.0;
    for (int j = 0; j < n; ++j) {
      scale = std::max(scale, std::abs(want[j]));
      err = std::max(err, std::abs(got[j] - want[j]));
    }
    EXPECT_LT(err / scale, kFftRelTol) << "n = " << n;
    std::vector<Complex> back(n);
    fft->Inverse(got.data(), back.data());
    for (int k = 0; k < n; ++k) EXPECT_NEAR(std::abs(back[k] - x[k]), 0.0, kRoundTripAbsTol) << n;
  }
}

TEST(Fft, RejectsBadLength) { EXPECT_FALSE(Fft::Create(0).ok()); }

}  // namespace
}  // namespace accelpos::signal
