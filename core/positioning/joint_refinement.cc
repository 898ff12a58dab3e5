#include "core/positioning/joint_refinement.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include <fmt/format.h>
#include <Eigen/Dense>

#include "core/common/eigen_types.h"
#include "core/io/recording_csv.h"
#include "core/positioning/batch_channels.h"
#include "core/signal/savitzky_golay.h"

namespace accelpos::positioning {

Status JointRefinementOptions::Validate() const {
  if (!(sg_window_s > 0.0)) return InvalidArgument("joint refinement: sg_window_s must be > 0");
  if (sg_order < 2) return InvalidArgument("joint refinement: sg_order must be >= 2");
  if (!(min_excitation_rad2_s2 >= 0.0)) {
    return InvalidArgument("joint refinement: min_excitation_rad2_s2 must be >= 0");
  }
  if (stride < 1) return InvalidArgument("joint refinement: stride must be >= 1");
  if (weight_passes < 1) return InvalidArgument("joint refinement: weight_passes must be >= 1");
  if (max_iterations < 1) return InvalidArgument("joint refinement: max_iterations must be >= 1");
  if (!(tolerance > 0.0)) return InvalidArgument("joint refinement: tolerance must be > 0");
  if (!(huber_k > 0.0)) return InvalidArgument("joint refinement: huber_k must be > 0");
  return Status::Ok();
}

namespace {

using calibration::Hold;
using calibration::RefinementLayout;
using calibration::RefinementProblem;

// Scale of the position unknowns in the LM (m): a millimetre is a small step for any geometry.
constexpr double kPositionScaleM = 1e-3;
// Holds whose angle one dynamic row can depend on: the smoothed gravity direction mixes the
// samples of one window (0.3 s), whose psi is anchored to the hold before each; the anchor
// changes only where a hold begins, and holds last longer than a window (static_detector.h),
// so 2 in practice; 4 leaves room, and more is refused rather than dropped.
constexpr int kMaxPsiPerRow = 4;
// Columns one dynamic row touches: O (2), S (3), delta, o, o', s, psi (≤ 4), p (2).
constexpr int kMaxRowColumns = 11 + kMaxPsiPerRow;
using RowJacobian = Eigen::Matrix<double, 2, kMaxRowColumns>;

Mat2 SymS(double xx, double xy, double yy) {
  Mat2 s;
  s << xx, xy, xy, yy;
  return s;
}

double RobustSigma(std::vector<double> v) {
  if (v.empty()) return 0.0;
  for (double& x : v) x = std::abs(x);
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return 1.4826 * v[v.size() / 2];
}

// Per-sample data that do not depend on the parameters.
struct DynamicData {
  Eigen::VectorXd t, gs, g2s, alpha_raw;   // SG(w), SG(w²), D(SG(w))
  std::array<Eigen::VectorXd, 2> vx, vy;   // SG(V_k), raw
  std::vector<int> anchor_hold;            // per sample: the hold its psi is anchored to
  std::vector<Eigen::Index> anchor_index;  // the anchor sample (-1: inside the hold)
  // From the anchor sample a to each sample (all 0 inside a hold), for psi (header):
  Eigen::VectorXd gyro_since_anchor;       // ∫_a^t w dt (trapezoid), raw·s
  Eigen::VectorXd since_anchor_s;          // T = t − t_a
  Eigen::VectorXd since_anchor_moment_s2;  // D = ½ ((t − t_ref)² − (t_a − t_ref)²)
  std::vector<Eigen::Index> rows;          // selected samples (every stride-th)
  double var_w = 0.0;                      // raw gyro noise variance (holds)
  double var_alpha = 0.0;                  // raw alpha noise variance (holds)
};

// d SG(sin psi, cos psi)(t_i) / d theta for one dynamic row: through the smoother, since psi
// varies inside its window (the derivative of the raw direction at t_i alone is off by up to
// a quarter on the psi columns, measured by joint_refinement_test's central differences).
struct RowDirectionDerivative {
  Vec2 d_offset = Vec2::Zero(), d_drift = Vec2::Zero(), d_scale = Vec2::Zero();
  std::array<int, kMaxPsiPerRow> hold{};  // psi_j columns (hold index), `holds` of them
  std::array<Vec2, kMaxPsiPerRow> d_psi{};
  int holds = 0;
};

struct Evaluation {
  double cost = 0.0;                            // EIV-corrected
  Eigen::MatrixXd h;                            // J'J (corrected), raw parameters
  Eigen::VectorXd g;                            // J'r (corrected)
  std::array<std::vector<double>, 4> residual;  // unweighted dynamic residuals (a1x, a1y, a2x, a2y)
};

// Everything the cost needs that the parameters do not change, and the evaluation's scratch.
struct Prepared {
  const Calibration* stored = nullptr;
  calibration::SessionRefinementInput in;
  calibration::SessionRefinementOptions ropt;
  RefinementProblem problem;
  int nh = 0, np_cal = 0, np = 0;
  int ip = 0;  // p_1 at ip, p_2 at ip + 2
  double t_ref = 0.0, grav = 0.0, w_centre = 0.0;
  Eigen::Index n = 0;
  int window = 0;
  signal::SavitzkyGolayOptions sg;
  DynamicData dd;
  Eigen::VectorXd x0, scale;                                  // starting point, LM scales
  std::array<Vec2, 2> inv_sigma{Vec2::Ones(), Vec2::Ones()};  // per accel, per axis
  std::array<std::vector<double>, 2> row_weight;              // Huber, per accel and row
  double eiv = 0.0;                                           // var_a, or 0 without EIV
  Eigen::VectorXd psi, ux, uy;                                // per sample, last evaluation
  // The smoother as the linear map it is (SciPy mode='interp'): column pos holds the 'dot'
  // coefficients giving the output at window position pos (m in the interior, 0..m−1 and
  // m+1..W−1 for the first and last half window).
  Eigen::MatrixXd sg_dot;
  std::vector<RowDirectionDerivative> row_direction;  // per dynamic row, last evaluation
};

Result<Eigen::VectorXd> Smooth(const signal::SavitzkyGolayOptions& sg, const Eigen::VectorXd& v) {
  ACCELPOS_ASSIGN_OR_RETURN(auto r, signal::SavitzkyGolayFilter(v, sg, 0));
  return std::move(r.output);
}

// Everything before the iterations: the problem, the starting point, the parameter-free
// per-sample data and the row selection.
Result<Prepared> Prepare(const Recording& recording, const Calibration& stored,
                         const calibration::RecordingRefinementResult& holds_in,
                         const PositioningResult& start, const JointRefinementOptions& options) {
  ACCELPOS_RETURN_IF_ERROR(options.Validate());
  Prepared pr;
  pr.stored = &stored;

  ChannelSet need;
  need.gyro = true;
  need.accel[0] = need.accel[1] = true;
  ACCELPOS_RETURN_IF_ERROR(RequireChannels(recording.header.channels, need, "joint refinement"));
  ACCELPOS_ASSIGN_OR_RETURN(const TimeBaseInfo time_base, AnalyzeTimeBase(recording));
  if (!time_base.gaps.empty()) {
    return FailedPrecondition("joint refinement: the recording has gaps (one stretch needed)");
  }
  calibration::SessionRefinementInput& in = pr.in;
  in.holds = holds_in.holds;
  in.steps = holds_in.steps;
  pr.ropt = holds_in.options_used;
  const calibration::SessionRefinementOptions& ropt = pr.ropt;
  if (in.holds.size() < 2 || in.steps.size() + 1 != in.holds.size()) {
    return FailedPrecondition("joint refinement: needs >= 2 holds with the gyro steps between");
  }
  ACCELPOS_ASSIGN_OR_RETURN(pr.problem, calibration::MakeRefinementProblem(in, stored, ropt));
  const RefinementProblem& problem = pr.problem;
  const RefinementLayout& lay = problem.layout;
  if (!lay.gyro || lay.accels.size() < 2 || lay.accels[1] != 1) {
    return FailedPrecondition("joint refinement: needs the gyro and a1, a2 in every hold");
  }
  const int nh = pr.nh = lay.holds;
  const int np_cal = pr.np_cal = lay.size;
  const int np = pr.np = np_cal + 4;  // + p_1, p_2
  pr.t_ref = problem.t_ref_s;
  pr.grav = stored.gravity_mps2;

  // Starting point: the holds' solution when accepted, else the stored calibration; the
  // holds' refined angles either way; the geometry from `start`.
  Eigen::VectorXd& x = pr.x0;
  Eigen::VectorXd& scale = pr.scale;
  x.resize(np);
  scale.resize(np);
  x.head(np_cal) = problem.x_prior;
  scale.head(np_cal) = problem.scale;
  const auto& hr = holds_in.refinement;
  if (hr.summary.accepted && static_cast<int>(hr.parameters.size()) == lay.psi0) {
    for (int p = 0; p < lay.psi0; ++p) x(p) = hr.parameters[static_cast<std::size_t>(p)].refined;
  }
  if (static_cast<int>(hr.psi_rad.size()) == nh) {
    for (int j = 0; j < nh; ++j) x(lay.psi0 + j) = hr.psi_rad[static_cast<std::size_t>(j)];
  }
  const int ip = pr.ip = np_cal;
  x.segment<2>(ip) = start.r_in_a1 - 0.5 * start.l_in_a1;
  x.segment<2>(ip + 2) = start.r_in_a1 + 0.5 * start.l_in_a1;
  scale.segment<4>(ip).setConstant(kPositionScaleM);

  // --- Parameter-free preparation -------------------------------------------------------
  const auto& samples = recording.samples;
  const Eigen::Index n = pr.n = static_cast<Eigen::Index>(samples.size());
  const double dt = time_base.median_dt_s;
  int& window = pr.window;
  window = static_cast<int>(std::lround(options.sg_window_s / dt)) | 1;
  if (window <= options.sg_order + 1) window = options.sg_order + 2 + (options.sg_order % 2 == 0);
  if (n < 3 * window) return FailedPrecondition("joint refinement: recording too short");
  pr.sg.window_length = window;
  pr.sg.polynomial_order = options.sg_order;
  pr.sg.delta_s = dt;
  auto smooth = [&](const Eigen::VectorXd& v) { return Smooth(pr.sg, v); };
  DynamicData& dd = pr.dd;
  dd.t.resize(n);
  Eigen::VectorXd w(n), w2(n);
  std::array<Eigen::VectorXd, 2> vx_raw, vy_raw;
  for (int k = 0; k < 2; ++k) {
    vx_raw[k].resize(n);
    vy_raw[k].resize(n);
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    const Sample& s = samples[static_cast<std::size_t>(i)];
    dd.t[i] = s.t_s;
    w[i] = s.gyro;
    w2[i] = s.gyro * s.gyro;
    for (int k = 0; k < 2; ++k) {
      vx_raw[k][i] = s.accel[k].x();
      vy_raw[k][i] = s.accel[k].y();
    }
  }
  // Squares of raw values near 2.5 V: centre them first so SG(w²) keeps its precision.
  const double w_centre = pr.w_centre = x(lay.gyro_offset);
  for (Eigen::Index i = 0; i < n; ++i) w2[i] = (w[i] - w_centre) * (w[i] - w_centre);
  ACCELPOS_ASSIGN_OR_RETURN(dd.gs, smooth(w));
  ACCELPOS_ASSIGN_OR_RETURN(dd.g2s, smooth(w2));  // SG((w − c)²)
  for (int k = 0; k < 2; ++k) {
    ACCELPOS_ASSIGN_OR_RETURN(dd.vx[k], smooth(vx_raw[k]));
    ACCELPOS_ASSIGN_OR_RETURN(dd.vy[k], smooth(vy_raw[k]));
  }
  dd.alpha_raw.resize(n);
  for (Eigen::Index i = 1; i + 1 < n; ++i) {
    dd.alpha_raw[i] = (dd.gs[i + 1] - dd.gs[i - 1]) / (dd.t[i + 1] - dd.t[i - 1]);
  }
  dd.alpha_raw[0] = dd.alpha_raw[1];
  dd.alpha_raw[n - 1] = dd.alpha_raw[n - 2];
  Eigen::VectorXd cum(n);  // ∫_0^t w dt (trapezoid)
  cum[0] = 0.0;
  for (Eigen::Index i = 1; i < n; ++i) {
    cum[i] = cum[i - 1] + 0.5 * (w[i] + w[i - 1]) * (dd.t[i] - dd.t[i - 1]);
  }
  // Noise variances pooled over the holds (each hold's mean removed, half a window cut at
  // both ends where the smoother spreads the motion in), as batch-ls with noise_ranges.
  {
    double ss_w = 0.0, ss_a = 0.0;
    double dof_w = 0.0, dof_a = 0.0;
    for (const Hold& h : in.holds) {
      const double nn = static_cast<double>(h.samples);
      ss_w += h.var_gyro * std::max(0.0, nn - 1.0);
      dof_w += std::max(0.0, nn - 1.0);
      const Eigen::Index b = std::max<Eigen::Index>(0, h.begin_index + window / 2);
      const Eigen::Index e = std::min<Eigen::Index>(n - 1, h.end_index - window / 2);
      if (e - b + 1 < 10) continue;
      const Eigen::VectorXd a = dd.alpha_raw.segment(b, e - b + 1);
      ss_a += (a.array() - a.mean()).square().sum();
      dof_a += static_cast<double>(e - b);
    }
    dd.var_w = dof_w > 0.0 ? ss_w / dof_w : 0.0;
    dd.var_alpha = dof_a > 0.0 ? ss_a / dof_a : 0.0;
  }
  // psi anchors: inside hold j → j; after hold j's end (before the next hold) → j from its
  // end; before the first hold → hold 0 from its start.
  dd.anchor_hold.assign(static_cast<std::size_t>(n), 0);
  dd.anchor_index.assign(static_cast<std::size_t>(n), -1);
  {
    int j = -1;  // last hold whose begin <= i
    for (Eigen::Index i = 0; i < n; ++i) {
      while (j + 1 < nh && in.holds[static_cast<std::size_t>(j) + 1].begin_index <= i) ++j;
      const std::size_t si = static_cast<std::size_t>(i);
      if (j < 0) {
        dd.anchor_hold[si] = 0;
        dd.anchor_index[si] = in.holds[0].begin_index;
      } else if (i <= in.holds[static_cast<std::size_t>(j)].end_index) {
        dd.anchor_hold[si] = j;
        dd.anchor_index[si] = -1;
      } else {
        dd.anchor_hold[si] = j;
        dd.anchor_index[si] = in.holds[static_cast<std::size_t>(j)].end_index;
      }
    }
  }
  dd.gyro_since_anchor.setZero(n);
  dd.since_anchor_s.setZero(n);
  dd.since_anchor_moment_s2.setZero(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index a = dd.anchor_index[static_cast<std::size_t>(i)];
    if (a < 0) continue;
    const double ta = dd.t[a], ti = dd.t[i];
    dd.gyro_since_anchor[i] = cum[i] - cum[a];
    dd.since_anchor_s[i] = ti - ta;
    dd.since_anchor_moment_s2[i] =
        0.5 * ((ti - pr.t_ref) * (ti - pr.t_ref) - (ta - pr.t_ref) * (ta - pr.t_ref));
  }
  // Sample selection on the starting calibration, alpha smoothed twice (batch_ls.h: the
  // selection must not see alpha's own noise).
  {
    const double o = x(lay.gyro_offset), s = x(lay.gyro_scale);
    ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd alpha_sel, smooth(dd.alpha_raw));
    Eigen::Index count = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (dd.anchor_index[static_cast<std::size_t>(i)] < 0) continue;  // inside a hold
      const double c = o - w_centre;
      const double om2 = (dd.g2s[i] - 2.0 * c * (dd.gs[i] - w_centre) + c * c - dd.var_w) / (s * s);
      const double al = alpha_sel[i] / s;
      if (std::sqrt(om2 * om2 + al * al) < options.min_excitation_rad2_s2) continue;
      if (count++ % options.stride == 0) dd.rows.push_back(i);
    }
  }
  if (dd.rows.size() < 50) {
    return FailedPrecondition(
        fmt::format("joint refinement: insufficient excitation ({} rows)", dd.rows.size()));
  }

  pr.eiv = options.errors_in_variables_correction ? dd.var_alpha : 0.0;
  pr.sg_dot.resize(window, window);
  for (int pos = 0; pos < window; ++pos) {
    ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd c,
                              signal::SavitzkyGolayCoefficients(pr.sg, 0, pos));
    pr.sg_dot.col(pos) = c;
  }
  pr.row_direction.resize(dd.rows.size());
  for (auto& w : pr.row_weight) w.assign(dd.rows.size(), 1.0);
  pr.psi.resize(n);
  pr.ux.resize(n);
  pr.uy.resize(n);
  return pr;
}

// The corrected cost at `xv`, its GN normal matrix and gradient (Evaluation), with the
// residual weights in pr.inv_sigma; psi and the smoothed gravity direction left in pr.
Status Evaluate(Prepared& pr, const Eigen::VectorXd& xv, bool want_residuals, Evaluation* ev) {
  const RefinementProblem& problem = pr.problem;
  const RefinementLayout& lay = problem.layout;
  const DynamicData& dd = pr.dd;
  const Calibration& stored = *pr.stored;
  const auto& in = pr.in;
  const auto& ropt = pr.ropt;
  const int np = pr.np, np_cal = pr.np_cal, ip = pr.ip;
  const Eigen::Index n = pr.n;
  const double t_ref = pr.t_ref, grav = pr.grav, w_centre = pr.w_centre, eiv = pr.eiv;
  const auto& inv_sigma = pr.inv_sigma;
  Eigen::VectorXd &psi = pr.psi, &ux = pr.ux, &uy = pr.uy;
  auto smooth = [&](const Eigen::VectorXd& v) { return Smooth(pr.sg, v); };
  const Mat2 jm = J90();
  const double o = xv(lay.gyro_offset), od = lay.drift ? xv(lay.gyro_drift) : 0.0;
  const double s = xv(lay.gyro_scale);
  // psi(t) on every sample, then the smoothed gravity direction.
  for (Eigen::Index i = 0; i < n; ++i) {
    const double psi_j = xv(lay.psi0 + dd.anchor_hold[static_cast<std::size_t>(i)]);
    psi[i] = psi_j + (dd.gyro_since_anchor[i] - o * dd.since_anchor_s[i] -
                      od * dd.since_anchor_moment_s2[i]) /
                         s;
  }
  for (Eigen::Index i = 0; i < n; ++i) {
    ux[i] = std::sin(psi[i]);
    uy[i] = std::cos(psi[i]);
  }
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd uxs, smooth(ux));
  ACCELPOS_ASSIGN_OR_RETURN(const Eigen::VectorXd uys, smooth(uy));
  // The rows' direction derivatives, by the smoother's own coefficients over their window:
  // d psi_q / d o = −T_q / s, d o' = −D_q / s, d s = −(psi_q − psi_j) / s, d psi_j = 1 for
  // the samples q anchored to hold j (T, D zero inside a hold).
  {
    const int w = pr.window, m = w / 2;
    for (std::size_t r = 0; r < dd.rows.size(); ++r) {
      const Eigen::Index i = dd.rows[r];
      Eigen::Index first = i - m;
      int pos = m;
      if (i < m) {
        first = 0;
        pos = static_cast<int>(i);
      } else if (i > n - 1 - m) {
        first = n - w;
        pos = static_cast<int>(i - first);
      }
      RowDirectionDerivative& d = pr.row_direction[r];
      d = RowDirectionDerivative{};
      for (int k = 0; k < w; ++k) {
        const Eigen::Index q = first + k;
        const std::size_t sq = static_cast<std::size_t>(q);
        const Vec2 du = pr.sg_dot(k, pos) * Vec2(uy[q], -ux[q]);  // c_k d(sin, cos)/d psi
        const int hq = dd.anchor_hold[sq];
        int slot = 0;
        while (slot < d.holds && d.hold[static_cast<std::size_t>(slot)] != hq) ++slot;
        if (slot == d.holds) {
          if (d.holds == kMaxPsiPerRow) {
            return Internal(
                fmt::format("joint refinement: the window of sample {} spans more than {} holds", i,
                            kMaxPsiPerRow));
          }
          d.hold[static_cast<std::size_t>(slot)] = hq;
          d.d_psi[static_cast<std::size_t>(slot)] = Vec2::Zero();
          ++d.holds;
        }
        d.d_psi[static_cast<std::size_t>(slot)] += du;
        if (dd.anchor_index[sq] < 0) continue;
        d.d_offset -= du * (dd.since_anchor_s[q] / s);
        d.d_drift -= du * (dd.since_anchor_moment_s2[q] / s);
        d.d_scale -= du * ((psi[q] - xv(lay.psi0 + hq)) / s);
      }
    }
  }

  // Holds, steps (RefineSession's residuals) and priors.
  Eigen::VectorXd rh;
  Eigen::MatrixXd jh;
  calibration::RefinementResiduals(in, stored, ropt, lay, t_ref, xv.head(np_cal), &rh, &jh);
  ev->h.setZero(np, np);
  ev->g.setZero(np);
  ev->h.topLeftCorner(np_cal, np_cal) = jh.transpose() * jh;
  ev->g.head(np_cal) = jh.transpose() * rh;
  ev->cost = rh.squaredNorm();
  for (int p = 0; p < problem.prior_rows; ++p) {
    const double sp = problem.scale(p);
    const double rp = (xv(p) - problem.x_prior(p)) / sp;
    ev->cost += rp * rp;
    ev->h(p, p) += 1.0 / (sp * sp);
    ev->g(p) += rp / sp;
  }
  for (auto& v : ev->residual) v.clear();

  // Dynamic rows. Row Jacobian over the parameters this accelerometer touches: its block
  // (O 2, S 3, delta), gyro (o, o', s), the psi_j its window sees, p_k (2).
  std::array<int, kMaxRowColumns> cols{};
  RowJacobian jr, dv;
  for (int k = 0; k < 2; ++k) {
    const int b = lay.AccelBlock(k);
    const Mat2 sm = SymS(xv(b + 2), xv(b + 3), xv(b + 4));
    const double delta = k == 0 ? 0.0 : xv(b + 5);
    const bool mirrored = k == 1 && stored.accelerometers[1]->mirrored;
    Mat2 am = Rotation2(-delta);
    if (mirrored) am.row(1) *= -1.0;
    Mat2 dam = -jm * Rotation2(-delta);
    if (mirrored) dam.row(1) *= -1.0;
    const Vec2 p = xv.segment<2>(ip + 2 * k);
    const Mat2 sa = sm * am;
    const Vec2 jp = jm * p;
    const Vec2 isg = inv_sigma[static_cast<std::size_t>(k)];
    for (std::size_t row = 0; row < dd.rows.size(); ++row) {
      const Eigen::Index i = dd.rows[row];
      const RowDirectionDerivative& du = pr.row_direction[row];
      const double ot = o + od * (dd.t[i] - t_ref);
      const double c = ot - w_centre;
      const double omega = (dd.gs[i] - ot) / s;
      const double om2 = (dd.g2s[i] - 2.0 * c * (dd.gs[i] - w_centre) + c * c - dd.var_w) / (s * s);
      const double al = dd.alpha_raw[i] / s;
      Mat2 kin;
      kin << -om2, -al, al, -om2;
      const Vec2 ubar(uxs[i], uys[i]);
      const Vec2 m = kin * p / grav + ubar;
      const Vec2 am_m = am * m;
      const Vec2 vk(dd.vx[k][i], dd.vy[k][i]);
      const Vec2 e = vk - xv.segment<2>(b) - sm * am_m;
      // The row's weight: 1/sigma per axis times the square root of its Huber weight, on
      // the residual, its Jacobian and its errors-in-variables term alike.
      const Vec2 isgw = isg * std::sqrt(pr.row_weight[static_cast<std::size_t>(k)][row]);
      const Vec2 r = e.cwiseProduct(isgw);
      if (want_residuals) {
        ev->residual[2 * static_cast<std::size_t>(k)].push_back(e.x());
        ev->residual[2 * static_cast<std::size_t>(k) + 1].push_back(e.y());
      }
      // Derivatives of e.
      jr.setZero();
      dv.setZero();
      int c_ = 0;
      auto col = [&](int param) {
        cols[static_cast<std::size_t>(c_)] = param;
        return c_++;
      };
      {
        const int cx = col(b), cy = col(b + 1);
        jr(0, cx) = -1.0;
        jr(1, cy) = -1.0;
      }
      // v = −S A J p / (s g) (per unit raw alpha noise), before the sigma weights.
      const Vec2 ajp = am * jp / (s * grav);
      const Vec2 v = -sm * ajp;
      {
        const int cxx = col(b + 2), cxy = col(b + 3), cyy = col(b + 4);
        jr(0, cxx) = -am_m.x();
        jr(0, cxy) = -am_m.y();
        jr(1, cxy) = -am_m.x();
        jr(1, cyy) = -am_m.y();
        dv(0, cxx) = -ajp.x();
        dv(0, cxy) = -ajp.y();
        dv(1, cxy) = -ajp.x();
        dv(1, cyy) = -ajp.y();
      }
      if (k == 1) {
        const int cd = col(b + 5);
        jr.col(cd) = -sm * (dam * m);
        dv.col(cd) = -sm * (dam * jp) / (s * grav);
      }
      // Through omega², alpha, psi.
      const Vec2 dm_dom2 = -p / grav;
      const Vec2 dm_dal = jp / grav;
      {
        const int co = col(lay.gyro_offset);
        const Vec2 dm = dm_dom2 * (-2.0 * omega / s) + du.d_offset;
        jr.col(co) = -sa * dm;
      }
      if (lay.drift) {
        const int cod = col(lay.gyro_drift);
        const Vec2 dm = dm_dom2 * (-2.0 * omega / s * (dd.t[i] - t_ref)) + du.d_drift;
        jr.col(cod) = -sa * dm;
      }
      {
        const int cs = col(lay.gyro_scale);
        const Vec2 dm = dm_dom2 * (-2.0 * om2 / s) + dm_dal * (-al / s) + du.d_scale;
        jr.col(cs) = -sa * dm;
        dv.col(cs) = -v / s;
      }
      for (int h = 0; h < du.holds; ++h) {
        const int cpsi = col(lay.psi0 + du.hold[static_cast<std::size_t>(h)]);
        jr.col(cpsi) = -sa * du.d_psi[static_cast<std::size_t>(h)];
      }
      {
        const int cp = col(ip + 2 * k);
        col(ip + 2 * k + 1);
        jr.block<2, 2>(0, cp) = -sa * kin / grav;
        dv.block<2, 2>(0, cp) = -sa * jm / (s * grav);
      }
      // Weighted accumulation.
      const int nc = c_;
      const RowJacobian jw = isgw.asDiagonal() * jr;
      const RowJacobian vw = isgw.asDiagonal() * dv;
      const Vec2 vvw = v.cwiseProduct(isgw);
      const Eigen::Matrix<double, kMaxRowColumns, kMaxRowColumns> hh =
          jw.transpose() * jw - eiv * (vw.transpose() * vw);
      const Eigen::Matrix<double, kMaxRowColumns, 1> gg =
          jw.transpose() * r - eiv * (vw.transpose() * vvw);
      for (int u = 0; u < nc; ++u) {
        ev->g(cols[static_cast<std::size_t>(u)]) += gg(u);
        for (int q = 0; q < nc; ++q) {
          ev->h(cols[static_cast<std::size_t>(u)], cols[static_cast<std::size_t>(q)]) += hh(u, q);
        }
      }
      ev->cost += r.squaredNorm() - eiv * vvw.squaredNorm();
    }
  }
  return Status::Ok();
}

}  // namespace

Result<JointRefinementResult> RefineCalibrationAndGeometry(
    const Recording& recording, const Calibration& stored,
    const calibration::RecordingRefinementResult& holds_in, const PositioningResult& start,
    const JointRefinementOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(Prepared pr, Prepare(recording, stored, holds_in, start, options));
  const RefinementLayout& lay = pr.problem.layout;
  const auto& hr = holds_in.refinement;
  const auto& in = pr.in;
  const auto& ropt = pr.ropt;
  const auto& problem = pr.problem;
  const DynamicData& dd = pr.dd;
  const int nh = pr.nh, np_cal = pr.np_cal, np = pr.np, ip = pr.ip;
  const double t_ref = pr.t_ref;
  const int window = pr.window;
  Eigen::VectorXd x = pr.x0;
  const Eigen::VectorXd& scale = pr.scale;
  const Eigen::VectorXd& psi = pr.psi;
  auto& inv_sigma = pr.inv_sigma;
  auto evaluate = [&](const Eigen::VectorXd& xv, bool want_residuals, Evaluation* ev) {
    return Evaluate(pr, xv, want_residuals, ev);
  };

  JointRefinementResult out;
  auto& sum = out.summary;
  sum.dynamic_rows = static_cast<int>(dd.rows.size());
  sum.alpha_noise_variance_raw = dd.var_alpha;
  Evaluation ev;
  for (int pass = 0; pass < options.weight_passes; ++pass) {
    // Residual sigmas at the current point; tau_int of the full-rate series is estimated
    // from the strided rows (lag in rows × stride).
    ACCELPOS_RETURN_IF_ERROR(evaluate(x, true, &ev));
    double tau_rows = 1.0;
    for (int c = 0; c < 4; ++c) {
      tau_rows = std::max(tau_rows, IntegratedAutocorrelationTime(
                                        ev.residual[static_cast<std::size_t>(c)], 2 * window));
    }
    // Rows strided by `stride` keep a correlation of tau_rows rows each: inflate by it.
    sum.tau_int_samples = tau_rows * options.stride;
    for (int k = 0; k < 2; ++k) {
      const auto& ex = ev.residual[2 * static_cast<std::size_t>(k)];
      const auto& ey = ev.residual[2 * static_cast<std::size_t>(k) + 1];
      const Vec2 sg_k(RobustSigma(ex), RobustSigma(ey));
      sum.dynamic_sigma_raw[k] = sg_k;
      inv_sigma[static_cast<std::size_t>(k)] =
          (sg_k * std::sqrt(tau_rows)).cwiseMax(1e-12).cwiseInverse();
      // Huber weights (IRLS, fixed for the pass) on the row's standardised residual, as
      // batch-ls weighs its rows: a knock, a cable tug or a spike in a stretch of motion
      // bends the fit by at most huber_k sigmas' worth per row.
      auto& weight = pr.row_weight[static_cast<std::size_t>(k)];
      const Vec2 inv_robust = sg_k.cwiseMax(1e-12).cwiseInverse();
      if (k == 0) sum.downweighted_rows = 0;
      for (std::size_t row = 0; row < weight.size(); ++row) {
        const double u =
            Vec2(ex[row] * inv_robust.x(), ey[row] * inv_robust.y()).norm() / std::sqrt(2.0);
        weight[row] = u <= options.huber_k ? 1.0 : options.huber_k / u;
        if (weight[row] < 1.0) ++sum.downweighted_rows;
      }
    }
    ACCELPOS_RETURN_IF_ERROR(evaluate(x, false, &ev));
    double lambda = 1e-3;
    bool converged = false;
    for (int it = 0; it < options.max_iterations && !converged; ++it) {
      ++sum.iterations;
      const Eigen::MatrixXd hs = scale.asDiagonal() * ev.h * scale.asDiagonal();
      const Eigen::VectorXd gs = scale.cwiseProduct(ev.g);
      bool improved = false;
      for (int tries = 0; tries < 30 && !improved; ++tries) {
        Eigen::MatrixXd a = hs;
        a.diagonal() += lambda * (hs.diagonal().array().abs() + 1e-12).matrix();
        const Eigen::VectorXd dz = -a.ldlt().solve(gs);
        const Eigen::VectorXd xn = x + scale.cwiseProduct(dz);
        Evaluation en;
        ACCELPOS_RETURN_IF_ERROR(evaluate(xn, false, &en));
        if (std::isfinite(en.cost) && en.cost <= ev.cost) {
          improved = true;
          converged = dz.norm() < options.tolerance * (1.0 + x.cwiseQuotient(scale).norm()) ||
                      ev.cost - en.cost < 1e-12 * (1.0 + std::abs(ev.cost));
          x = xn;
          ev = std::move(en);
          lambda = std::max(lambda / 10.0, 1e-12);
        } else {
          lambda *= 10.0;
        }
      }
      if (!improved) converged = true;  // no descent left: a minimum within rounding
    }
    sum.converged = converged;
  }
  const Eigen::MatrixXd cov = ev.h.ldlt().solve(Eigen::MatrixXd::Identity(np, np));
  if (!cov.allFinite() || (cov.diagonal().array() < 0.0).any()) {
    return Internal("joint refinement: the normal matrix is not positive definite");
  }

  // The calibration report: RefineSession's fields, with the joint solution and posterior.
  calibration::SessionRefinementResult& rf = out.refinement;
  rf.summary = hr.summary;
  rf.summary.warnings.clear();
  rf.summary.converged = sum.converged;
  rf.summary.iterations = sum.iterations;
  rf.t_ref_s = t_ref;
  // The holds' weak-data rule (session_refinement.h) is about gravity seen at too few
  // angles; the dynamic rows see it at every angle the motion sweeps, so their spread counts:
  // with §11's 90° there, bias and sensitivity separate whatever the holds' spread.
  ACCELPOS_RETURN_IF_ERROR(evaluate(x, false, &ev));
  {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (Eigen::Index i : dd.rows) {
      lo = std::min(lo, psi[i]);
      hi = std::max(hi, psi[i]);
    }
    for (int j = 0; j < nh; ++j) {
      lo = std::min(lo, x(lay.psi0 + j));
      hi = std::max(hi, x(lay.psi0 + j));
    }
    sum.angle_spread_rad = hi - lo;
  }
  calibration::SessionRefinementOptions fill_options = ropt;
  fill_options.accept_weak = ropt.accept_weak || sum.angle_spread_rad >= ropt.good_spread_rad;
  calibration::FillRefinementResult(in, stored, fill_options, problem, x.head(np_cal),
                                    cov.topLeftCorner(np_cal, np_cal), &rf);
  for (const auto& why : holds_in.rejected_holds) rf.summary.warnings.push_back(why);

  // The geometry.
  const Vec2 p1 = x.segment<2>(ip), p2 = x.segment<2>(ip + 2);
  const Eigen::Matrix4d cp = cov.block<4, 4>(ip, ip);
  PositioningResult& res = out.result;
  res.method = "batch-ls";
  res.l_in_a1 = p2 - p1;
  res.r_in_a1 = 0.5 * (p1 + p2);
  res.DeriveFromLR();
  auto sigma_of = [&](const Eigen::Vector4d& grad) {
    return std::sqrt(std::max(0.0, grad.dot(cp * grad)));
  };
  auto unit = [](const Vec2& v) { return v.norm() > 0.0 ? Vec2(v / v.norm()) : Vec2::Zero(); };
  Eigen::Vector4d g12, g1, g2;
  const Vec2 u12 = unit(p2 - p1), u1 = unit(p1), u2 = unit(p2);
  g12 << -u12, u12;
  g1 << u1, Vec2::Zero();
  g2 << Vec2::Zero(), u2;
  res.sigma.distance_a1_a2_m = sigma_of(g12);
  res.sigma.distance_joint_a1_m = sigma_of(g1);
  res.sigma.distance_joint_a2_m = sigma_of(g2);
  res.delta_rad = x(lay.AccelBlock(1) + 5);
  auto small = [](double sigma, double value) { return sigma <= std::max(0.01 * value, 0.002); };
  res.converged = sum.converged && small(*res.sigma.distance_a1_a2_m, res.distance_a1_a2_m) &&
                  small(*res.sigma.distance_joint_a1_m, res.distance_joint_a1_m) &&
                  small(*res.sigma.distance_joint_a2_m, res.distance_joint_a2_m);
  sum.message = fmt::format(
      "joint calibration + geometry: {} rows per accelerometer (stride {}, {} down-weighted), "
      "tau_int {:.0f} samples, {} iterations{}",
      sum.dynamic_rows, options.stride, sum.downweighted_rows, sum.tau_int_samples, sum.iterations,
      sum.converged ? "" : " (not converged)");
  return out;
}

struct JointRefinementCost::Impl {
  Prepared pr;
};

JointRefinementCost::JointRefinementCost(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
JointRefinementCost::JointRefinementCost(JointRefinementCost&&) noexcept = default;
JointRefinementCost& JointRefinementCost::operator=(JointRefinementCost&&) noexcept = default;
JointRefinementCost::~JointRefinementCost() = default;

Result<JointRefinementCost> JointRefinementCost::Create(
    const Recording& recording, const Calibration& stored,
    const calibration::RecordingRefinementResult& holds, const PositioningResult& start,
    const JointRefinementOptions& options) {
  ACCELPOS_ASSIGN_OR_RETURN(Prepared pr, Prepare(recording, stored, holds, start, options));
  auto impl = std::make_unique<Impl>();
  impl->pr = std::move(pr);
  return JointRefinementCost(std::move(impl));
}

const Eigen::VectorXd& JointRefinementCost::start() const { return impl_->pr.x0; }
const Eigen::VectorXd& JointRefinementCost::scale() const { return impl_->pr.scale; }

Result<double> JointRefinementCost::Evaluate(const Eigen::VectorXd& x,
                                             Eigen::VectorXd* half_gradient) {
  if (x.size() != impl_->pr.np) {
    return InvalidArgument(
        fmt::format("joint refinement cost: {} parameters, not {}", x.size(), impl_->pr.np));
  }
  Evaluation ev;
  ACCELPOS_RETURN_IF_ERROR(positioning::Evaluate(impl_->pr, x, false, &ev));
  if (half_gradient) *half_gradient = ev.g;
  return ev.cost;
}

}  // namespace accelpos::positioning
