#include "core/signal/savitzky_golay.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>

#include <fmt/core.h>
#include <Eigen/QR>
#if defined(__SSE2__)
#include <emmintrin.h>
#include <immintrin.h>
#endif

namespace accelpos::signal {
namespace {

constexpr double kPi = 3.14159265358979323846;

double Factorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

// Vandermonde V(k, j) = u_k^j with u_k = (k − centre)/scale, so |u| <= 1 and the QR stays
// well conditioned even for window 301 (unscaled, x^4 would reach 5e8).
Eigen::MatrixXd ScaledVandermonde(int window, int order, double centre, double scale) {
  Eigen::MatrixXd v(window, order + 1);
  for (int k = 0; k < window; ++k) {
    const double u = (k - centre) / scale;
    double p = 1.0;
    for (int j = 0; j <= order; ++j) {
      v(k, j) = p;
      p *= u;
    }
  }
  return v;
}

double DiagonalConditionEstimate(const Eigen::HouseholderQR<Eigen::MatrixXd>& qr) {
  const Eigen::VectorXd d = qr.matrixQR().diagonal().cwiseAbs();
  return d.minCoeff() > 0.0 ? d.maxCoeff() / d.minCoeff() : std::numeric_limits<double>::infinity();
}

Status ValidateDeriv(int deriv) {
  if (deriv < 0) return InvalidArgument(fmt::format("deriv: must be >= 0, got {}", deriv));
  return Status::Ok();
}

// Eight independent accumulators per output (four SSE2 registers of two lanes): separate
// dependency chains hide the add latency, x is loaded once for both outputs, and no sum is
// reassociated differently between the one- and two-output variants: kTwo = false computes
// exactly the same lanes for c0 (SingleDot == DualDot's first output, bit for bit). SSE2 is
// part of the x86-64 baseline (portable build); other targets use the scalar twin.
#if defined(__SSE2__)
template <bool kTwo>
inline void DotKernel(const double* __restrict x, const double* __restrict c0,
                      const double* __restrict c1, int n, double* out0, double* out1) {
  __m128d a0 = _mm_setzero_pd(), a1 = a0, a2 = a0, a3 = a0;
  __m128d b0 = a0, b1 = a0, b2 = a0, b3 = a0;
  int k = 0;
  for (; k + 8 <= n; k += 8) {
    const __m128d x0 = _mm_loadu_pd(x + k), x1 = _mm_loadu_pd(x + k + 2);
    const __m128d x2 = _mm_loadu_pd(x + k + 4), x3 = _mm_loadu_pd(x + k + 6);
    a0 = _mm_add_pd(a0, _mm_mul_pd(x0, _mm_loadu_pd(c0 + k)));
    a1 = _mm_add_pd(a1, _mm_mul_pd(x1, _mm_loadu_pd(c0 + k + 2)));
    a2 = _mm_add_pd(a2, _mm_mul_pd(x2, _mm_loadu_pd(c0 + k + 4)));
    a3 = _mm_add_pd(a3, _mm_mul_pd(x3, _mm_loadu_pd(c0 + k + 6)));
    if constexpr (kTwo) {
      b0 = _mm_add_pd(b0, _mm_mul_pd(x0, _mm_loadu_pd(c1 + k)));
      b1 = _mm_add_pd(b1, _mm_mul_pd(x1, _mm_loadu_pd(c1 + k + 2)));
      b2 = _mm_add_pd(b2, _mm_mul_pd(x2, _mm_loadu_pd(c1 + k + 4)));
      b3 = _mm_add_pd(b3, _mm_mul_pd(x3, _mm_loadu_pd(c1 + k + 6)));
    }
  }
  double lanes[2];
  _mm_storeu_pd(lanes, _mm_add_pd(_mm_add_pd(a0, a2), _mm_add_pd(a1, a3)));
  double s0 = lanes[0] + lanes[1];
  double s1 = 0.0;
  if constexpr (kTwo) {
    _mm_storeu_pd(lanes, _mm_add_pd(_mm_add_pd(b0, b2), _mm_add_pd(b1, b3)));
    s1 = lanes[0] + lanes[1];
  }
  for (; k < n; ++k) {
    s0 += x[k] * c0[k];
    if constexpr (kTwo) s1 += x[k] * c1[k];
  }
  *out0 = s0;
  if constexpr (kTwo) *out1 = s1;
}
#else
template <bool kTwo>
inline void DotKernel(const double* __restrict x, const double* __restrict c0,
                      const double* __restrict c1, int n, double* out0, double* out1) {
  constexpr int kLanes = 8;
  double a[kLanes] = {0, 0, 0, 0, 0, 0, 0, 0};
  double b[kLanes] = {0, 0, 0, 0, 0, 0, 0, 0};
  int k = 0;
  for (; k + kLanes <= n; k += kLanes) {
    for (int j = 0; j < kLanes; ++j) {
      a[j] += x[k + j] * c0[k + j];
      if constexpr (kTwo) b[j] += x[k + j] * c1[k + j];
    }
  }
  double s0 = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
  double s1 = 0.0;
  if constexpr (kTwo) s1 = ((b[0] + b[4]) + (b[2] + b[6])) + ((b[1] + b[5]) + (b[3] + b[7]));
  for (; k < n; ++k) {
    s0 += x[k] * c0[k];
    if constexpr (kTwo) s1 += x[k] * c1[k];
  }
  *out0 = s0;
  if constexpr (kTwo) *out1 = s1;
}
#endif

}  // namespace

namespace internal {
void DualDot(const double* x, const double* c0, const double* c1, int n, double* out0,
             double* out1) {
  DotKernel<true>(x, c0, c1, n, out0, out1);
}
// The folded window's dot products: value = c0_mid·x_mid + Σ c0f·(old + young) and, with
// kDeriv, deriv = Σ c1f·(old − young). Four chains per output, as in DotKernel; the value's
// lanes do not depend on kDeriv, so FoldedDot's value is FoldedDualDot's bit for bit.
template <bool kDeriv>
inline void FoldedKernel(const double* __restrict old, const double* __restrict young,
                         const double* __restrict c0f, const double* __restrict c1f, int m,
                         double c0_mid, double x_mid, double* value, double* deriv) {
  int k = 0;
  double s0, s1 = 0.0;
#if defined(__SSE2__)
  __m128d a0 = _mm_setzero_pd(), a1 = a0, a2 = a0, a3 = a0;
  __m128d b0 = a0, b1 = a0, b2 = a0, b3 = a0;
  for (; k + 8 <= m; k += 8) {
    const __m128d o0 = _mm_loadu_pd(old + k), o1 = _mm_loadu_pd(old + k + 2);
    const __m128d o2 = _mm_loadu_pd(old + k + 4), o3 = _mm_loadu_pd(old + k + 6);
    const __m128d y0 = _mm_loadu_pd(young + k), y1 = _mm_loadu_pd(young + k + 2);
    const __m128d y2 = _mm_loadu_pd(young + k + 4), y3 = _mm_loadu_pd(young + k + 6);
    a0 = _mm_add_pd(a0, _mm_mul_pd(_mm_loadu_pd(c0f + k), _mm_add_pd(o0, y0)));
    a1 = _mm_add_pd(a1, _mm_mul_pd(_mm_loadu_pd(c0f + k + 2), _mm_add_pd(o1, y1)));
    a2 = _mm_add_pd(a2, _mm_mul_pd(_mm_loadu_pd(c0f + k + 4), _mm_add_pd(o2, y2)));
    a3 = _mm_add_pd(a3, _mm_mul_pd(_mm_loadu_pd(c0f + k + 6), _mm_add_pd(o3, y3)));
    if constexpr (kDeriv) {
      b0 = _mm_add_pd(b0, _mm_mul_pd(_mm_loadu_pd(c1f + k), _mm_sub_pd(o0, y0)));
      b1 = _mm_add_pd(b1, _mm_mul_pd(_mm_loadu_pd(c1f + k + 2), _mm_sub_pd(o1, y1)));
      b2 = _mm_add_pd(b2, _mm_mul_pd(_mm_loadu_pd(c1f + k + 4), _mm_sub_pd(o2, y2)));
      b3 = _mm_add_pd(b3, _mm_mul_pd(_mm_loadu_pd(c1f + k + 6), _mm_sub_pd(o3, y3)));
    }
  }
  double lanes[2];
  _mm_storeu_pd(lanes, _mm_add_pd(_mm_add_pd(a0, a2), _mm_add_pd(a1, a3)));
  s0 = lanes[0] + lanes[1];
  if constexpr (kDeriv) {
    _mm_storeu_pd(lanes, _mm_add_pd(_mm_add_pd(b0, b2), _mm_add_pd(b1, b3)));
    s1 = lanes[0] + lanes[1];
  }
#else
  double a[8] = {0, 0, 0, 0, 0, 0, 0, 0}, b[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  for (; k + 8 <= m; k += 8) {
    for (int j = 0; j < 8; ++j) {
      a[j] += c0f[k + j] * (old[k + j] + young[k + j]);
      if constexpr (kDeriv) b[j] += c1f[k + j] * (old[k + j] - young[k + j]);
    }
  }
  s0 = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
  if constexpr (kDeriv) s1 = ((b[0] + b[4]) + (b[2] + b[6])) + ((b[1] + b[5]) + (b[3] + b[7]));
#endif
  for (; k < m; ++k) {
    s0 += c0f[k] * (old[k] + young[k]);
    if constexpr (kDeriv) s1 += c1f[k] * (old[k] - young[k]);
  }
  *value = s0 + c0_mid * x_mid;
  if constexpr (kDeriv) *deriv = s1;
}

#if defined(__SSE2__)
// FoldedKernel's AVX2 clone (core/common/simd.h): its lanes l0…l7 per block of 8 are the SSE2
// form's, two 4-wide accumulators (l0–l3, l4–l7) instead of four 2-wide ones (l0–l1, …), and
// the reduction adds them in the same order — (A + B) pairs l_j with l_{j+4}, as (a0 + a2) and
// (a1 + a3) do, then its halves as their sum — so the sums are the SSE2 form's bit for bit
// (SavitzkyGolay.FoldedDotClonesGiveTheSameBits). No FMA: mul then add, as there.
template <bool kDeriv>
[[gnu::target("avx2")]] void FoldedKernelAvx2(const double* __restrict old,
                                              const double* __restrict young,
                                              const double* __restrict c0f,
                                              const double* __restrict c1f, int m, double c0_mid,
                                              double x_mid, double* value, double* deriv) {
  int k = 0;
  __m256d a_lo = _mm256_setzero_pd(), a_hi = a_lo, b_lo = a_lo, b_hi = a_lo;
  for (; k + 8 <= m; k += 8) {
    const __m256d o0 = _mm256_loadu_pd(old + k), o1 = _mm256_loadu_pd(old + k + 4);
    const __m256d y0 = _mm256_loadu_pd(young + k), y1 = _mm256_loadu_pd(young + k + 4);
    a_lo = _mm256_add_pd(a_lo, _mm256_mul_pd(_mm256_loadu_pd(c0f + k), _mm256_add_pd(o0, y0)));
    a_hi = _mm256_add_pd(a_hi, _mm256_mul_pd(_mm256_loadu_pd(c0f + k + 4), _mm256_add_pd(o1, y1)));
    if constexpr (kDeriv) {
      b_lo = _mm256_add_pd(b_lo, _mm256_mul_pd(_mm256_loadu_pd(c1f + k), _mm256_sub_pd(o0, y0)));
      b_hi =
          _mm256_add_pd(b_hi, _mm256_mul_pd(_mm256_loadu_pd(c1f + k + 4), _mm256_sub_pd(o1, y1)));
    }
  }
  // (No lambda for the two reductions: it would not inherit the target.)
  double lanes[2];
  const __m256d a = _mm256_add_pd(a_lo, a_hi);
  _mm_storeu_pd(lanes, _mm_add_pd(_mm256_castpd256_pd128(a), _mm256_extractf128_pd(a, 1)));
  double s0 = lanes[0] + lanes[1];
  double s1 = 0.0;
  if constexpr (kDeriv) {
    const __m256d b = _mm256_add_pd(b_lo, b_hi);
    _mm_storeu_pd(lanes, _mm_add_pd(_mm256_castpd256_pd128(b), _mm256_extractf128_pd(b, 1)));
    s1 = lanes[0] + lanes[1];
  }
  for (; k < m; ++k) {
    s0 += c0f[k] * (old[k] + young[k]);
    if constexpr (kDeriv) s1 += c1f[k] * (old[k] - young[k]);
  }
  *value = s0 + c0_mid * x_mid;
  if constexpr (kDeriv) *deriv = s1;
}
#endif

void FoldedDualDotWith(SimdLevel level, const double* old, const double* young, const double* c0f,
                       const double* c1f, int m, double c0_mid, double x_mid, double* value,
                       double* deriv) {
#if defined(__SSE2__)
  if (level == SimdLevel::kAvx2) {
    if (deriv != nullptr) {
      FoldedKernelAvx2<true>(old, young, c0f, c1f, m, c0_mid, x_mid, value, deriv);
    } else {
      FoldedKernelAvx2<false>(old, young, c0f, nullptr, m, c0_mid, x_mid, value, nullptr);
    }
    return;
  }
#endif
  if (deriv != nullptr) {
    FoldedKernel<true>(old, young, c0f, c1f, m, c0_mid, x_mid, value, deriv);
  } else {
    FoldedKernel<false>(old, young, c0f, nullptr, m, c0_mid, x_mid, value, nullptr);
  }
}

void FoldedDualDot(const double* old, const double* young, const double* c0f, const double* c1f,
                   int m, double c0_mid, double x_mid, double* value, double* deriv) {
  static const SimdLevel level = SelectedSimdLevel();
  FoldedDualDotWith(level, old, young, c0f, c1f, m, c0_mid, x_mid, value, deriv);
}

double FoldedDot(const double* old, const double* young, const double* c0f, int m, double c0_mid,
                 double x_mid) {
  static const SimdLevel level = SelectedSimdLevel();
  double value = 0.0;
  FoldedDualDotWith(level, old, young, c0f, nullptr, m, c0_mid, x_mid, &value, nullptr);
  return value;
}

double SingleDot(const double* x, const double* c, int n) {
  double s = 0.0;
  DotKernel<false>(x, c, c, n, &s, nullptr);
  return s;
}
}  // namespace internal

Status SavitzkyGolayOptions::Validate() const {
  if (polynomial_order < 0) {
    return InvalidArgument(fmt::format("polynomial_order: must be >= 0, got {}", polynomial_order));
  }
  if (window_length < 1 || window_length % 2 == 0) {
    return InvalidArgument(
        fmt::format("window_length: must be odd and positive, got {}", window_length));
  }
  if (window_length <= polynomial_order) {
    return InvalidArgument(fmt::format("window_length: must exceed polynomial_order ({}), got {}",
                                       polynomial_order, window_length));
  }
  if (!(delta_s > 0.0) || !std::isfinite(delta_s)) {
    return InvalidArgument(fmt::format("delta_s: must be finite and > 0, got {}", delta_s));
  }
  return Status::Ok();
}

std::string SavitzkyGolaySummary::BriefReport() const {
  return fmt::format(
      "Savitzky-Golay window {} order {} deriv {}: edges {} per side, cond {:.3g}. {}",
      window_length, polynomial_order, deriv, edge_samples, vandermonde_condition, message);
}

Result<Eigen::VectorXd> SavitzkyGolayCoefficients(const SavitzkyGolayOptions& options, int deriv,
                                                  int pos) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(ValidateDeriv(deriv));
  const int w = options.window_length;
  const int n = options.polynomial_order;
  if (pos < 0 || pos >= w) {
    return InvalidArgument(fmt::format("pos: must be in [0, {}), got {}", w, pos));
  }
  if (deriv > n) return Eigen::VectorXd(Eigen::VectorXd::Zero(w));
  const double scale = std::max(1, std::max(pos, w - 1 - pos));
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(ScaledVandermonde(w, n, pos, scale));
  // Minimum-norm solution of V^T c = y (SciPy's lstsq on A = V^T): with V = Q1 R,
  // c = Q1 R^{-T} y, where y selects d^deriv/dx^deriv of the fitted polynomial at pos.
  Eigen::VectorXd y = Eigen::VectorXd::Zero(n + 1);
  y(deriv) = Factorial(deriv) / (std::pow(scale, deriv) * std::pow(options.delta_s, deriv));
  const Eigen::MatrixXd r = qr.matrixQR().topRows(n + 1);
  Eigen::VectorXd z = Eigen::VectorXd::Zero(w);
  z.head(n + 1) = r.triangularView<Eigen::Upper>().transpose().solve(y);
  return Eigen::VectorXd(qr.householderQ() * z);
}

Result<Eigen::VectorXd> SavitzkyGolayCoefficients(const SavitzkyGolayOptions& options, int deriv) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  return SavitzkyGolayCoefficients(options, deriv, options.half_width());
}

Result<SavitzkyGolayBatchResult> SavitzkyGolayFilter(const Eigen::Ref<const Eigen::VectorXd>& x,
                                                     const SavitzkyGolayOptions& options,
                                                     int deriv) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ACCELPOS_RETURN_IF_ERROR(ValidateDeriv(deriv));
  const int w = options.window_length;
  const int m = options.half_width();
  const int order = options.polynomial_order;
  const Eigen::Index n = x.size();
  if (n < w) {
    return InvalidArgument(
        fmt::format("x: {} samples, fewer than window_length {} (mode 'interp')", n, w));
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(x(i))) return InvalidArgument(fmt::format("x: sample {} is not finite", i));
  }
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd c, SavitzkyGolayCoefficients(options, deriv));

  SavitzkyGolayBatchResult result;
  result.output.resize(n);
  for (Eigen::Index i = m; i < n - m; ++i) {
    result.output(i) = internal::SingleDot(x.data() + (i - m), c.data(), w);
  }

  // Edges (SciPy _fit_edges_polyfit): least-squares polynomial over the first/last window,
  // evaluated (differentiated) at the positions the centred filter cannot reach.
  const double scale = std::max(1, m);
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(ScaledVandermonde(w, order, m, scale));
  const double deriv_scale = 1.0 / (std::pow(scale, deriv) * std::pow(options.delta_s, deriv));
  auto fit_edge = [&](Eigen::Index window_start, int first_pos, int last_pos) {
    const Eigen::VectorXd b = qr.solve(Eigen::VectorXd(x.segment(window_start, w)));
    for (int pos = first_pos; pos < last_pos; ++pos) {
      const double u = (pos - m) / scale;
      double value = 0.0;
      for (int j = order; j >= deriv; --j) {  // Horner on the deriv-th derivative
        value = value * u + b(j) * Factorial(j) / Factorial(j - deriv);
      }
      result.output(window_start + pos) = deriv > order ? 0.0 : value * deriv_scale;
    }
  };
  fit_edge(0, 0, m);
  fit_edge(n - w, w - m, w);

  result.summary.window_length = w;
  result.summary.polynomial_order = order;
  result.summary.deriv = deriv;
  result.summary.edge_samples = m;
  result.summary.vandermonde_condition = DiagonalConditionEstimate(qr);
  result.summary.message = "ok";
  return result;
}

double SchaferCutoffNyquist(int polynomial_order, int half_width) {
  return (polynomial_order + 1.0) / (3.2 * half_width - 4.6);
}

Result<double> SchaferCutoffHz(const SavitzkyGolayOptions& options, double sample_rate_hz) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  if (!(sample_rate_hz > 0.0)) {
    return InvalidArgument(fmt::format("sample_rate_hz: must be > 0, got {}", sample_rate_hz));
  }
  if (options.half_width() < 2) {
    return InvalidArgument(fmt::format(
        "window_length: Schafer's formula needs half width m >= 2, got {}", options.half_width()));
  }
  return SchaferCutoffNyquist(options.polynomial_order, options.half_width()) * 0.5 *
         sample_rate_hz;
}

double CoefficientGain(const Eigen::Ref<const Eigen::VectorXd>& coeffs, double f_hz,
                       double sample_rate_hz) {
  std::complex<double> h = 0.0;
  const double w = 2.0 * kPi * f_hz / sample_rate_hz;
  for (Eigen::Index k = 0; k < coeffs.size(); ++k) {
    h += coeffs(k) * std::polar(1.0, -w * static_cast<double>(k));
  }
  return std::abs(h);
}

Result<CutoffResult> SavitzkyGolayCutoffHz(const SavitzkyGolayOptions& options,
                                           double sample_rate_hz) {
  if (!(sample_rate_hz > 0.0)) {
    return InvalidArgument(fmt::format("sample_rate_hz: must be > 0, got {}", sample_rate_hz));
  }
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd c, SavitzkyGolayCoefficients(options, 0));
  const double target = 1.0 / std::sqrt(2.0);
  const double nyquist = 0.5 * sample_rate_hz;
  // The scan step is an eighth of the main-lobe width fs/W, so the first crossing is not
  // jumped over.
  const double step = sample_rate_hz / (8.0 * options.window_length);
  CutoffResult out;
  double lo = 0.0, hi = -1.0;
  for (double f = step; f <= nyquist + 0.5 * step; f += step) {
    if (CoefficientGain(c, std::min(f, nyquist), sample_rate_hz) < target) {
      hi = std::min(f, nyquist);
      break;
    }
    lo = f;
  }
  if (hi < 0.0) {
    out.message = "gain never drops below 1/sqrt(2) up to Nyquist";
    return out;
  }
  // To machine precision of f (about 50 halvings of the scan step).
  while (hi - lo > 4.0 * std::numeric_limits<double>::epsilon() * hi &&
         out.bisection_iterations < 200) {
    const double mid = 0.5 * (lo + hi);
    (CoefficientGain(c, mid, sample_rate_hz) < target ? hi : lo) = mid;
    ++out.bisection_iterations;
  }
  out.cutoff_hz = 0.5 * (lo + hi);
  out.converged = true;
  out.message = "ok";
  return out;
}

Result<StreamingSavitzkyGolay> StreamingSavitzkyGolay::Create(const SavitzkyGolayOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  StreamingSavitzkyGolay f;
  f.window_ = options.window_length;
  f.half_width_ = options.half_width();
  auto c = std::make_shared<Coefficients>();
  ACCELPOS_ASSIGN_OR_RETURN(c->c0, SavitzkyGolayCoefficients(options, 0));
  ACCELPOS_ASSIGN_OR_RETURN(c->c1, SavitzkyGolayCoefficients(options, 1));
  const int m = f.half_width_, w = f.window_;
  c->c0_folded.resize(m);
  c->c1_folded.resize(m);
  for (int k = 0; k < m; ++k) {
    c->c0_folded(k) = 0.5 * (c->c0(k) + c->c0(w - 1 - k));
    c->c1_folded(k) = 0.5 * (c->c1(k) - c->c1(w - 1 - k));
  }
  f.coefficients_ = std::move(c);
  f.ring_.assign(2 * static_cast<size_t>(w), 0.0);
  f.reversed_.assign(2 * static_cast<size_t>(w), 0.0);
  f.write_reversed_ = w - 1;
  return f;
}

void StreamingSavitzkyGolay::Reset() {
  std::fill(ring_.begin(), ring_.end(), 0.0);
  std::fill(reversed_.begin(), reversed_.end(), 0.0);
  write_ = 0;
  write_reversed_ = window_ - 1;
  count_ = 0;
}

void StreamingSavitzkyGolay::Save(ArchiveWriter* w) const {
  w->Tag(0x53470001);  // "SG" v1
  w->I64(write_);
  w->I64(count_);
  w->Doubles(ring_.data(), static_cast<size_t>(window_));
}

Status StreamingSavitzkyGolay::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x53470001, "savitzky-golay"));
  std::int64_t write = 0, count = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&write, "savitzky-golay write"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&count, "savitzky-golay count"));
  if (write < 0 || write >= window_ || count < 0) {
    return DataLoss("checkpoint: savitzky-golay positions out of range");
  }
  ACCELPOS_RETURN_IF_ERROR(r->Doubles(ring_.data(), static_cast<size_t>(window_), "sg ring"));
  // Invariants of Push(): ring_ holds each value twice (j and j + W) and reversed_ mirrors it
  // (the value at ring_ slot j sits at reversed_ slot W − 1 − j, twice), write_reversed_ =
  // W − 1 − write_.
  for (int j = 0; j < window_; ++j) {
    ring_[j + window_] = ring_[j];
    reversed_[window_ - 1 - j] = reversed_[2 * window_ - 1 - j] = ring_[j];
  }
  write_ = static_cast<int>(write);
  write_reversed_ = window_ - 1 - write_;
  count_ = count;
  return Status::Ok();
}

bool StreamingSavitzkyGolay::Advance(double x, const double** old, const double** young) {
  ring_[write_] = ring_[write_ + window_] = x;
  reversed_[write_reversed_] = reversed_[write_reversed_ + window_] = x;
  *young = reversed_.data() + write_reversed_;  // newest first
  if (++write_ == window_) write_ = 0;
  if (--write_reversed_ < 0) write_reversed_ = window_ - 1;
  if (++count_ < window_) return false;
  // Oldest sample now sits at write_, so ring_[write_, write_ + W) is the window in order.
  *old = ring_.data() + write_;
  return true;
}

bool StreamingSavitzkyGolay::Push(double x, SavitzkyGolayEstimate* estimate) {
  const double *old = nullptr, *young = nullptr;
  if (!Advance(x, &old, &young)) return false;
  const Coefficients& c = *coefficients_;
  internal::FoldedDualDot(old, young, c.c0_folded.data(), c.c1_folded.data(), half_width_,
                          c.c0(half_width_), old[half_width_], &estimate->value,
                          &estimate->first_derivative);
  return true;
}

bool StreamingSavitzkyGolay::PushValue(double x, double* value) {
  const double *old = nullptr, *young = nullptr;
  if (!Advance(x, &old, &young)) return false;
  const Coefficients& c = *coefficients_;
  *value = internal::FoldedDot(old, young, c.c0_folded.data(), half_width_, c.c0(half_width_),
                               old[half_width_]);
  return true;
}

}  // namespace accelpos::signal
