#pragma once
// The measurement update of both EKFs (ekf_seed.h, ekf_augmented.h), for their 6 and 8 states.
// Defined in sequential_update.cc for N = 6 and N = 8 only.

#include "core/common/eigen_types.h"
#include "core/common/simd.h"

namespace accelpos::positioning {

struct EkfStepInfo {
  Vec5 innovation = Vec5::Zero();
  double nis = 0.0;  // innovationᵀ S⁻¹ innovation, χ²(5) when the filter is consistent
  // The difference channels' innovation ν_d = ν[0:2] projected on l: score_l = H_dlᵀ S_dd⁻¹ ν_d
  // and information_l = H_dlᵀ S_dd⁻¹ H_dl, with H_dl = ∂d/∂l = alpha J − omega² I and S_dd
  // the d block of S. Summed over a window they give the generalised likelihood ratio test
  // of a jump of l (any one sensor that slips moves l = A2 − A1; convergence.h): a jump Δ adds
  // H_dl Δ to every ν_d, coherently over the window. Only d: it holds no gravity, so the
  // gravity angle's errors (the seed EKF's integrated psi between holds) do not enter. Zero
  // when the filter's jump_score option is off.
  Vec2 score_l = Vec2::Zero();
  Mat2 information_l = Mat2::Zero();
};

// The EKF measurement update of both filters: the five measurements whitened (W = L⁻¹,
// R = L Lᵀ, measurement_noise.h WhiteningOf) and applied one scalar at a time with H kept at the
// prior x. In exact arithmetic that is the joint update (same x, P and NIS: the sequential
// innovations are independent with variances s_i); it costs O(5 N²) instead of the joint
// form's dense N×N products and 5×5 factorisation, which were most of the filters' time.
// Each scalar update is the Joseph form, expanded: with a = P hᵀ, s = h a + 1,
//   P ← (I − k h) P (I − k h)ᵀ + k kᵀ = P − k aᵀ − a kᵀ + s k kᵀ,
// whose error is second order in the gain's (the Joseph form's point); (r, c) and (c, r) then
// differ by rounding, and P is made exactly symmetric after the five updates. `h` and
// `innovation` are the unwhitened ones (rows [dx, dy, sx, sy, omega_gyro]); info gets the
// innovation, the NIS νᵀ S⁻¹ ν (Σ ν̃ᵢ² / sᵢ) and, with `jump_score`, score_l / information_l
// (from the prior P).
//
// `hold_distances`: the distance states (2..5) are considered, not estimated (a Schmidt
// update): their gain rows are zero, so x and P of r, l stay as they are, while the other
// states' update still accounts for their uncertainty. The expanded Joseph form above is exact
// for any gain, so P stays the covariance of the (now suboptimal) estimate. For static samples
// (positioning-math.md §3: no information on the geometry): with omega ≈ alpha ≈ 0 the rows'
// l and r columns vanish, and what moved the distances was their correlation with alpha
// linearised at ≈ 0, against a residual that is the calibration's gravity leak, not motion.
// Measured with the other changes of 24 Dec 2026 in place (docs/accuracy.md, last section):
// slow seed 11, perturbed calibration, seed EKF 189 % without, 6.1 % with; random perturbed,
// worst of seeds 6–15, 4.9 → 2.0 %.
template <int N>
void SequentialJosephUpdate(const Eigen::Matrix<double, 5, N>& h, const Vec5& innovation,
                            const Mat5& r, const Mat5& whitening, Eigen::Matrix<double, N, 1>* x,
                            Eigen::Matrix<double, N, N>* p, EkfStepInfo* info,
                            bool hold_distances = false, bool jump_score = true);

namespace internal {
// SequentialJosephUpdate with the given clone (core/common/simd.h), which the CPU must
// support; SequentialJosephUpdate takes SelectedSimdLevel()'s. The AVX2 clone made the seed
// configuration's pipeline 5–7 % faster (README "Pipeline and service speed").
template <int N>
void SequentialJosephUpdateWith(SimdLevel level, const Eigen::Matrix<double, 5, N>& h,
                                const Vec5& innovation, const Mat5& r, const Mat5& whitening,
                                Eigen::Matrix<double, N, 1>* x, Eigen::Matrix<double, N, N>* p,
                                EkfStepInfo* info, bool hold_distances, bool jump_score);
}  // namespace internal

}  // namespace accelpos::positioning
