#include "core/calibration/dual_position.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

namespace accelpos::calibration {

Status DualPositionOptions::Validate() const {
  if (!bias.allFinite()) return InvalidArgument("bias: not finite");
  if (nominal_sensitivity(0, 0) == 0.0 || nominal_sensitivity(1, 1) == 0.0) {
    return InvalidArgument("nominal_sensitivity: diagonal must be non-zero (its sign is used)");
  }
  if (!(min_abs_sin > 0.0 && min_abs_sin < 1.0)) return InvalidArgument("min_abs_sin: in (0, 1)");
  if (!(outlier_mad_factor > 0.0)) return InvalidArgument("outlier_mad_factor: must be > 0");
  if (!(mad_floor_relative >= 0.0)) return InvalidArgument("mad_floor_relative: must be >= 0");
  return Status::Ok();
}

Result<DualPositionPair> DualPositionFromPair(const Vec2& v1, const Vec2& v2, double d_theta_rad,
                                              const DualPositionOptions& options) {
  DualPositionPair p;
  p.d_theta_rad = d_theta_rad;
  const double c = std::cos(d_theta_rad), s = std::sin(d_theta_rad);
  if (std::abs(s) < options.min_abs_sin) {
    p.reason = fmt::format("|sin Dtheta| = {:.3f} < {:.2f}", std::abs(s), options.min_abs_sin);
    return p;
  }
  Mat2 d;
  d.col(0) = v1 - options.bias;
  d.col(1) = v2 - options.bias;
  // positioning-math.md §7: symmetry of S = D G⁻¹ fixes theta (up to π).
  const double num = d(0, 1) - d(0, 0) * c - d(1, 0) * s;
  const double den = d(1, 0) * c - d(1, 1) - d(0, 0) * s;
  const double theta0 = std::atan2(num, den);
  bool found = false;
  for (double theta : {theta0, theta0 + std::numbers::pi}) {
    Mat2 g;
    g << std::cos(theta), std::cos(theta + d_theta_rad), std::sin(theta),
        std::sin(theta + d_theta_rad);
    const Mat2 sm = d * g.inverse();
    const bool signs = (sm(0, 0) > 0) == (options.nominal_sensitivity(0, 0) > 0) &&
                       (sm(1, 1) > 0) == (options.nominal_sensitivity(1, 1) > 0);
    if (!signs) continue;
    p.theta_rad = std::remainder(theta, 2.0 * std::numbers::pi);
    p.asymmetry = std::abs(sm(0, 1) - sm(1, 0));
    p.sensitivity = 0.5 * (sm + sm.transpose());
    found = true;
    break;
  }
  if (!found) {
    p.reason = "neither root matches the nominal sensitivity signs (bias or angle wrong?)";
    return p;
  }
  p.usable = true;
  return p;
}

Result<DualPositionEstimator> DualPositionEstimator::Create(const DualPositionOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  DualPositionEstimator e;
  e.options_ = options;
  return e;
}

Status DualPositionEstimator::AddHold(const Vec2& mean_raw, double link_angle_rad) {
  if (!mean_raw.allFinite() || !std::isfinite(link_angle_rad)) {
    return InvalidArgument(
        fmt::format("hold {}: reading or link angle not finite", readings_.size()));
  }
  const int j = static_cast<int>(readings_.size());
  for (int i = 0; i < j; ++i) {
    const double d_theta = -(link_angle_rad - angles_[static_cast<std::size_t>(i)]);  // §7
    ACCELPOS_ASSIGN_OR_RETURN(
        DualPositionPair p,
        DualPositionFromPair(readings_[static_cast<std::size_t>(i)], mean_raw, d_theta, options_));
    p.first = i;
    p.second = j;
    pairs_.push_back(p);
  }
  readings_.push_back(mean_raw);
  angles_.push_back(link_angle_rad);
  return Status::Ok();
}

namespace {
double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
double Element(const Mat2& s, int e) { return e == 0 ? s(0, 0) : e == 1 ? s(1, 1) : s(0, 1); }
}  // namespace

Result<DualPositionEstimate> DualPositionEstimator::Estimate() {
  DualPositionEstimate est;
  std::vector<DualPositionPair*> usable;
  for (auto& p : pairs_) {
    p.outlier = false;
    if (p.usable) {
      usable.push_back(&p);
    } else {
      ++est.pairs_skipped;
    }
  }
  if (usable.empty()) {
    return FailedPrecondition(fmt::format(
        "dual-position: no usable pair among {} holds ({} pairs skipped: rotation too small or "
        "|sin Dtheta| < {:.2f})",
        readings_.size(), pairs_.size(), options_.min_abs_sin));
  }
  std::array<double, 3> med{}, mad{};
  for (int e = 0; e < 3; ++e) {
    std::vector<double> v;
    for (auto* p : usable) v.push_back(Element(p->sensitivity, e));
    med[e] = Median(v);
    for (auto& x : v) x = std::abs(x - med[e]);
    mad[e] = 1.4826 * Median(v);
  }
  const double floor = options_.mad_floor_relative * 0.5 * (std::abs(med[0]) + std::abs(med[1]));
  std::vector<DualPositionPair*> kept;
  for (auto* p : usable) {
    for (int e = 0; e < 3; ++e) {
      if (std::abs(Element(p->sensitivity, e) - med[e]) >
          options_.outlier_mad_factor * std::max(mad[e], floor)) {
        p->outlier = true;
      }
    }
    if (p->outlier) {
      p->reason = "outlier (median ± k·1.4826·MAD)";
      ++est.pairs_outliers;
    } else {
      kept.push_back(p);
    }
  }
  const double n = static_cast<double>(kept.size());
  est.pairs_accepted = static_cast<int>(kept.size());
  for (auto* p : kept) est.sensitivity += p->sensitivity / n;
  for (int e = 0; e < 3; ++e) {
    double ss = 0.0;
    for (auto* p : kept) {
      const double d = Element(p->sensitivity, e) - Element(est.sensitivity, e);
      ss += d * d;
    }
    const double sd = n > 1 ? std::sqrt(ss / (n - 1)) : 0.0;
    const double ref =
        e == 2 ? std::abs(est.sensitivity(0, 0)) : std::abs(Element(est.sensitivity, e));
    est.spread_percent(e) = 100.0 * sd / ref;
    est.sigma(e) = n > 1 ? sd / std::sqrt(n) : 0.0;
  }
  return est;
}

nlohmann::json DualPositionEstimator::PairsJson() const {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& p : pairs_) {
    nlohmann::json j = {{"holds", {p.first, p.second}},
                        {"d_theta_rad", p.d_theta_rad},
                        {"usable", p.usable},
                        {"outlier", p.outlier}};
    if (p.usable) {
      j["theta_rad"] = p.theta_rad;
      j["sxx"] = p.sensitivity(0, 0);
      j["syy"] = p.sensitivity(1, 1);
      j["sxy"] = p.sensitivity(0, 1);
    }
    if (!p.reason.empty()) j["reason"] = p.reason;
    out.push_back(std::move(j));
  }
  return out;
}

}  // namespace accelpos::calibration
