#include "core/positioning/rls_engine.h"

#include <algorithm>
#include <cmath>

namespace accelpos::positioning {
namespace {
// K = alpha J − omega² I (§3) with J the +90° rotation.
Mat2 KinematicMatrix(double omega_sq, double alpha) {
  Mat2 k;
  k << -omega_sq, -alpha, alpha, -omega_sq;
  return k;
}
constexpr long long kRefreshEvery = 1000;  // used samples between residual-reference updates
}  // namespace

Status RlsEngineOptions::Validate() const {
  if (!(min_excitation_rad2_s2 >= 0.0)) {
    return InvalidArgument("rls: min_excitation_rad2_s2 must be >= 0");
  }
  if (!(alpha_noise_variance >= 0.0)) {
    return InvalidArgument("rls: alpha_noise_variance must be >= 0");
  }
  if (min_samples < 10) return InvalidArgument("rls: min_samples must be >= 10");
  if (tau_block_samples < 2) return InvalidArgument("rls: tau_block_samples must be >= 2");
  return Status::Ok();
}

Result<RlsEngine> RlsEngine::Create(const RlsEngineOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  RlsEngine e;
  e.options_ = options;
  return e;
}

double RlsEngine::Equation::Tau() const {
  if (blocks < kMinTauBlocks || !(mean_square > 0.0)) return 1.0;
  return std::max(1.0, long_run / mean_square);
}

void RlsEngine::Accumulate(Equation* eq, const Mat2& k, const Vec2& b) {
  eq->ktb.noalias() += k.transpose() * b;
  eq->btb += b.squaredNorm();
  if (n_ <= options_.min_samples) return;  // no reference estimate yet
  const Vec2 e = b - k * eq->x;
  eq->block_sum += e;
  eq->block_e2 += e.squaredNorm();
  if (++eq->block_n == options_.tau_block_samples) {
    ++eq->blocks;
    const double w = 1.0 / static_cast<double>(std::min<long long>(eq->blocks, kTauMemoryBlocks));
    const double n = static_cast<double>(eq->block_n);
    eq->long_run += w * (eq->block_sum.squaredNorm() / n - eq->long_run);
    eq->mean_square += w * (eq->block_e2 / n - eq->mean_square);
    eq->block_sum.setZero();
    eq->block_e2 = 0.0;
    eq->block_n = 0;
  }
}

void RlsEngine::Refresh() {
  const double denom = d_ - weight_ * options_.alpha_noise_variance;
  if (!(denom > 0.0)) return;
  l_eq_.x = l_eq_.ktb / denom;
  r_eq_.x = r_eq_.ktb / denom;
}

void RlsEngine::Push(const RlsSample& s) {
  if (s.is_static) return;
  const double w2 = s.omega_sq_rad2_s2;
  const double q2 = w2 * w2 + s.alpha_rad_s2 * s.alpha_rad_s2;
  if (q2 < options_.min_excitation_rad2_s2 * options_.min_excitation_rad2_s2) return;
  const Mat2 k = KinematicMatrix(w2, s.alpha_rad_s2);
  ++n_;
  weight_ += 1.0;
  d_ += q2;
  Accumulate(&l_eq_, k, s.d_mps2);
  Accumulate(&r_eq_, k, s.s_minus_g_mps2);
  if (n_ == options_.min_samples || (n_ > options_.min_samples && n_ % kRefreshEvery == 0)) {
    Refresh();
  }
}

void RlsEngine::Discount(double fraction) {
  d_ *= fraction;
  weight_ *= fraction;
  for (Equation* eq : {&l_eq_, &r_eq_}) {
    eq->ktb *= fraction;
    eq->btb *= fraction;
  }
}

void RlsEngine::Save(ArchiveWriter* w) const {
  w->Tag(0x524c5303);  // "RLS" v3: batch means instead of the 32-lag ring
  w->F64(options_.alpha_noise_variance);
  w->I64(options_.tau_block_samples);
  w->F64(d_);
  w->F64(weight_);
  w->I64(n_);
  w->I64(pushed_);
  for (const Equation* eq : {&l_eq_, &r_eq_}) {
    w->Matrix(eq->ktb);
    w->F64(eq->btb);
    w->Matrix(eq->block_sum);
    w->F64(eq->block_e2);
    w->I64(eq->block_n);
    w->F64(eq->long_run);
    w->F64(eq->mean_square);
    w->I64(eq->blocks);
    w->Matrix(eq->x);
  }
}

Status RlsEngine::Load(ArchiveReader* r) {
  ACCELPOS_RETURN_IF_ERROR(r->Tag(0x524c5303, "rls"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&options_.alpha_noise_variance, "rls alpha variance"));
  std::int64_t block = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&block, "rls tau block"));
  if (block < 2 || block > (1LL << 30)) return DataLoss("checkpoint: rls tau block out of range");
  options_.tau_block_samples = static_cast<int>(block);
  ACCELPOS_RETURN_IF_ERROR(r->F64(&d_, "rls normal scalar"));
  ACCELPOS_RETURN_IF_ERROR(r->F64(&weight_, "rls weight"));
  std::int64_t n = 0, pushed = 0;
  ACCELPOS_RETURN_IF_ERROR(r->I64(&n, "rls n"));
  ACCELPOS_RETURN_IF_ERROR(r->I64(&pushed, "rls pushed"));
  n_ = n;
  pushed_ = pushed;
  for (Equation* eq : {&l_eq_, &r_eq_}) {
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&eq->ktb, "rls ktb"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&eq->btb, "rls btb"));
    std::int64_t block_n = 0, blocks = 0;
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&eq->block_sum, "rls block sum"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&eq->block_e2, "rls block square sum"));
    ACCELPOS_RETURN_IF_ERROR(r->I64(&block_n, "rls block count"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&eq->long_run, "rls long-run variance"));
    ACCELPOS_RETURN_IF_ERROR(r->F64(&eq->mean_square, "rls mean square"));
    ACCELPOS_RETURN_IF_ERROR(r->I64(&blocks, "rls blocks count"));
    if (block_n < 0 || block_n >= block || blocks < 0) {
      return DataLoss("checkpoint: rls residual counts out of range");
    }
    eq->block_n = block_n;
    eq->blocks = blocks;
    ACCELPOS_RETURN_IF_ERROR(r->Matrix(&eq->x, "rls x"));
  }
  return Status::Ok();
}

EngineEstimate RlsEngine::Estimate() const {
  EngineEstimate e;
  e.samples = n_;
  const double denom = d_ - weight_ * options_.alpha_noise_variance;
  if (n_ < options_.min_samples || !(denom > 0.0)) return e;
  e.valid = true;
  e.l_in_a1 = l_eq_.ktb / denom;
  e.r_in_a1 = r_eq_.ktb / denom;
  // Residual sum Σ|b − K x|² = Σ|b|² − 2 x·Σ Kᵀb + |x|² Σ (omega⁴ + alpha²), per component.
  auto variance = [&](const Equation& eq, const Vec2& x) {
    const double rss = std::max(0.0, eq.btb - 2.0 * x.dot(eq.ktb) + x.squaredNorm() * d_);
    const double sigma2 = rss / std::max(weight_ / n_, 2.0 * weight_ - 2.0 * weight_ / n_);
    return sigma2 * eq.Tau() / denom;
  };
  e.cov_rl.setZero();
  e.cov_rl.topLeftCorner<2, 2>() = variance(r_eq_, e.r_in_a1) * Mat2::Identity();
  e.cov_rl.bottomRightCorner<2, 2>() = variance(l_eq_, e.l_in_a1) * Mat2::Identity();
  return e;
}

}  // namespace accelpos::positioning
