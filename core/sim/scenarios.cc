#include "core/sim/scenarios.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

namespace accelpos::sim {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kDegToRad;

// Rejection sampling of a realistic random geometry gives up after this many draws (the
// acceptance rate of the widest scenario, `random`, is about 30 %).
constexpr int kGeometryTries = 10000;

const std::vector<ScenarioInfo>& Infos() {
  static const std::vector<ScenarioInfo> kInfos = {
      {"thesis",
       "the seed's geometry 0.440/0.652/0.736 m, delta 10 deg; 80-100 s of holds and "
       "0.2-1 Hz swings, peak <= 70 deg/s",
       false},
      {"short_arm", "each distance 0.10-0.25 m, delta +-30 deg; swings 0.2-1.2 Hz", false},
      {"long_arm",
       "each distance 1.5-3 m (crane-like), delta +-30 deg; 150-175 s, 0.08-0.3 Hz, "
       "peak 40 deg/s, span +-90 deg",
       false},
      {"tilted", "thesis geometry with delta 120 +- 5 deg", false},
      {"slow", "thesis geometry; 100-120 s, 0.1-0.5 Hz, peak 20 deg/s", false},
      {"noisy", "thesis, every noise x3", false},
      {"static_heavy", "thesis geometry; about 70 % static, short dynamic bursts", false},
      {"random",
       "each distance log-uniform 0.12-2.5 m, delta uniform; 30-180 s of random "
       "excitation (6-12 sinusoids), peak 25-70 deg/s",
       false},
      {"gyro_static", "1 h static at 500 Hz with temp_c (gyro offset, drift, noise)", true},
      {"encoder_moves",
       "10 static-rotate-static moves of 30-180 deg at 20-60 deg/s, encoder "
       "column",
       true},
      {"cw_ccw_pairs",
       "3 pairs of equal and opposite rotations: 90 deg at 30, 180 at 45, 360 "
       "at 60 deg/s",
       true},
      {"accel_8orient",
       "accelerometers flat on a table tilted 0.1-0.5 deg, 8 orientations 45 "
       "deg apart, then upside down; 5 s holds",
       true},
      {"dual_position", "6 pairs of 5 s holds 180 deg apart (bases 0, 30, ..., 150 deg)", true},
  };
  return kInfos;
}

// Positioning motion design (scenarios.md "Positioning scenarios").
struct MotionRecipe {
  double duration_lo_s = 80.0, duration_hi_s = 100.0;
  double f_lo_hz = 0.2, f_hi_hz = 1.0;
  int sinusoids_lo = 1, sinusoids_hi = 3;
  double peak_limit_lo_rad_s = 70.0 * kDeg, peak_limit_hi_rad_s = 70.0 * kDeg;
  double peak_fraction_lo = 0.6;   // each oscillation's peak: U(lo, 1) x the limit
  double span_rad = 120.0 * kDeg;  // |psi| never exceeds it
  double burst_lo_s = 6.0, burst_hi_s = 15.0;
  double hold_lo_s = 2.0, hold_hi_s = 4.0;
  double move_probability = 0.85;  // a min-jerk move to a new base after a burst
  double static_fraction = 0.0;    // > 0: hold lengths target this fraction of static time
};

struct GeometryRecipe {
  bool fixed_thesis = true;
  double d_lo_m = 0.0, d_hi_m = 0.0;  // each distance uniform (or log-uniform)
  bool log_uniform = false;
  double delta_center_rad = 10.0 * kDeg, delta_halfwidth_rad = 0.0;
};

Status DrawGeometry(const GeometryRecipe& g, const ScenarioOptions& opt, SimRng& rng,
                    std::vector<AccelPlacement>* out) {
  double d12 = 0.440, d1 = 0.652, d2 = 0.736, eps = 0.0, side = 1.0;
  if (!g.fixed_thesis) {
    int tries = 0;
    do {
      if (++tries > kGeometryTries) {
        return Internal("could not draw a realistic geometry for scenario '" + opt.name + "'");
      }
      auto draw = [&] {
        return g.log_uniform ? rng.LogUniform(g.d_lo_m, g.d_hi_m) : rng.Uniform(g.d_lo_m, g.d_hi_m);
      };
      d12 = draw();
      d1 = draw();
      d2 = draw();
    } while (!GeometryIsRealistic(d12, d1, d2));
    eps = rng.Uniform(-10.0, 10.0) * kDeg;
    side = rng.Sign();
  }
  const double delta = g.delta_center_rad + rng.Uniform(-1.0, 1.0) * g.delta_halfwidth_rad;
  ACCELPOS_ASSIGN_OR_RETURN(*out, TrianglePlacements(d12, d1, d2, eps, side, delta, opt.mirror_a2));
  if (opt.accel_count == 1) out->resize(1);
  // Accelerometers a3.. lie between the first two's distances from the joint, within ±40°
  // of a1's direction, at least 5 cm from every other sensor.
  const double r_lo = std::max(0.1, std::min(d1, d2)), r_hi = std::max(d1, d2);
  const double base =
      std::atan2((*out)[0].p_from_joint_in_a1.x(), (*out)[0].p_from_joint_in_a1.y());
  for (int k = 2; k < opt.accel_count; ++k) {
    AccelPlacement p;
    int tries = 0;
    bool ok = false;
    while (!ok) {
      if (++tries > kGeometryTries) return Internal("could not place " + AccelName(k));
      const double r = rng.Uniform(r_lo, r_hi), a = base + rng.Uniform(-40.0, 40.0) * kDeg;
      p.p_from_joint_in_a1 = Vec2(r * std::sin(a), r * std::cos(a));
      ok = true;
      for (const auto& q : *out) {
        ok = ok && (q.p_from_joint_in_a1 - p.p_from_joint_in_a1).norm() >= 0.05;
      }
    }
    p.delta_rad = rng.Uniform(-30.0, 30.0) * kDeg;
    out->push_back(p);
  }
  return Status::Ok();
}

// Holds and tapered oscillations, with minimum-jerk moves between them to new base angles
// so the holds spread over a wide range of angles (positioning-math.md §10, §11).
void DesignPositioningMotion(const MotionRecipe& m, double duration_s, SimRng& rng,
                             ScenarioSpec* spec) {
  const double peak_limit = rng.Uniform(m.peak_limit_lo_rad_s, m.peak_limit_hi_rad_s);
  spec->peak_rate_limit_rad_s = peak_limit;
  MotionProfile& motion = spec->motion;
  motion = MotionProfile(rng.Uniform(-10.0, 10.0) * kDeg);
  const double initial = rng.Uniform(2.5, 4.0), final_hold = rng.Uniform(2.5, 4.0);
  motion.AddHold(initial);
  const double end_dynamic = duration_s - final_hold;
  const double min_burst = std::min(2.0, m.burst_lo_s);
  while (true) {
    double remaining = end_dynamic - motion.duration_s();
    double burst = std::min(rng.Uniform(m.burst_lo_s, m.burst_hi_s), remaining);
    if (burst < min_burst) break;
    const int count = rng.UniformInt(m.sinusoids_lo, m.sinusoids_hi);
    std::vector<Sinusoid> sins = DrawSinusoids(rng, count, m.f_lo_hz, m.f_hi_hz);
    double f_min = m.f_hi_hz;
    for (const auto& s : sins) f_min = std::min(f_min, s.angular_frequency_rad_s / (2.0 * kPi));
    // Ramps of half the slowest period, but never more than a quarter of the burst.
    const double taper = std::min(std::max(0.5 / f_min, 0.5), 0.25 * burst);
    const double peak = rng.Uniform(m.peak_fraction_lo, 1.0) * peak_limit;
    const double excursion = m.span_rad - std::abs(motion.psi_end_rad());
    motion.AddOscillation(sins, burst, taper, peak, excursion);
    double dynamic = burst;
    remaining = end_dynamic - motion.duration_s();
    if (rng.Uniform01() < m.move_probability) {
      // Alternate sides of the vertical so the holds spread over more than 90°.
      const double side = motion.psi_end_rad() > 0.0 ? -1.0 : 1.0;
      const double delta = side * rng.Uniform(0.15, 0.5) * m.span_rad - motion.psi_end_rad();
      const double move_peak = rng.Uniform(0.4, 0.9) * peak_limit;
      const double move_t = 1.875 * std::abs(delta) / move_peak;
      if (move_t + 1.0 < remaining) {
        motion.AddMinJerkMove(delta, move_t);
        dynamic += move_t;
      }
    }
    remaining = end_dynamic - motion.duration_s();
    double hold = m.static_fraction > 0.0 ? dynamic * m.static_fraction /
                                                (1.0 - m.static_fraction) * rng.Uniform(0.8, 1.2)
                                          : rng.Uniform(m.hold_lo_s, m.hold_hi_s);
    hold = std::min(hold, remaining);
    if (hold <= 0.0) break;
    motion.AddHold(hold);
  }
  motion.AddHold(duration_s - motion.duration_s());
}

void DefaultSensors(const ScenarioOptions& opt, int count, SimRng& rng, ScenarioSpec* spec) {
  spec->accel.clear();
  for (int k = 0; k < count; ++k) spec->accel.push_back(DrawAccelSensor(rng));
  spec->gyro = DrawGyroSensor(rng);
  spec->temperature = DrawTemperature(rng);
  spec->gyro.arma = opt.gyro_arma;
}

void DesignEncoderMoves(SimRng& rng, ScenarioSpec* spec) {
  MotionProfile& m = spec->motion;
  m = MotionProfile(0.0);
  m.AddHold(rng.Uniform(2.5, 4.0));
  nlohmann::json moves = nlohmann::json::array();
  spec->peak_rate_limit_rad_s = 60.0 * kDeg;
  for (int i = 0; i < 10; ++i) {
    double delta = rng.Sign() * rng.Uniform(30.0, 180.0) * kDeg;
    if (std::abs(m.psi_end_rad() + delta) > 200.0 * kDeg) delta = -delta;
    const double peak = rng.Uniform(20.0, 60.0) * kDeg;
    const double t0 = m.duration_s();
    m.AddMinJerkMoveAtPeakRate(delta, peak);
    moves.push_back(
        {{"t0_s", t0}, {"t1_s", m.duration_s()}, {"angle_rad", delta}, {"peak_rate_rad_s", peak}});
    m.AddHold(rng.Uniform(3.0, 5.0));
  }
  spec->details["moves"] = moves;
}

void DesignCwCcwPairs(SimRng& rng, ScenarioSpec* spec) {
  MotionProfile& m = spec->motion;
  m = MotionProfile(0.0);
  m.AddHold(rng.Uniform(2.5, 4.0));
  spec->peak_rate_limit_rad_s = 60.0 * kDeg;
  const double angles_deg[3] = {90.0, 180.0, 360.0}, peaks_deg[3] = {30.0, 45.0, 60.0};
  nlohmann::json pairs = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) {
    const double first = rng.Sign() * angles_deg[i] * kDeg, peak = peaks_deg[i] * kDeg;
    nlohmann::json pair = nlohmann::json::array();
    for (double delta : {first, -first}) {
      const double t0 = m.duration_s();
      m.AddMinJerkMoveAtPeakRate(delta, peak);
      pair.push_back({{"t0_s", t0},
                      {"t1_s", m.duration_s()},
                      {"angle_rad", delta},
                      {"peak_rate_rad_s", peak}});
      m.AddHold(rng.Uniform(3.0, 5.0));
    }
    pairs.push_back(pair);
  }
  spec->details["pairs"] = pairs;
}

void DesignDualPosition(SimRng& rng, ScenarioSpec* spec) {
  MotionProfile& m = spec->motion;
  m = MotionProfile(0.0);
  m.AddHold(rng.Uniform(2.5, 4.0));
  spec->peak_rate_limit_rad_s = 60.0 * kDeg;
  nlohmann::json pairs = nlohmann::json::array();
  for (int i = 0; i < 6; ++i) {
    const double base = 30.0 * i * kDeg;
    if (std::abs(base - m.psi_end_rad()) > 1e-12) {
      m.AddMinJerkMoveAtPeakRate(base - m.psi_end_rad(), rng.Uniform(40.0, 60.0) * kDeg);
    }
    const double h1 = m.duration_s();
    m.AddHold(5.0);
    m.AddMinJerkMoveAtPeakRate(kPi, rng.Uniform(40.0, 60.0) * kDeg);
    const double h2 = m.duration_s();
    m.AddHold(5.0);
    pairs.push_back({{"psi1_rad", base},
                     {"psi2_rad", base + kPi},
                     {"hold1", {h1, h1 + 5.0}},
                     {"hold2", {h2, h2 + 5.0}}});
  }
  m.AddHold(rng.Uniform(0.0, 1.0) + 1e-3);
  spec->details["pairs"] = pairs;
}

void DesignAccel8Orient(SimRng& rng, ScenarioSpec* spec) {
  spec->kinematics = Kinematics::kTable;
  spec->table.tilt_rad = rng.Uniform(0.1, 0.5) * kDeg;
  spec->table.tilt_direction_rad = rng.Uniform(-kPi, kPi);
  constexpr double kHandlingS = 2.0, kFlipS = 4.0, kHoldS = 5.0;
  MotionProfile& phi = spec->motion;
  MotionProfile& flip = spec->flip;
  phi = MotionProfile(rng.Uniform(-0.5, 0.5) * kDeg);
  flip = MotionProfile(0.0);
  const double initial = rng.Uniform(2.5, 4.0);
  spec->peak_rate_limit_rad_s = 1.875 * 46.0 * kDeg / kHandlingS;
  nlohmann::json holds = nlohmann::json::array();
  for (int face = 0; face < 2; ++face) {
    for (int j = 0; j < 8; ++j) {
      const double hold = (face == 0 && j == 0) ? initial + kHoldS : kHoldS;
      const double t0 = phi.duration_s();
      phi.AddHold(hold);
      flip.AddHold(hold);
      holds.push_back({{"face", face == 0 ? "up" : "down"},
                       {"phi_rad", phi.psi_end_rad()},
                       {"t0_s", t0 + hold - kHoldS},
                       {"t1_s", t0 + hold}});
      if (j < 7) {
        // phi keeps counting (face down: 360° + 45° j) so no handling turn exceeds 45°.
        const double target = 45.0 * (8 * face + j + 1) * kDeg + rng.Uniform(-0.5, 0.5) * kDeg;
        phi.AddMinJerkMove(target - phi.psi_end_rad(), kHandlingS);
        flip.AddHold(kHandlingS);
      }
    }
    if (face == 0) {
      // Turn it over about its x axis while turning on to 360° (the first orientation).
      const double target = 2.0 * kPi + rng.Uniform(-0.5, 0.5) * kDeg;
      phi.AddMinJerkMove(target - phi.psi_end_rad(), kFlipS);
      flip.AddMinJerkMove(kPi, kFlipS);
    }
  }
  const double tail = rng.Uniform(0.5, 1.0);
  phi.AddHold(tail);
  flip.AddHold(tail);
  spec->table.holds = holds;
}

}  // namespace

Status ScenarioOptions::Validate() const {
  bool known = false;
  for (const auto& s : Infos()) known = known || s.name == name;
  if (!known) return InvalidArgument("scenario: unknown name '" + name + "' (see --list)");
  if (units != RawUnits::kVolts && units != RawUnits::kSi) {
    return InvalidArgument("units: the simulator writes volts or si");
  }
  const int count = placements ? static_cast<int>(placements->size()) : accel_count;
  if (count < 1 || count > kMaxAccelerometers) {
    return InvalidArgument(
        fmt::format("accel_count: must be 1..{} (got {})", kMaxAccelerometers, count));
  }
  if (duration_s && !(*duration_s > 0.0 && *duration_s <= 86400.0)) {
    return InvalidArgument("duration_s: must be in (0, 86400]");
  }
  if (duration_s && name != "gyro_static" && *duration_s < 10.0) {
    const bool positioning = name != "encoder_moves" && name != "cw_ccw_pairs" &&
                             name != "accel_8orient" && name != "dual_position";
    if (positioning) return InvalidArgument("duration_s: positioning scenarios need >= 10 s");
  }
  if (rate_hz && !(*rate_hz >= 10.0 && *rate_hz <= 100000.0)) {
    return InvalidArgument("rate_hz: must be in [10, 100000]");
  }
  if (peak_rate_rad_s && !(*peak_rate_rad_s > 0.0 && *peak_rate_rad_s <= 10.0)) {
    return InvalidArgument("peak_rate_rad_s: must be in (0, 10] rad/s");
  }
  if (gyro_arma) {
    if (static_cast<int>(gyro_arma->ar.size()) != gyro_arma->p ||
        static_cast<int>(gyro_arma->ma.size()) != gyro_arma->q) {
      return InvalidArgument("gyro_arma: ar/ma lengths must equal p/q");
    }
    if (!(gyro_arma->sigma2 >= 0.0)) return InvalidArgument("gyro_arma.sigma2: must be >= 0");
  }
  if (slip) {
    if (slip->accel_index < 0 || slip->accel_index >= count) {
      return InvalidArgument(
          fmt::format("slip.accel_index: must be 0..{} (got {})", count - 1, slip->accel_index));
    }
    if (!std::isfinite(slip->at_s) || slip->at_s <= 0.0) {
      return InvalidArgument("slip.at_s: must be a positive recording time (s)");
    }
    if (!slip->p_from_joint_in_a1.allFinite()) {
      return InvalidArgument("slip.p_from_joint_in_a1: position not finite");
    }
  }
  if (placements) {
    for (std::size_t k = 0; k < placements->size(); ++k) {
      if (!(*placements)[k].p_from_joint_in_a1.allFinite()) {
        return InvalidArgument(fmt::format("placements[{}]: position not finite", k));
      }
    }
  }
  return Status::Ok();
}

const std::vector<ScenarioInfo>& ListScenarios() { return Infos(); }

bool GeometryIsRealistic(double d12, double d1, double d2) {
  constexpr double kMaxSideFraction = 0.85;  // scenarios.md
  constexpr double kMinJointDistanceM = 0.1;
  return d1 >= kMinJointDistanceM && d2 >= kMinJointDistanceM &&
         d12 <= kMaxSideFraction * (d1 + d2) && d1 <= kMaxSideFraction * (d12 + d2) &&
         d2 <= kMaxSideFraction * (d12 + d1);
}

Result<std::vector<AccelPlacement>> TrianglePlacements(double d12, double d1, double d2,
                                                       double epsilon_rad, double side,
                                                       double delta_rad, bool mirrored) {
  if (!(d12 > 0.0 && d1 > 0.0 && d2 > 0.0) || d12 > d1 + d2 || d1 > d12 + d2 || d2 > d12 + d1) {
    return InvalidArgument(
        fmt::format("distances {}, {}, {} m violate the triangle inequality", d12, d1, d2));
  }
  // Law of cosines for the angle at the joint between O->A1 and O->A2.
  const double cos_gamma = std::clamp((d1 * d1 + d2 * d2 - d12 * d12) / (2.0 * d1 * d2), -1.0, 1.0);
  const double gamma = side * std::acos(cos_gamma);
  std::vector<AccelPlacement> out(2);
  out[0].p_from_joint_in_a1 = d1 * Vec2(std::sin(epsilon_rad), std::cos(epsilon_rad));
  out[1].p_from_joint_in_a1 =
      d2 * Vec2(std::sin(epsilon_rad + gamma), std::cos(epsilon_rad + gamma));
  out[1].delta_rad = delta_rad;
  out[1].mirrored = mirrored;
  return out;
}

Result<ScenarioSpec> BuildScenario(const ScenarioOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  ScenarioSpec spec;
  spec.options = options;
  const std::string& name = options.name;
  SimRng geometry_rng = SimRng::ForStream(options.seed, RngStream::kGeometry);
  SimRng sensor_rng = SimRng::ForStream(options.seed, RngStream::kSensors);
  SimRng motion_rng = SimRng::ForStream(options.seed, RngStream::kMotion);

  spec.imperfections =
      options.imperfections.value_or(options.ideal ? Imperfections::Ideal() : Imperfections());
  if (name == "noisy" && !options.imperfections) spec.imperfections.noise_scale = 3.0;

  GeometryRecipe geo;
  if (name == "short_arm") {
    geo = {false, 0.10, 0.25, false, 0.0, 30.0 * kDeg};
  } else if (name == "long_arm") {
    geo = {false, 1.5, 3.0, false, 0.0, 30.0 * kDeg};
  } else if (name == "tilted") {
    geo = {true, 0, 0, false, 120.0 * kDeg, 5.0 * kDeg};
  } else if (name == "random") {
    geo = {false, 0.12, 2.5, true, 0.0, kPi};
  }
  if (options.placements) {
    spec.placements = *options.placements;
    spec.placements[0].delta_rad = 0.0;
    spec.placements[0].mirrored = false;
  } else {
    ACCELPOS_RETURN_IF_ERROR(DrawGeometry(geo, options, geometry_rng, &spec.placements));
  }
  const int count = static_cast<int>(spec.placements.size());
  DefaultSensors(options, count, sensor_rng, &spec);

  ScenarioKind kind = ScenarioKind::kPositioning;
  if (name == "gyro_static") kind = ScenarioKind::kGyroStatic;
  if (name == "encoder_moves") kind = ScenarioKind::kEncoderMoves;
  if (name == "cw_ccw_pairs") kind = ScenarioKind::kCwCcwPairs;
  if (name == "accel_8orient") kind = ScenarioKind::kAccel8Orient;
  if (name == "dual_position") kind = ScenarioKind::kDualPosition;
  spec.kind = kind;
  spec.rate_hz = options.rate_hz.value_or(kind == ScenarioKind::kGyroStatic ? 500.0 : 1000.0);

  switch (kind) {
    case ScenarioKind::kPositioning: {
      MotionRecipe m;
      if (name == "short_arm") m.f_hi_hz = 1.2;
      if (name == "long_arm") {
        m.duration_lo_s = 150.0;
        m.duration_hi_s = 175.0;
        m.f_lo_hz = 0.08;
        m.f_hi_hz = 0.3;
        m.peak_limit_lo_rad_s = m.peak_limit_hi_rad_s = 40.0 * kDeg;
        m.peak_fraction_lo = 0.8;
        m.span_rad = 90.0 * kDeg;
        m.burst_lo_s = 25.0;
        m.burst_hi_s = 50.0;
        m.hold_lo_s = 3.0;
        m.hold_hi_s = 6.0;
      }
      if (name == "slow") {
        m.duration_lo_s = 100.0;
        m.duration_hi_s = 120.0;
        m.f_lo_hz = 0.1;
        m.f_hi_hz = 0.5;
        m.peak_limit_lo_rad_s = m.peak_limit_hi_rad_s = 20.0 * kDeg;
        m.burst_lo_s = 10.0;
        m.burst_hi_s = 25.0;
      }
      if (name == "static_heavy") {
        m.burst_lo_s = 2.0;
        m.burst_hi_s = 5.0;
        m.f_lo_hz = 0.3;
        m.static_fraction = 0.7;
      }
      if (name == "random") {
        m.duration_lo_s = 30.0;
        m.duration_hi_s = 180.0;
        m.f_lo_hz = 0.1;
        m.f_hi_hz = 1.5;
        m.sinusoids_lo = 6;
        m.sinusoids_hi = 12;
        m.peak_limit_lo_rad_s = 25.0 * kDeg;
        m.peak_limit_hi_rad_s = 70.0 * kDeg;
        m.burst_lo_s = 8.0;
        m.burst_hi_s = 25.0;
      }
      if (options.peak_rate_rad_s) {
        m.peak_limit_lo_rad_s = m.peak_limit_hi_rad_s = *options.peak_rate_rad_s;
      }
      const double drawn = motion_rng.Uniform(m.duration_lo_s, m.duration_hi_s);
      spec.duration_s = options.duration_s.value_or(drawn);
      DesignPositioningMotion(m, spec.duration_s, motion_rng, &spec);
      break;
    }
    case ScenarioKind::kGyroStatic:
      spec.motion = MotionProfile(0.0);
      spec.duration_s = options.duration_s.value_or(3600.0);
      spec.motion.AddHold(spec.duration_s);
      break;
    case ScenarioKind::kEncoderMoves:
      DesignEncoderMoves(motion_rng, &spec);
      break;
    case ScenarioKind::kCwCcwPairs:
      DesignCwCcwPairs(motion_rng, &spec);
      break;
    case ScenarioKind::kDualPosition:
      DesignDualPosition(motion_rng, &spec);
      break;
    case ScenarioKind::kAccel8Orient:
      DesignAccel8Orient(motion_rng, &spec);
      break;
  }
  if (kind != ScenarioKind::kPositioning && kind != ScenarioKind::kGyroStatic) {
    // The content defines the length; an explicit duration truncates it or extends the
    // final hold.
    spec.duration_s = options.duration_s.value_or(spec.motion.duration_s());
  }
  spec.encoder_column = options.encoder_column.value_or(spec.kinematics == Kinematics::kLink);
  if (spec.kinematics == Kinematics::kTable) spec.encoder_column = false;
  spec.temp_column = options.temp_column.value_or(kind == ScenarioKind::kGyroStatic);
  return spec;
}

}  // namespace accelpos::sim
