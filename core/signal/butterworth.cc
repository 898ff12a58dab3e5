#include "core/signal/butterworth.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <numeric>

#include <fmt/core.h>

namespace accelpos::signal {
namespace {

using Complex = std::complex<double>;
using Roots = std::vector<Complex>;
constexpr double kPi = 3.14159265358979323846;

// numpy.isreal: exactly zero imaginary part.
bool IsReal(const Complex& c) { return c.imag() == 0.0; }

Complex ProdNegated(const Roots& r) {
  Complex p = 1.0;
  for (const Complex& c : r) p *= -c;
  return p;
}

// SciPy _cplxreal: complex roots with positive imaginary part (conjugates averaged) first,
// then the real roots; both sorted by real part, runs of equal real part by |imag|.
Result<Roots> CplxReal(Roots z) {
  const double tol = 100.0 * std::numeric_limits<double>::epsilon();
  std::stable_sort(z.begin(), z.end(), [](const Complex& a, const Complex& b) {
    if (a.real() != b.real()) return a.real() < b.real();
    return std::abs(a.imag()) < std::abs(b.imag());
  });
  Roots real, pos, neg;
  for (const Complex& c : z) {
    if (std::abs(c.imag()) <= tol * std::abs(c)) {
      real.emplace_back(c.real(), 0.0);
    } else {
      (c.imag() > 0 ? pos : neg).push_back(c);
    }
  }
  if (pos.size() != neg.size()) return Internal("butterworth: unpaired complex root");
  // Runs of (approximately) the same real part, sorted by |imag|.
  for (Roots* half : {&pos, &neg}) {
    size_t start = 0;
    while (start < pos.size()) {
      size_t stop = start + 1;
      while (stop < pos.size() &&
             pos[stop].real() - pos[stop - 1].real() <= tol * std::abs(pos[stop - 1])) {
        ++stop;
      }
      std::stable_sort(half->begin() + start, half->begin() + stop,
                       [](const Complex& a, const Complex& b) {
                         return std::abs(a.imag()) < std::abs(b.imag());
                       });
      start = stop;
    }
  }
  Roots out;
  for (size_t i = 0; i < pos.size(); ++i) {
    if (std::abs(pos[i] - std::conj(neg[i])) > tol * std::abs(neg[i])) {
      return Internal("butterworth: complex root without its conjugate");
    }
    out.push_back((pos[i] + std::conj(neg[i])) / 2.0);
  }
  out.insert(out.end(), real.begin(), real.end());
  return out;
}

// zpk2sos 'nearest': the "worst" pole is the one closest to the unit circle.
size_t IdxWorst(const Roots& p) {
  size_t best = 0;
  for (size_t i = 1; i < p.size(); ++i) {
    if (std::abs(1.0 - std::abs(p[i])) < std::abs(1.0 - std::abs(p[best]))) best = i;
  }
  return best;
}

enum class Which { kReal, kComplex, kAny };
// SciPy _nearest_real_complex_idx.
size_t NearestIdx(const Roots& from, const Complex& to, Which which) {
  std::vector<size_t> order(from.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return std::abs(from[a] - to) < std::abs(from[b] - to);
  });
  for (size_t i : order) {
    if (which == Which::kAny || (which == Which::kReal) == IsReal(from[i])) return i;
  }
  return order.front();  // unreachable for Butterworth designs
}

Complex Take(Roots* r, size_t i) {
  const Complex c = (*r)[i];
  r->erase(r->begin() + static_cast<std::ptrdiff_t>(i));
  return c;
}

// Section from two zeros and two poles (each real or a conjugate pair), SciPy _single_zpksos.
SecondOrderSection Section(const Complex& z1, const Complex& z2, const Complex& p1,
                           const Complex& p2) {
  SecondOrderSection s;
  s.b0 = 1.0;
  s.b1 = (-(z1 + z2)).real();
  s.b2 = (z1 * z2).real();
  s.a1 = (-(p1 + p2)).real();
  s.a2 = (p1 * p2).real();
  return s;
}

// SciPy 1.10 zpk2sos(z, p, k, pairing='nearest') for digital filters.
Result<std::vector<SecondOrderSection>> Zpk2Sos(Roots z, Roots p, double k) {
  if (z.size() < p.size()) z.resize(p.size(), 0.0);
  if (p.size() < z.size()) p.resize(z.size(), 0.0);
  const size_t n_sections = (p.size() + 1) / 2;
  if (p.size() % 2 == 1) {
    p.push_back(0.0);
    z.push_back(0.0);
  }
  ACCELPOS_ASSIGN_OR_RETURN(z, CplxReal(z));
  ACCELPOS_ASSIGN_OR_RETURN(p, CplxReal(p));
  auto count_real = [](const Roots& r) { return std::count_if(r.begin(), r.end(), IsReal); };

  std::vector<SecondOrderSection> sos(n_sections);
  for (size_t si = n_sections; si-- > 0;) {
    const Complex p1 = Take(&p, IdxWorst(p));
    if (IsReal(p1) && count_real(p) == 0) {
      // Special case (1): last remaining real pole, paired with the nearest real zero.
      const Complex z1 = Take(&z, NearestIdx(z, p1, Which::kReal));
      sos[si] = Section(z1, 0.0, p1, 0.0);
    } else if (p.size() + 1 == z.size() && !IsReal(p1) && count_real(p) == 1 &&
               count_real(z) == 1) {
      // Special case (2): a real pole and a real zero remain; pair with a complex zero.
      const Complex z1 = Take(&z, NearestIdx(z, p1, Which::kComplex));
      sos[si] = Section(z1, std::conj(z1), p1, std::conj(p1));
    } else {
      Complex p2;
      if (IsReal(p1)) {
        size_t idx = 0;
        double best = std::numeric_limits<double>::infinity();
        for (size_t i = 0; i < p.size(); ++i) {
          const double d = std::abs(1.0 - std::abs(p[i]));
          if (IsReal(p[i]) && d < best) best = d, idx = i;
        }
        p2 = Take(&p, idx);
      } else {
        p2 = std::conj(p1);
      }
      if (z.empty()) return Internal("butterworth: ran out of zeros while pairing");
      const Complex z1 = Take(&z, NearestIdx(z, p1, Which::kAny));
      if (!IsReal(z1)) {
        sos[si] = Section(z1, std::conj(z1), p1, p2);
      } else {
        if (z.empty()) return Internal("butterworth: unpaired real zero");
        const Complex z2 = Take(&z, NearestIdx(z, p1, Which::kReal));
        sos[si] = Section(z1, z2, p1, p2);
      }
    }
  }
  sos[0].b0 *= k;
  sos[0].b1 *= k;
  sos[0].b2 *= k;
  return sos;
}

}  // namespace

const char* FilterBandName(FilterBand band) {
  switch (band) {
    case FilterBand::kLowPass:
      return "lowpass";
    case FilterBand::kHighPass:
      return "highpass";
    case FilterBand::kBandPass:
      return "bandpass";
    case FilterBand::kBandStop:
      return "bandstop";
  }
  return "unknown";
}

Status ButterworthOptions::Validate() const {
  if (order < 1 || order > kMaxButterworthOrder) {
    return InvalidArgument(
        fmt::format("order: must be in [1, {}], got {}", kMaxButterworthOrder, order));
  }
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz)) {
    return InvalidArgument(fmt::format("sample_rate_hz: must be > 0, got {}", sample_rate_hz));
  }
  const double nyquist = 0.5 * sample_rate_hz;
  if (!(cutoff_hz > 0.0 && cutoff_hz < nyquist)) {
    return InvalidArgument(
        fmt::format("cutoff_hz: must be in (0, {} Hz) (Nyquist), got {}", nyquist, cutoff_hz));
  }
  if (band == FilterBand::kBandPass || band == FilterBand::kBandStop) {
    if (!(cutoff_high_hz > cutoff_hz && cutoff_high_hz < nyquist)) {
      return InvalidArgument(fmt::format("cutoff_high_hz: must be in ({}, {}) Hz, got {}",
                                         cutoff_hz, nyquist, cutoff_high_hz));
    }
  }
  return Status::Ok();
}

Result<ButterworthDesign> DesignButterworth(const ButterworthOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  const int n = options.order;
  // buttap: poles on the left unit half-circle, no zeros, gain 1.
  Roots z, p;
  for (int m = -n + 1; m < n; m += 2) p.push_back(-std::exp(Complex(0.0, kPi * m / (2.0 * n))));
  double k = 1.0;
  // Prewarp at SciPy's normalised fs = 2: warped = 2·fs·tan(π·Wn/fs), Wn = 2·f/sample_rate.
  const double fs = 2.0;
  auto warp = [&](double f_hz) {
    return 2.0 * fs * std::tan(kPi * (2.0 * f_hz / options.sample_rate_hz) / fs);
  };
  const int degree0 = n;  // len(p) − len(z) of the prototype
  switch (options.band) {
    case FilterBand::kLowPass: {
      const double wo = warp(options.cutoff_hz);
      for (Complex& c : p) c *= wo;
      k *= std::pow(wo, degree0);
      break;
    }
    case FilterBand::kHighPass: {
      const double wo = warp(options.cutoff_hz);
      k *= (ProdNegated(z) / ProdNegated(p)).real();
      for (Complex& c : p) c = wo / c;
      z.assign(degree0, 0.0);
      break;
    }
    case FilterBand::kBandPass:
    case FilterBand::kBandStop: {
      const double w0 = warp(options.cutoff_hz), w1 = warp(options.cutoff_high_hz);
      const double bw = w1 - w0, wo = std::sqrt(w0 * w1);
      const bool pass = options.band == FilterBand::kBandPass;
      if (!pass) k *= (ProdNegated(z) / ProdNegated(p)).real();
      Roots plus, minus;
      for (const Complex& c : p) {
        const Complex t = pass ? c * (bw / 2.0) : (bw / 2.0) / c;
        const Complex r = std::sqrt(t * t - wo * wo);
        plus.push_back(t + r);
        minus.push_back(t - r);
      }
      p = plus;
      p.insert(p.end(), minus.begin(), minus.end());
      if (pass) {
        z.assign(degree0, 0.0);
        k *= std::pow(bw, degree0);
      } else {
        z.assign(degree0, Complex(0.0, wo));
        z.insert(z.end(), degree0, Complex(0.0, -wo));
      }
      break;
    }
  }
  // bilinear_zpk at fs = 2.
  const double fs2 = 2.0 * fs;
  const int degree = static_cast<int>(p.size() - z.size());
  Complex num = 1.0, den = 1.0;
  for (const Complex& c : z) num *= fs2 - c;
  for (const Complex& c : p) den *= fs2 - c;
  k *= (num / den).real();
  for (Complex& c : z) c = (fs2 + c) / (fs2 - c);
  for (Complex& c : p) c = (fs2 + c) / (fs2 - c);
  z.insert(z.end(), degree, -1.0);

  ButterworthDesign design;
  design.zeros = z;
  design.poles = p;
  design.gain = k;
  ACCELPOS_ASSIGN_OR_RETURN(design.sections, Zpk2Sos(z, p, k));
  auto& s = design.summary;
  s.num_sections = static_cast<int>(design.sections.size());
  for (const Complex& c : p) s.max_pole_radius = std::max(s.max_pole_radius, std::abs(c));
  s.stable = s.max_pole_radius < 1.0;
  s.message = fmt::format("{} order {}: {} sections, max |pole| {:.12f}",
                          FilterBandName(options.band), n, s.num_sections, s.max_pole_radius);
  return design;
}

std::complex<double> SosResponse(const std::vector<SecondOrderSection>& sections, double f_hz,
                                 double sample_rate_hz) {
  const Complex e1 = std::polar(1.0, -2.0 * kPi * f_hz / sample_rate_hz), e2 = e1 * e1;
  Complex h = 1.0;
  for (const auto& s : sections)
    h *= (s.b0 + s.b1 * e1 + s.b2 * e2) / (1.0 + s.a1 * e1 + s.a2 * e2);
  return h;
}

std::vector<std::array<double, 2>> SosFiltZi(const std::vector<SecondOrderSection>& sections) {
  std::vector<std::array<double, 2>> zi(sections.size());
  double scale = 1.0;
  for (size_t i = 0; i < sections.size(); ++i) {
    const SecondOrderSection& s = sections[i];
    // lfilter_zi: solve (I − companion(a)^T) zi = b[1:] − a[1:]·b0 (closed form for 2×2).
    const double r0 = s.b1 - s.a1 * s.b0, r1 = s.b2 - s.a2 * s.b0;
    const double z0 = (r0 + r1) / (1.0 + s.a1 + s.a2);
    zi[i] = {scale * z0, scale * (r1 - s.a2 * z0)};
    scale *= (s.b0 + s.b1 + s.b2) / (1.0 + s.a1 + s.a2);  // section DC gain
  }
  return zi;
}

Result<SosFilter> SosFilter::Create(const std::vector<SecondOrderSection>& sections) {
  if (sections.empty() || sections.size() > static_cast<size_t>(kMaxSosSections)) {
    return InvalidArgument(fmt::format("sections: need 1..{} second-order sections, got {}",
                                       kMaxSosSections, sections.size()));
  }
  SosFilter f;
  f.num_sections_ = static_cast<int>(sections.size());
  std::copy(sections.begin(), sections.end(), f.sections_.begin());
  const auto zi = SosFiltZi(sections);
  std::copy(zi.begin(), zi.end(), f.zi_.begin());
  return f;
}

void SosFilter::Reset() {
  for (auto& z : state_) z = {0.0, 0.0};
}

void SosFilter::ResetToSteadyState(double x0) {
  for (int s = 0; s < num_sections_; ++s) state_[s] = {zi_[s][0] * x0, zi_[s][1] * x0};
}

void SosFilter::SetState(const std::vector<std::array<double, 2>>& state) {
  assert(state.size() == static_cast<size_t>(num_sections_));
  std::copy(state.begin(), state.end(), state_.begin());
}

Result<Eigen::VectorXd> SosFilt(const std::vector<SecondOrderSection>& sections,
                                const Eigen::Ref<const Eigen::VectorXd>& x) {
  ACCELPOS_ASSIGN_OR_RETURN(SosFilter f, SosFilter::Create(sections));
  Eigen::VectorXd y(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) y(i) = f.Process(x(i));
  return y;
}

int DefaultSosFiltFiltPadlen(const std::vector<SecondOrderSection>& sections) {
  int zero_b2 = 0, zero_a2 = 0;
  for (const auto& s : sections) {
    zero_b2 += s.b2 == 0.0;
    zero_a2 += s.a2 == 0.0;
  }
  return 3 * (2 * static_cast<int>(sections.size()) + 1 - std::min(zero_b2, zero_a2));
}

Result<Eigen::VectorXd> SosFiltFilt(const std::vector<SecondOrderSection>& sections,
                                    const Eigen::Ref<const Eigen::VectorXd>& x,
                                    int padlen_samples) {
  ACCELPOS_ASSIGN_OR_RETURN(SosFilter f, SosFilter::Create(sections));
  const Eigen::Index edge =
      padlen_samples < 0 ? DefaultSosFiltFiltPadlen(sections) : padlen_samples;
  const Eigen::Index n = x.size();
  if (n <= edge) {
    return InvalidArgument(
        fmt::format("x: length {} must be greater than padlen, which is {}", n, edge));
  }
  // Odd extension: 2·x[0] − x[edge..1] and 2·x[n−1] − x[n−2..n−1−edge].
  Eigen::VectorXd ext(n + 2 * edge);
  for (Eigen::Index i = 0; i < edge; ++i) {
    ext(i) = 2.0 * x(0) - x(edge - i);
    ext(n + edge + i) = 2.0 * x(n - 1) - x(n - 2 - i);
  }
  ext.segment(edge, n) = x;
  f.ResetToSteadyState(ext(0));
  for (Eigen::Index i = 0; i < ext.size(); ++i) ext(i) = f.Process(ext(i));
  f.ResetToSteadyState(ext(ext.size() - 1));
  for (Eigen::Index i = ext.size(); i-- > 0;) ext(i) = f.Process(ext(i));
  return Eigen::VectorXd(ext.segment(edge, n));
}

}  // namespace accelpos::signal
