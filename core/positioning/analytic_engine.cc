#include "core/positioning/analytic_engine.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <fmt/format.h>

namespace accelpos::positioning {

Status AnalyticEngineOptions::Validate() const {
  if (window_samples < 16) return InvalidArgument("analytic: window_samples must be >= 16");
  if (pair_stride < 1) return InvalidArgument("analytic: pair_stride must be >= 1");
  if (pairs_per_sample < 1 || pairs_per_sample >= window_samples) {
    return InvalidArgument("analytic: pairs_per_sample must be in [1, window_samples)");
  }
  if (reservoir_size < 20) return InvalidArgument("analytic: reservoir_size must be >= 20");
  if (kde_grid < 8) return InvalidArgument("analytic: kde_grid must be >= 8");
  if (prefilter_samples < 1 || prefilter_samples > window_samples) {
    return InvalidArgument("analytic: prefilter_samples must be in [1, window_samples]");
  }
  if (!(min_omega_rad_s >= 0.0)) return InvalidArgument("analytic: min_omega_rad_s must be >= 0");
  if (!(min_omega2_difference >= 0.0)) {
    return InvalidArgument("analytic: min_omega2_difference must be >= 0");
  }
  if (!(min_u_sigmas >= 0.0)) return InvalidArgument("analytic: min_u_sigmas must be >= 0");
  if (!(sigma_d_mps2 >= 0.0)) return InvalidArgument("analytic: sigma_d_mps2 must be >= 0");
  if (!(gravity_mps2 > 0.0)) return InvalidArgument("analytic: gravity_mps2 must be > 0");
  return Status::Ok();
}

namespace {
// Moments the window keeps: the paired samples among window_samples dynamic ones (header).
int WindowCapacity(const AnalyticEngineOptions& o) {
  return std::max(2, (o.window_samples + o.pair_stride - 1) / o.pair_stride);
}
}  // namespace

Result<AnalyticEngine> AnalyticEngine::Create(const AnalyticEngineOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  AnalyticEngine e;
  e.options_ = options;
  e.two_moment_.gravity_mps2 = options.gravity_mps2;
  // The engine applies its own (stricter, noise-scaled) rules; the solver's flags only catch
  // the numerically degenerate remainder.
  e.two_moment_.min_omega2_difference = 0.0;
  e.two_moment_.min_u_norm = 1e-12;
  e.two_moment_.min_excitation = 1e-12;
  e.prefilter_.resize(static_cast<std::size_t>(options.prefilter_samples));
  e.sigma_d_moment_ =
      options.sigma_d_mps2 / std::sqrt(static_cast<double>(options.prefilter_samples));
  e.window_.resize(WindowCapacity(options));
  e.reservoir_.resize(4 * static_cast<size_t>(options.reservoir_size));
  e.scratch_.resize(options.reservoir_size);
  return e;
}

void AnalyticEngine::Reset() {
  prefilter_write_ = prefilter_count_ = 0;
  prefilter_sum_ = {};
  since_static_ = 0;
  window_write_ = window_count_ = 0;
  window_sum_ = {};
  slow_sum_ = {};
  slow_count_ = 0;
  dynamic_count_ = 0;
  reservoir_write_ = reservoir_count_ = 0;
  samples_ = 0;
  summary_ = {};
}

namespace {
void Accumulate(AnalyticEngine::PrefilterEntry* sum, const AnalyticEngine::PrefilterEntry& e,
                double sign) {
  sum->d_mps2 += sign * e.d_mps2;
  sum->s_mps2 += sign * e.s_mps2;
  sum->sin_psi += sign * e.sin_psi;
  sum->cos_psi += sign * e.cos_psi;
  sum->omega2 += sign * e.omega2;
}
}  // namespace

LinearMoment AnalyticEngine::PrefilteredMoment() const {
  const double inv_n = 1.0 / static_cast<double>(prefilter_.size());
  const double g = options_.gravity_mps2;
  const PrefilterEntry& sum = prefilter_sum_;
  return {sum.omega2 * inv_n, sum.d_mps2 * inv_n,
          sum.s_mps2 * inv_n - g * Vec2(sum.sin_psi * inv_n, sum.cos_psi * inv_n)};
}

void AnalyticEngine::Push(const EngineSample& s) {
  ++samples_;
  const int pn = options_.prefilter_samples;
  if (pn > 1) {
    // Running sums (the oldest entry out, the new one in), summed afresh from the ring each
    // time it wraps so that rounding never accumulates beyond one ring's worth.
    PrefilterEntry& e = prefilter_[static_cast<std::size_t>(prefilter_write_)];
    if (prefilter_count_ == pn) Accumulate(&prefilter_sum_, e, -1.0);
    e.d_mps2 = s.f2_in_a1 - s.f1_in_a1;
    e.s_mps2 = 0.5 * (s.f1_in_a1 + s.f2_in_a1);
    e.sin_psi = std::sin(s.psi_rad);
    e.cos_psi = std::cos(s.psi_rad);
    e.omega2 = s.omega_rad_s * s.omega_rad_s;
    Accumulate(&prefilter_sum_, e, 1.0);
    prefilter_write_ = (prefilter_write_ + 1) % pn;
    prefilter_count_ = std::min(prefilter_count_ + 1, pn);
    if (prefilter_write_ == 0) {
      prefilter_sum_ = {};
      for (const PrefilterEntry& x : prefilter_) Accumulate(&prefilter_sum_, x, 1.0);
    }
  }
  since_static_ = s.is_static ? 0 : since_static_ + 1;
  // A moment is dynamic when its last sample is (the pair rules below judge its mean rate)
  // and no sample of its mean is static.
  if (s.is_static || std::abs(s.omega_rad_s) < options_.min_omega_rad_s) return;
  if (pn > 1 && (prefilter_count_ < pn || since_static_ < pn)) return;
  ++dynamic_count_;
  if (dynamic_count_ % options_.pair_stride != 0) return;
  const double g = options_.gravity_mps2;
  const LinearMoment m = pn > 1
                             ? PrefilteredMoment()
                             : LinearMoment{s.omega_rad_s * s.omega_rad_s, s.f2_in_a1 - s.f1_in_a1,
                                            0.5 * (s.f1_in_a1 + s.f2_in_a1) -
                                                g * Vec2(std::sin(s.psi_rad), std::cos(s.psi_rad))};
  const int w = static_cast<int>(window_.size());
  // The window's running sum as linear moments (for the differenced pairs): the entry that
  // leaves out, the new one in, summed afresh each time the ring wraps (as the prefilter's).
  if (window_count_ == w) AccumulateWindow(window_[window_write_], /*add=*/false);
  window_[window_write_] = m;
  AccumulateWindow(m, /*add=*/true);
  const int newest = window_write_;
  window_write_ = (window_write_ + 1) % w;
  window_count_ = std::min(window_count_ + 1, w);
  if (window_write_ == 0) {
    window_sum_ = slow_sum_ = {};
    slow_count_ = 0;
    for (const LinearMoment& x : window_) AccumulateWindow(x, /*add=*/true);
  }
  if (window_count_ < 2) return;

  if (options_.difference_moments) {
    PushDifferencedPairs(m, newest);
    return;
  }
  const double min_w2 = options_.min_omega_rad_s * options_.min_omega_rad_s;
  for (int j = 1; j <= options_.pairs_per_sample; ++j) {
    const LinearMoment& m2 = Partner(newest, j);
    ++summary_.pairs_tried;
    if (std::min(m.omega2_rad2_s2, m2.omega2_rad2_s2) < min_w2) {
      ++summary_.skipped_small_omega;
      continue;
    }
    TryPair(m, m2);
  }
}

void AnalyticEngine::TryPair(const LinearMoment& m1, const LinearMoment& m2) {
  const double w1s = m1.omega2_rad2_s2, w2s = m2.omega2_rad2_s2;
  if (std::abs(w1s - w2s) < options_.min_omega2_difference) {
    ++summary_.skipped_small_omega2_difference;
    return;
  }
  const Vec2 u = m1.d_mps2 * w2s - m2.d_mps2 * w1s;
  // A mean of prefilter_samples samples carries sigma_d / √prefilter_samples (the reference a
  // differenced moment is taken from is a mean of many moments: its noise is left out).
  const double sigma_u = sigma_d_moment_ * std::sqrt(w1s * w1s + w2s * w2s);
  if (u.norm() < options_.min_u_sigmas * sigma_u) {
    ++summary_.skipped_small_u;
    return;
  }
  auto solved = SolveLinearMoments(m1, m2, two_moment_);
  if (!solved.ok() || solved->summary.ill_conditioned || !solved->l_in_a1.allFinite() ||
      !solved->r_in_a1.allFinite()) {
    ++summary_.skipped_solver;
    return;
  }
  AddToReservoir(*solved);
}

void AnalyticEngine::AddToReservoir(const TwoMomentResult& solved) {
  const size_t k = options_.reservoir_size;
  reservoir_[0 * k + reservoir_write_] = static_cast<float>(solved.r_in_a1.x());
  reservoir_[1 * k + reservoir_write_] = static_cast<float>(solved.r_in_a1.y());
  reservoir_[2 * k + reservoir_write_] = static_cast<float>(solved.l_in_a1.x());
  reservoir_[3 * k + reservoir_write_] = static_cast<float>(solved.l_in_a1.y());
  reservoir_write_ = (reservoir_write_ + 1) % options_.reservoir_size;
  reservoir_count_ = std::min(reservoir_count_ + 1, options_.reservoir_size);
  ++summary_.pairs_accepted;
}

void AnalyticEngine::AccumulateWindow(const LinearMoment& m, bool add) {
  window_sum_ = add ? window_sum_ + m : window_sum_ - m;
  if (IsSlow(m)) {
    slow_sum_ = add ? slow_sum_ + m : slow_sum_ - m;
    slow_count_ += add ? 1 : -1;
  }
}

const LinearMoment& AnalyticEngine::Partner(int newest, int j) const {
  // Lags spread over the filled part of the window (distinct phases of the swing).
  const int w = static_cast<int>(window_.size());
  const int lag = std::max(1, static_cast<int>((static_cast<long long>(window_count_ - 1) * j) /
                                               options_.pairs_per_sample));
  return window_[static_cast<size_t>((newest - lag + w) % w)];
}

void AnalyticEngine::PushDifferencedPairs(const LinearMoment& newest_moment, int newest) {
  // Header, "Differenced moments": the newest moment and each partner less a reference moment
  // (the mean of the window's slow moments), solved as a pair.
  if (window_count_ < kMinDifferencedWindow) return;
  // Header: the slow moments' mean when there are enough of them, else the whole window's.
  const bool slow_ref = slow_count_ >= kMinDifferencedWindow;
  const LinearMoment& sum = slow_ref ? slow_sum_ : window_sum_;
  const double inv_n = 1.0 / static_cast<double>(slow_ref ? slow_count_ : window_count_);
  const LinearMoment mean{sum.omega2_rad2_s2 * inv_n, sum.d_mps2 * inv_n, sum.v_mps2 * inv_n};
  const LinearMoment m1 = newest_moment - mean;
  const double min_w2 = options_.min_omega_rad_s * options_.min_omega_rad_s;
  for (int j = 1; j <= options_.pairs_per_sample; ++j) {
    const LinearMoment m2 = Partner(newest, j) - mean;
    ++summary_.pairs_tried;
    // The plain rules on the centred moments (TryPair's, and c's divisor, the larger |w²| by
    // two_moment.h, at least min_omega_rad_s² as a plain pair's smaller rate must be).
    if (std::max(std::abs(m1.omega2_rad2_s2), std::abs(m2.omega2_rad2_s2)) < min_w2) {
      ++summary_.skipped_small_omega;
      continue;
    }
    TryPair(m1, m2);
  }
}

void AnalyticEngine::SelectQuartiles(const float* values, int n, float* scratch, const float* hint,
                                     float* quartiles) {
  auto index_of = [n](double q) {
    return std::clamp(static_cast<int>(std::lround(q * (n - 1))), 0, n - 1);
  };
  const int idx[3] = {index_of(0.25), index_of(0.5), index_of(0.75)};
  bool found[3] = {false, false, false};
  const float width = hint != nullptr ? 0.05F * (hint[2] - hint[0]) : 0.0F;
  float edge[6];  // band q is [edge[2q], edge[2q + 1]]
  for (int q = 0; q < 3 && width > 0.0F; ++q) {
    edge[2 * q] = hint[q] - width;
    edge[2 * q + 1] = hint[q] + width;
  }
  if (width > 0.0F && edge[1] < edge[2] && edge[3] < edge[4]) {
    // Bucket b(v) = the number of edges below v (a band's own edges included): 0 … 6, the
    // bands are 1, 3, 5, and every value of bucket b is below every value of bucket b + 1, so
    // the value of global rank r lies in the bucket whose range of positions holds r. The
    // edges' indicator sets are nested (the edges ascend), so beyond[e] = #{b(v) > e} are six
    // sums in registers, and the bands' values (≈ 15 % of them) are compacted by a moving
    // cursor: no counter in memory that consecutive values increment in a chain (most values
    // share a bucket), and no scatter of the other 85 %. BM_AnalyticEstimate 134 → 123 µs
    // (alternately against the counting-and-scatter form, 25 Dec 2026).
    int beyond[6] = {0, 0, 0, 0, 0, 0};
    int m = 0;
    for (int i = 0; i < n; ++i) {
      const float v = values[i];
      const int b0 = static_cast<int>(v >= edge[0]), b1 = static_cast<int>(v > edge[1]);
      const int b2 = static_cast<int>(v >= edge[2]), b3 = static_cast<int>(v > edge[3]);
      const int b4 = static_cast<int>(v >= edge[4]), b5 = static_cast<int>(v > edge[5]);
      beyond[0] += b0;
      beyond[1] += b1;
      beyond[2] += b2;
      beyond[3] += b3;
      beyond[4] += b4;
      beyond[5] += b5;
      scratch[m] = v;
      m += (b0 - b1) + (b2 - b3) + (b4 - b5);  // 1 inside a band
    }
    // The compacted values by band (bands ascend): band q in [band[q], band[q + 1]).
    float* band[4] = {scratch, nullptr, nullptr, scratch + m};
    for (int q = 0; q < 2; ++q) {
      band[q + 1] = std::partition(band[q], scratch + m, [&edge, q](float v) {
        return v >= edge[2 * q] && v <= edge[2 * q + 1];
      });
    }
    for (int q = 0; q < 3; ++q) {
      // Band q's values have ranks [n − beyond[2q], n − beyond[2q + 1]).
      const int lo = n - beyond[2 * q], hi = n - beyond[2 * q + 1];
      if (idx[q] < lo || idx[q] >= hi) continue;  // the hint was off: the whole set below
      std::nth_element(band[q], band[q] + (idx[q] - lo), band[q + 1]);
      quartiles[q] = band[q][idx[q] - lo];
      found[q] = true;
    }
    if (found[0] && found[1] && found[2]) return;
  }
  std::copy(values, values + n, scratch);
  // Without a usable hint: the median first, then each quartile within the half the median's
  // selection left it in. (scratch is a permutation of the values in either case.)
  if (!found[1]) {
    std::nth_element(scratch, scratch + idx[1], scratch + n);
    quartiles[1] = scratch[idx[1]];
    if (!found[0]) {
      if (idx[0] < idx[1]) std::nth_element(scratch, scratch + idx[0], scratch + idx[1]);
      quartiles[0] = scratch[idx[0]];
      found[0] = true;
    }
    if (!found[2]) {
      if (idx[2] > idx[1]) std::nth_element(scratch + idx[1] + 1, scratch + idx[2], scratch + n);
      quartiles[2] = scratch[idx[2]];
      found[2] = true;
    }
  }
  for (int q : {0, 2}) {
    if (found[q]) continue;
    std::nth_element(scratch, scratch + idx[q], scratch + n);
    quartiles[q] = scratch[idx[q]];
  }
}

double AnalyticEngine::KdeMode(const float* values, int n, int grid, float* scratch,
                               double* bandwidth, double* robust_sd, const float* quartile_hint,
                               float* quartiles) {
  // Quartiles by selection, the same order statistics a sort gives (a full sort cost a tenth
  // of the seed configuration's pipeline; the selection alone was still 18 % of it until it
  // took the previous estimate's quartiles as hints).
  float q[3];
  SelectQuartiles(values, n, scratch, quartile_hint, q);
  if (quartiles != nullptr) std::copy(q, q + 3, quartiles);
  const double median = q[1];
  const double q25 = q[0];
  const double iqr = static_cast<double>(q[2]) - q25;
  // Σ term(values[i]) in four partial sums (one chain of additions was latency-bound: these
  // two sums and the Newton sums below took two fifths of this function's time, perf).
  auto sum4 = [values, n](auto term) {
    double lane[4] = {0.0, 0.0, 0.0, 0.0};
    int i = 0;
    for (; i + 4 <= n; i += 4) {
      for (int j = 0; j < 4; ++j) lane[j] += term(values[i + j]);
    }
    for (; i < n; ++i) lane[0] += term(values[i]);
    return (lane[0] + lane[1]) + (lane[2] + lane[3]);
  };
  const double mean = sum4([](double v) { return v; }) / n;
  const double var = sum4([mean](double v) { return (v - mean) * (v - mean); });
  const double sd = std::sqrt(var / std::max(1, n - 1));
  // Silverman's rule of thumb: h = 0.9 · min(sd, IQR/1.34) · n^(−1/5).
  double spread = iqr > 0.0 ? std::min(sd, iqr / 1.34) : sd;
  if (!(spread > 0.0)) spread = std::max(std::abs(median) * 1e-12, 1e-300);
  const double h = 0.9 * spread * std::pow(static_cast<double>(n), -0.2);
  *bandwidth = h;
  *robust_sd = iqr > 0.0 ? iqr / 1.349 : sd;
  // Coarse grid over median ± 3 robust spreads (the pair estimates have heavy tails: ratios),
  // then mean-shift (the fixed-point iteration of a Gaussian KDE's mode) from the best node.
  const double lo = median - 3.0 * spread, hi = median + 3.0 * spread;
  const double inv2h2 = 1.0 / (2.0 * h * h);
  // The coarse search uses a binned KDE (linear binning onto the grid, then the discrete
  // convolution with the Gaussian kernel truncated at 4 h; Wand 1994): O(n + grid·kernel)
  // instead of O(n·grid) exponentials, which made Estimate() cost ≈ 9 ms for 4096 pairs. Its
  // node only seeds the exact mean-shift below, so the returned mode is unchanged in kind.
  const double step = (hi - lo) / (grid - 1);
  const double inv_step = 1.0 / step;  // a product per value, not a division
  std::vector<double> counts(static_cast<size_t>(grid), 0.0);
  for (int i = 0; i < n; ++i) {
    const double u = (values[i] - lo) * inv_step;
    if (!(u >= 0.0) || u > grid - 1) continue;  // beyond ±3 spreads: the tails
    const int g = std::min(static_cast<int>(u), grid - 2);
    const double frac = u - g;
    counts[g] += 1.0 - frac;
    counts[g + 1] += frac;
  }
  const int half = std::clamp(static_cast<int>(std::ceil(4.0 * h / step)), 0, grid - 1);
  std::vector<double> kernel(static_cast<size_t>(half) + 1);
  for (int j = 0; j <= half; ++j) kernel[j] = std::exp(-(j * step) * (j * step) * inv2h2);
  double best_x = median, best_f = -1.0;
  int best_g = -1;
  double f_prev = 0.0, f_best_prev = 0.0, f_best_next = 0.0;
  for (int g = 0; g < grid; ++g) {
    double f = 0.0;
    for (int j = std::max(0, g - half); j <= std::min(grid - 1, g + half); ++j) {
      f += counts[j] * kernel[std::abs(j - g)];
    }
    if (g == best_g + 1) f_best_next = f;
    if (f > best_f) {
      best_f = f;
      best_x = lo + step * g;
      best_g = g;
      f_best_prev = f_prev;
    }
    f_prev = f;
  }
  // The parabola through the best node and its neighbours puts the start within a small
  // fraction of a node of the peak: Newton below then needs a step fewer (it took 3.25 on
  // average from the node).
  if (best_g > 0 && best_g < grid - 1) {
    const double curvature = f_best_prev - 2.0 * best_f + f_best_next;
    if (curvature < 0.0) {
      const double offset = 0.5 * (f_best_prev - f_best_next) / curvature;
      if (std::abs(offset) <= 0.5) best_x += offset * step;
    }
  }
  // The exact KDE's local maximum next to that start, over the values within ±4 h of x (the
  // kernel beyond is < e^-8 of its peak), stopping when it is within ≈ 1e-6 h: far below the
  // estimate's own spread. With S0 = Σk, S1 = Σk·z, S2 = Σk·z² (z = v − x): f ∝ S0,
  // f' ∝ S1/h², f'' ∝ (S2/h² − S0)/h². Newton's step −f'/f'' = S1 / (S0 − S2/h²) where f is
  // concave (quadratic convergence: 2–4 steps), else the mean-shift step S1/S0 (always uphill,
  // but linear: it took tens of steps, each ~n/2 exponentials, and was 40 % of the seed
  // configuration's pipeline). Both stop at the same stationary point.
  // The sums run over the values within ±(4 h + margin) of the centre they were gathered at,
  // in their original order, so they hold every value within 4 h of x while x stays within
  // `margin` of that centre (they are gathered again when it leaves); the order of the
  // additions (two interleaved sums over the gathered values) depends on that centre, the
  // result on it only by rounding.
  const double margin = 2.0 * h;
  double centre = best_x;
  int m = 0;
  auto gather = [&] {
    const double reach = 4.0 * h + margin;
    m = 0;
    for (int i = 0; i < n; ++i) {
      scratch[m] = values[i];
      m += std::abs(values[i] - centre) <= reach ? 1 : 0;
    }
  };
  gather();
  double x = best_x;
  const double inv_h2 = 2.0 * inv2h2;
  for (int it = 0; it < 200; ++it) {
    if (std::abs(x - centre) > margin) {
      centre = x;
      gather();
    }
    // Two interleaved sets of sums (as the moments above: one chain of additions each).
    double s0a = 0.0, s1a = 0.0, s2a = 0.0, s0b = 0.0, s1b = 0.0, s2b = 0.0;
    auto add = [&](int i, double* s0, double* s1, double* s2) {
      const double z = scratch[i] - x;
      if (std::abs(z) > 4.0 * h) return;
      const double k = std::exp(static_cast<float>(-z * z * inv2h2));
      *s0 += k;
      *s1 += k * z;
      *s2 += k * z * z;
    };
    int i2 = 0;
    for (; i2 + 2 <= m; i2 += 2) {
      add(i2, &s0a, &s1a, &s2a);
      add(i2 + 1, &s0b, &s1b, &s2b);
    }
    if (i2 < m) add(i2, &s0a, &s1a, &s2a);
    const double s0 = s0a + s0b, s1 = s1a + s1b, s2 = s2a + s2b;
    if (!(s0 > 0.0)) break;
    const double curvature = s0 - s2 * inv_h2;  // −f'' (up to the positive factor)
    double dx = s1 / s0;                        // mean-shift
    bool newton_step = false;
    if (curvature > 0.0) {
      const double newton = s1 / curvature;
      if (std::abs(newton) <= h) {  // trust Newton within one bandwidth
        dx = newton;
        newton_step = true;
      }
    }
    x += dx;
    // A Newton step of e leaves an error of order e²/h (quadratic convergence, the KDE's
    // derivatives scaling with h): below 1e-6 h after a step of 1e-3 h, without the pass
    // that would only confirm it.
    if (std::abs(dx) <= (newton_step ? 1e-3 : 1e-6) * h) break;
  }
  return x;
}

EngineEstimate AnalyticEngine::Estimate() {
  EngineEstimate e;
  e.samples = samples_;
  const int n = reservoir_count_;
  if (n < 20) return e;
  const size_t k = options_.reservoir_size;
  double mode[4];
  // Pairs sharing a moment share its noise, and so do moments less than prefilter_samples
  // apart (pair_stride dynamic samples separate consecutive ones).
  const double shared =
      options_.pairs_per_sample *
      std::max(1.0, static_cast<double>(options_.prefilter_samples) / options_.pair_stride);
  const double n_eff = std::max(1.0, static_cast<double>(n) / shared);
  for (int p = 0; p < 4; ++p) {
    double h = 0.0, sd = 0.0;
    // The previous estimate's quartiles as selection hints: the reservoir moves little between
    // estimates. They only speed the selection up (its result is exact either way), so they
    // are not checkpointed.
    const float* hint = have_quartile_hints_ ? quartile_hints_[p].data() : nullptr;
    mode[p] = KdeMode(reservoir_.data() + p * k, n, options_.kde_grid, scratch_.data(), &h, &sd,
                      hint, quartile_hints_[p].data());
    summary_.bandwidth[p] = h;
    e.cov_rl(p, p) = sd * sd / n_eff;
  }
  have_quartile_hints_ = true;
  e.r_in_a1 = Vec2(mode[0], mode[1]);
  e.l_in_a1 = Vec2(mode[2], mode[3]);
  e.valid = true;
  return e;
}

namespace {
void SavePrefilterEntry(const AnalyticEngine::PrefilterEntry& e, ArchiveWriter* w) {
  w->Matrix(e.d_mps2);
  w->Matrix(e.s_mps2);
  w->F64(e.sin_psi);
  w->F64(e.cos_psi);
  w->F64(e.omega2);
}
Status LoadPrefilterEntry(ArchiveReader* r, const char* what, AnalyticEngine::PrefilterEntry* e) {
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&e->d_mps2, what));
  ACCELPOS_RETURN_IF_ERROR(r->Matrix(&e->s_mps2, what));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&e->sin_psi, what));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&e->cos_psi, what));
  return r->F64(&e->omega2, what);
}
}  // namespace

void AnalyticEngine::Save(ArchiveWriter* w) const {
  w->Tag(0x414e4104);  // "ANA" v4: v3 (v2: the paired samples only, a float reservoir; v3: the
                       // prefilter) with the window as LinearMoments and its running sums
  w->I64(prefilter_write_);
  w->I64(prefilter_count_);
  w->I64(since_static_);
  // The running sums as they are (they carry the rounding of the entries that left the ring).
  SavePrefilterEntry(prefilter_sum_, w);
  // The filled entries only (the ring's first `count` until it wraps, as the window's below).
  for (int i = 0; i < prefilter_count_; ++i) {
    SavePrefilterEntry(prefilter_[static_cast<std::size_t>(i)], w);
  }
  w->I64(window_write_);
  w->I64(window_count_);
  w->I64(dynamic_count_);
  // Only the filled entries: until a ring wraps they are its first `count` (a young session's
  // checkpoint is small), after that all of them.
  for (int i = 0; i < window_count_; ++i) {
    const LinearMoment& s = window_[static_cast<std::size_t>(i)];
    w->F64(s.omega2_rad2_s2);
    w->Matrix(s.d_mps2);
    w->Matrix(s.v_mps2);
  }
  for (const LinearMoment* sum : {&window_sum_, &slow_sum_}) {
    w->F64(sum->omega2_rad2_s2);
    w->Matrix(sum->d_mps2);
    w->Matrix(sum->v_mps2);
  }
  w->I64(slow_count_);
  w->I64(reservoir_write_);
  w->I64(reservoir_count_);
  const std::size_t k = options_.reservoir_size;
  for (std::size_t p = 0; p < 4; ++p) {
    w->Floats(reservoir_.data() + p * k, static_cast<std::size_t>(reservoir_count_));
  }
  w->I64(samples_);
  const AnalyticEngineSummary& m = summary_;
  for (long long v : {m.pairs_tried, m.pairs_accepted, m.skipped_small_omega,
                      m.skipped_small_omega2_difference, m.skipped_small_u, m.skipped_solver}) {
    w->I64(v);
  }
  w->Doubles(m.bandwidth, 4);
}

Status AnalyticEngine::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x414e4104, "analytic"));
  std::int64_t f[3];
  for (auto& x : f) ACCELPOS_RETURN_IF_ERROR(r->I64(&x, "analytic prefilter counters"));
  const std::int64_t pn = options_.prefilter_samples;
  // With the prefilter off the ring is never written: both counters stay 0.
  const std::int64_t ring = pn > 1 ? pn : 0;
  if (f[1] < 0 || f[1] > ring || f[0] < 0 || (ring > 0 && f[0] >= ring) ||
      (ring == 0 && f[0] != 0) || (f[1] < ring && f[0] != f[1]) || f[2] < 0) {
    return DataLoss("checkpoint: analytic prefilter counters do not fit the configuration");
  }
  prefilter_write_ = static_cast<int>(f[0]);
  prefilter_count_ = static_cast<int>(f[1]);
  since_static_ = f[2];
  ACCELPOS_RETURN_IF_ERROR(LoadPrefilterEntry(r, "analytic prefilter sums", &prefilter_sum_));
  for (int i = 0; i < prefilter_count_; ++i) {
    ACCELPOS_RETURN_IF_ERROR(
        LoadPrefilterEntry(r, "analytic prefilter", &prefilter_[static_cast<std::size_t>(i)]));
  }
  std::int64_t v[3];
  for (auto& x : v) ACCELPOS_RETURN_IF_ERROR(r->I64(&x, "analytic counters"));
  const std::int64_t window_size = static_cast<std::int64_t>(window_.size());
  if (v[1] < 0 || v[1] > window_size || v[0] < 0 || v[0] >= window_size ||
      (v[1] < window_size && v[0] != v[1])) {
    return DataLoss("checkpoint: analytic window counters do not fit the configuration");
  }
  window_write_ = static_cast<int>(v[0]);
  window_count_ = static_cast<int>(v[1]);
  dynamic_count_ = v[2];
  for (int i = 0; i < window_count_; ++i) {
    LinearMoment& s = window_[static_cast<std::size_t>(i)];
    ACCELPOS_RETURN_IF_ERROR(r->F64(&s.omega2_rad2_s2, "analytic window"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&s.d_mps2, "analytic window"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&s.v_mps2, "analytic window"));
  }
  for (LinearMoment* sum : {&window_sum_, &slow_sum_}) {
    ACCELPOS_RETURN_IF_ERROR(r->F64(&sum->omega2_rad2_s2, "analytic window sums"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&sum->d_mps2, "analytic window sums"));
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&sum->v_mps2, "analytic window sums"));
  }
  std::int64_t slow = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&slow, "analytic slow moments"));
  if (slow < 0 || slow > window_count_) {
    return DataLoss("checkpoint: analytic slow-moment count exceeds the window's");
  }
  slow_count_ = static_cast<int>(slow);
  std::int64_t rw = 0, rc = 0, n = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&rw, "analytic reservoir write"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&rc, "analytic reservoir count"));
  const std::int64_t k = options_.reservoir_size;
  if (rc < 0 || rc > k || rw < 0 || rw >= k || (rc < k && rw != rc)) {
    return DataLoss("checkpoint: analytic reservoir counters do not fit the configuration");
  }
  reservoir_write_ = static_cast<int>(rw);
  reservoir_count_ = static_cast<int>(rc);
  for (std::int64_t p = 0; p < 4; ++p) {
    ACCELPOS_RETURN_IF_ERROR(
        r->Floats(reservoir_.data() + p * k, static_cast<std::size_t>(rc), "analytic reservoir"));
  }
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "analytic samples"));
  samples_ = n;
  AnalyticEngineSummary& m = summary_;
  for (long long* p : {&m.pairs_tried, &m.pairs_accepted, &m.skipped_small_omega,
                       &m.skipped_small_omega2_difference, &m.skipped_small_u, &m.skipped_solver}) {
    std::int64_t x = 0;
    ACCELPOS_RETURN_IF_ERROR(r->I64(&x, "analytic summary"));
    *p = x;
  }
  return r->Doubles(m.bandwidth, 4, "analytic bandwidth");
}

}  // namespace accelpos::positioning
