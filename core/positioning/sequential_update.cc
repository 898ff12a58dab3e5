#include "core/positioning/sequential_update.h"

// Both clones of the update come from UpdateBody below (the one definition); core/common/simd.h
// says why they agree bit for bit.

namespace accelpos::positioning {
namespace {

template <int N>
[[gnu::always_inline]] inline void UpdateBody(const Eigen::Matrix<double, 5, N>& h,
                                              const Vec5& innovation, const Mat5& r,
                                              const Mat5& whitening, Eigen::Matrix<double, N, 1>* x,
                                              Eigen::Matrix<double, N, N>* p, EkfStepInfo* info,
                                              bool hold_distances, bool jump_score) {
  using VecN = Eigen::Matrix<double, N, 1>;
  info->innovation = innovation;
  // EkfStepInfo::score_l from the scalar updates below, see there; while the distances' gains
  // are held the second update's P is not P − a₀a₀ᵀ/s₀, so then from S_dd directly.
  const bool score_from_updates = jump_score && !hold_distances;
  if (jump_score && hold_distances) {  // the d rows' own S block, S_dd = H_d P H_dᵀ + R_dd
    const Eigen::Matrix<double, N, 2> p_hdt = p->lazyProduct(h.template topRows<2>().transpose());
    Mat2 s_dd = h.template topRows<2>().lazyProduct(p_hdt) + r.template block<2, 2>(0, 0);
    s_dd(0, 1) = s_dd(1, 0) = 0.5 * (s_dd(0, 1) + s_dd(1, 0));
    const Mat2 h_dl = h.template block<2, 2>(0, 4);
    const Mat2 s_inv_h = s_dd.inverse() * h_dl;  // 2×2, positive definite
    info->score_l.noalias() = s_inv_h.transpose() * innovation.template head<2>();
    info->information_l.noalias() = h_dl.transpose() * s_inv_h;
  }
  // Column i: the whitened measurement i's Jacobian row (contiguous for the products below).
  Eigen::Matrix<double, N, 5> hw;
  Vec5 nu;
  for (int i = 0; i < 5; ++i) {  // W lower triangular
    hw.col(i) = whitening(i, 0) * h.row(0).transpose();
    nu[i] = whitening(i, 0) * innovation[0];
    for (int j = 1; j <= i; ++j) {
      hw.col(i) += whitening(i, j) * h.row(j).transpose();
      nu[i] += whitening(i, j) * innovation[j];
    }
  }
  double s0 = 1.0, s1 = 1.0, c01 = 0.0, e0 = 0.0, e1 = 0.0;
  double nis = 0.0;
  for (int i = 0; i < 5; ++i) {
    const VecN hi = hw.col(i);
    // P hᵀ as a sum of P's columns: N dot products of rows, each ending in a horizontal sum,
    // made the seed configuration 4 % slower (0.95 against 0.99 M samples/s, 25 Dec 2026).
    VecN a = VecN::Zero();
    for (int c = 0; c < N; ++c) a += p->col(c) * hi[c];
    const double s = hi.dot(a) + 1.0;
    const double inv_s = 1.0 / s;  // one division, not N
    VecN k = a * inv_s;
    if (hold_distances) k.template segment<4>(2).setZero();
    const double v = nu[i];
    if (score_from_updates && i == 0) {
      s0 = s;
      e0 = v;
      c01 = hw.col(1).dot(a);  // h_w1 P h_w0ᵀ
    } else if (score_from_updates && i == 1) {
      s1 = s;
      e1 = v;  // ν_w1 − (c₀₁/s₀) ν_w0: the first update's correction of it, below
    }
    nis += v * v * inv_s;
    x->noalias() += v * k;
    // The later measurements' innovations at the updated x (H fixed at the prior).
    for (int j = i + 1; j < 5; ++j) nu[j] -= hw.col(j).dot(k) * v;
    // s k kᵀ − k aᵀ − a kᵀ = k bᵀ − a kᵀ with b = s k − a: two products an element instead of
    // four (this loop was most of both filters' time, perf), column by column (vectorised).
    const VecN b = s * k - a;
    for (int c = 0; c < N; ++c) {
      const double kc = k[c], bc = b[c];
      for (int rr = 0; rr < N; ++rr) (*p)(rr, c) += k[rr] * bc - a[rr] * kc;
    }
  }
  // (r, c) and (c, r) differ by rounding now: P made exactly symmetric again, once.
  for (int c = 0; c < N; ++c) {
    for (int rr = c + 1; rr < N; ++rr) {
      (*p)(rr, c) = (*p)(c, rr) = 0.5 * ((*p)(rr, c) + (*p)(c, rr));
    }
  }
  info->nis = nis;
  if (score_from_updates) {
    // W is lower triangular, so the first two whitened rows combine the d rows alone, with
    // W_dd = L_dd⁻¹: S_w = H_w P H_wᵀ + I = W_dd S_dd W_ddᵀ, and score_l = H_wlᵀ S_w⁻¹ ν_w =
    // H_dlᵀ S_dd⁻¹ ν_d, information_l = H_wlᵀ S_w⁻¹ H_wl (H_wl: the whitened rows' l columns).
    // The first two scalar updates decorrelate that pair: e₀ = ν_w0 with variance s₀, and
    // e₁ = ν_w1 − (c₀₁/s₀) e₀ with variance s₁ (c₀₁ = h_w1 a₀ = S_w(0,1); s₁ = h_w1 P₁ h_w1ᵀ + 1
    // with P₁ = P − a₀a₀ᵀ/s₀, what the Joseph form gives in exact arithmetic), whose l rows
    // are g₀ = H_wl row 0 and g₁ = H_wl row 1 − (c₀₁/s₀) g₀: score_l = Σ gᵢ eᵢ/sᵢ and
    // information_l = Σ gᵢgᵢᵀ/sᵢ, without the O(N²) P H_dᵀ (6 % of the seed configuration,
    // 25 Dec 2026) or a 2×2 inverse.
    const Vec2 g0(hw(4, 0), hw(5, 0));
    const Vec2 g1 = Vec2(hw(4, 1), hw(5, 1)) - (c01 / s0) * g0;
    const double w0 = 1.0 / s0, w1 = 1.0 / s1;
    info->score_l = (e0 * w0) * g0 + (e1 * w1) * g1;
    info->information_l = w0 * g0 * g0.transpose() + w1 * g1 * g1.transpose();
  }
}

// SequentialJosephUpdate's arguments, passed on to a clone.
template <int N>
struct UpdateArgs {
  const Eigen::Matrix<double, 5, N>& h;
  const Vec5& innovation;
  const Mat5& r;
  const Mat5& whitening;
  Eigen::Matrix<double, N, 1>* x;
  Eigen::Matrix<double, N, N>* p;
  EkfStepInfo* info;
  bool hold_distances;
  bool jump_score;
};

// The clones' entry points. GCC and Clang inline the always_inline body into each and compile
// it for the entry's ISA; what the body calls without inlining keeps its own baseline code, so
// nothing beyond the baseline runs on a CPU without AVX2.
template <int N>
void UpdateBaseline(const UpdateArgs<N>& a) {
  UpdateBody<N>(a.h, a.innovation, a.r, a.whitening, a.x, a.p, a.info, a.hold_distances,
                a.jump_score);
}
template <int N>
[[gnu::target("avx2")]] void UpdateAvx2(const UpdateArgs<N>& a) {
  UpdateBody<N>(a.h, a.innovation, a.r, a.whitening, a.x, a.p, a.info, a.hold_distances,
                a.jump_score);
}

}  // namespace

namespace internal {

template <int N>
void SequentialJosephUpdateWith(SimdLevel level, const Eigen::Matrix<double, 5, N>& h,
                                const Vec5& innovation, const Mat5& r, const Mat5& whitening,
                                Eigen::Matrix<double, N, 1>* x, Eigen::Matrix<double, N, N>* p,
                                EkfStepInfo* info, bool hold_distances, bool jump_score) {
  const UpdateArgs<N> args{h, innovation, r, whitening, x, p, info, hold_distances, jump_score};
  if (level == SimdLevel::kAvx2) {
    UpdateAvx2<N>(args);
  } else {
    UpdateBaseline<N>(args);
  }
}

template void SequentialJosephUpdateWith<6>(SimdLevel, const Eigen::Matrix<double, 5, 6>&,
                                            const Vec5&, const Mat5&, const Mat5&, Vec6*, Mat6*,
                                            EkfStepInfo*, bool, bool);
template void SequentialJosephUpdateWith<8>(SimdLevel, const Eigen::Matrix<double, 5, 8>&,
                                            const Vec5&, const Mat5&, const Mat5&,
                                            Eigen::Matrix<double, 8, 1>*,
                                            Eigen::Matrix<double, 8, 8>*, EkfStepInfo*, bool, bool);

}  // namespace internal

template <int N>
void SequentialJosephUpdate(const Eigen::Matrix<double, 5, N>& h, const Vec5& innovation,
                            const Mat5& r, const Mat5& whitening, Eigen::Matrix<double, N, 1>* x,
                            Eigen::Matrix<double, N, N>* p, EkfStepInfo* info, bool hold_distances,
                            bool jump_score) {
  static const SimdLevel level = SelectedSimdLevel();
  internal::SequentialJosephUpdateWith<N>(level, h, innovation, r, whitening, x, p, info,
                                          hold_distances, jump_score);
}

template void SequentialJosephUpdate<6>(const Eigen::Matrix<double, 5, 6>&, const Vec5&,
                                        const Mat5&, const Mat5&, Vec6*, Mat6*, EkfStepInfo*, bool,
                                        bool);
template void SequentialJosephUpdate<8>(const Eigen::Matrix<double, 5, 8>&, const Vec5&,
                                        const Mat5&, const Mat5&, Eigen::Matrix<double, 8, 1>*,
                                        Eigen::Matrix<double, 8, 8>*, EkfStepInfo*, bool, bool);

}  // namespace accelpos::positioning
