#pragma once
// Discrete Fourier transform of any length, our own (core may not link an FFT library):
// iterative radix-2 for powers of two, Bluestein's chirp-z (via a power-of-two radix-2 of
// length >= 2n − 1) for every other length. Twiddles and chirps are computed directly with
// std::polar (no recurrences), the chirp argument reduced as k² mod 2n, so the error grows
// like O(log n · eps).

#include <complex>
#include <vector>

#include "core/common/status.h"

namespace accelpos::signal {

class Fft {
 public:
  static Result<Fft> Create(int n);

  // out_j = Σ_k in_k · exp(−2πi·jk/n) (numpy.fft.fft). in and out may be the same array.
  // Uses internal scratch: one Fft object per thread.
  void Forward(const std::complex<double>* in, std::complex<double>* out) const;
  // out_k = (1/n) Σ_j in_j · exp(+2πi·jk/n) (numpy.fft.ifft).
  void Inverse(const std::complex<double>* in, std::complex<double>* out) const;

  int size() const { return n_; }
  bool uses_bluestein() const { return !chirp_.empty(); }

 private:
  Fft() = default;
  void Radix2InPlace(std::complex<double>* data) const;  // length m_, forward

  int n_ = 0;
  int m_ = 0;                                  // radix-2 length (n_ or Bluestein's)
  std::vector<int> bit_reverse_;               // length m_
  std::vector<std::complex<double>> twiddle_;  // exp(−2πi k/m_), k < m_/2
  std::vector<std::complex<double>> chirp_;    // exp(−iπ k²/n), k < n (Bluestein only)
  std::vector<std::complex<double>> kernel_;   // FFT of conj(chirp) wrapped, divided by m_
  mutable std::vector<std::complex<double>> work_;
};

}  // namespace accelpos::signal
