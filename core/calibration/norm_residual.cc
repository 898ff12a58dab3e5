#include "core/calibration/norm_residual.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace accelpos::calibration {

namespace {

// Running sums of one class of samples.
struct Accumulator {
  std::int64_t n = 0;
  double sum = 0.0, sum_sq = 0.0, max_abs = 0.0;
  void Add(double e) {
    ++n;
    sum += e;
    sum_sq += e * e;
    max_abs = std::max(max_abs, std::abs(e));
  }
  NormResidualStats Stats() const {
    NormResidualStats s;
    s.samples = n;
    if (n > 0) {
      s.mean_g = sum / static_cast<double>(n);
      s.rms_g = std::sqrt(sum_sq / static_cast<double>(n));
      s.max_abs_g = max_abs;
    }
    return s;
  }
};

}  // namespace

nlohmann::json NormResidualStats::ToJson() const {
  return {{"samples", samples}, {"mean_g", mean_g}, {"rms_g", rms_g}, {"max_abs_g", max_abs_g}};
}

nlohmann::json NormResidualReport::ToJson() const {
  return {
      {"static", static_periods.ToJson()}, {"motion", motion.ToJson()}, {"move_rms_g", move_rms_g}};
}

Result<NormResidualReport> AccelNormResiduals(const std::vector<Sample>& samples, int accel_index,
                                              const Vec2& bias, const Mat2& sensitivity_per_g,
                                              const std::vector<Hold>& holds) {
  if (accel_index < 0 || accel_index >= kMaxAccelerometers) {
    return InvalidArgument(fmt::format("accel_index {} out of range", accel_index));
  }
  // A sensitivity whose determinant is ~0 relative to its scale cannot be inverted.
  const double scale = sensitivity_per_g.cwiseAbs().maxCoeff();
  if (!(scale > 0.0) || std::abs(sensitivity_per_g.determinant()) < 1e-12 * scale * scale) {
    return InvalidArgument("sensitivity_per_g is singular");
  }
  const Mat2 inv_s = sensitivity_per_g.inverse();
  const auto n = static_cast<std::int64_t>(samples.size());
  for (std::size_t j = 0; j < holds.size(); ++j) {
    const Hold& h = holds[j];
    const std::int64_t previous_end = j == 0 ? -1 : holds[j - 1].end_index;
    if (h.begin_index <= previous_end || h.end_index < h.begin_index || h.end_index >= n) {
      return InvalidArgument(fmt::format(
          "hold {}: samples [{}, {}] are outside the recording ({} samples) or overlap the "
          "previous hold",
          j, h.begin_index, h.end_index, n));
    }
  }
  NormResidualReport out;
  Accumulator in_holds, in_motion, move;
  std::size_t next_hold = 0;  // first hold whose end is at or after the current sample
  for (std::int64_t i = 0; i < n; ++i) {
    const Vec2& v =
        samples[static_cast<std::size_t>(i)].accel[static_cast<std::size_t>(accel_index)];
    if (!v.allFinite()) {
      return InvalidArgument(fmt::format("sample {} (t = {:.6f} s): a{} is not finite", i,
                                         samples[static_cast<std::size_t>(i)].t_s,
                                         accel_index + 1));
    }
    const double e = (inv_s * (v - bias)).norm() - 1.0;
    while (next_hold < holds.size() && holds[next_hold].end_index < i) ++next_hold;
    const bool is_static = next_hold < holds.size() && holds[next_hold].begin_index <= i;
    if (is_static) {
      in_holds.Add(e);
      // A move is the stretch between two holds: it ends when the next hold begins.
      if (i == holds[next_hold].begin_index && next_hold > 0 && move.n > 0) {
        out.move_rms_g.push_back(move.Stats().rms_g);
      }
      move = Accumulator{};
    } else {
      in_motion.Add(e);
      if (next_hold > 0) move.Add(e);  // before the first hold is not a move between holds
    }
  }
  out.static_periods = in_holds.Stats();
  out.motion = in_motion.Stats();
  return out;
}

}  // namespace accelpos::calibration
