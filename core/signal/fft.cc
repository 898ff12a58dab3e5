#include "core/signal/fft.h"

#include <algorithm>

#include <fmt/core.h>

namespace accelpos::signal {
namespace {
constexpr double kPi = 3.14159265358979323846;
using Complex = std::complex<double>;
}  // namespace

Result<Fft> Fft::Create(int n) {
  if (n < 1 || n > (1 << 26)) {
    return InvalidArgument(fmt::format("n: FFT length must be in [1, 2^26], got {}", n));
  }
  Fft f;
  f.n_ = n;
  const bool pow2 = (n & (n - 1)) == 0;
  int m = 1;
  while (m < (pow2 ? n : 2 * n - 1)) m <<= 1;
  f.m_ = m;
  int bits = 0;
  while ((1 << bits) < m) ++bits;
  f.bit_reverse_.resize(m);
  for (int i = 0; i < m; ++i) {
    int r = 0;
    for (int b = 0; b < bits; ++b) r |= ((i >> b) & 1) << (bits - 1 - b);
    f.bit_reverse_[i] = r;
  }
  f.twiddle_.resize(m / 2);
  for (int k = 0; k < m / 2; ++k) f.twiddle_[k] = std::polar(1.0, -2.0 * kPi * k / m);
  f.work_.resize(m);
  if (!pow2) {
    f.chirp_.resize(n);
    for (int k = 0; k < n; ++k) {
      const long long k2 = (static_cast<long long>(k) * k) % (2LL * n);
      f.chirp_[k] = std::polar(1.0, -kPi * static_cast<double>(k2) / n);
    }
    f.kernel_.assign(m, 0.0);
    f.kernel_[0] = std::conj(f.chirp_[0]);
    for (int k = 1; k < n; ++k) f.kernel_[k] = f.kernel_[m - k] = std::conj(f.chirp_[k]);
    f.Radix2InPlace(f.kernel_.data());
    for (Complex& c : f.kernel_) c /= m;
  }
  return f;
}

void Fft::Radix2InPlace(Complex* data) const {
  for (int i = 0; i < m_; ++i) {
    if (i < bit_reverse_[i]) std::swap(data[i], data[bit_reverse_[i]]);
  }
  for (int len = 2; len <= m_; len <<= 1) {
    const int half = len / 2, stride = m_ / len;
    for (int start = 0; start < m_; start += len) {
      for (int k = 0; k < half; ++k) {
        const Complex t = twiddle_[k * stride] * data[start + k + half];
        data[start + k + half] = data[start + k] - t;
        data[start + k] += t;
      }
    }
  }
}

void Fft::Forward(const Complex* in, Complex* out) const {
  if (chirp_.empty()) {
    std::copy(in, in + n_, work_.begin());
    Radix2InPlace(work_.data());
    std::copy(work_.begin(), work_.begin() + n_, out);
    return;
  }
  // Bluestein: X_j = c_j · Σ_k (x_k c_k) conj(c_{j−k}), the sum a circular convolution of
  // length m_ done by radix-2: conj(FFT(conj(FFT(a)·K))) / m_ is the inverse transform.
  for (int k = 0; k < n_; ++k) work_[k] = in[k] * chirp_[k];
  std::fill(work_.begin() + n_, work_.end(), Complex(0.0));
  Radix2InPlace(work_.data());
  for (int k = 0; k < m_; ++k) work_[k] = std::conj(work_[k] * kernel_[k]);
  Radix2InPlace(work_.data());
  for (int j = 0; j < n_; ++j) out[j] = std::conj(work_[j]) * chirp_[j];
}

void Fft::Inverse(const Complex* in, Complex* out) const {
  // ifft(y) = conj(fft(conj(y))) / n.
  std::vector<Complex> tmp(in, in + n_);
  for (Complex& c : tmp) c = std::conj(c);
  Forward(tmp.data(), out);
  for (int k = 0; k < n_; ++k) out[k] = std::conj(out[k]) / static_cast<double>(n_);
}

}  // namespace accelpos::signal
