// `accelpos solve`: runs a positioning engine offline on a recording and prints the in-session
// refinement, the streaming engines' convergence history and the result (formats.md "Positioning
// result"); with --json the last line is that JSON object.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "client/cli_common.h"
#include "client/command_registry.h"
#include "client/event_lines.h"
#include "core/common/calibration.h"
#include "core/io/recording_csv.h"
#include "core/io/result_json.h"
#include "core/session/solve_methods.h"

namespace accelpos::cli {
namespace {

struct SolveOptions {
  std::string recording;
  std::string calibration;
  std::string method;  // empty: the engine the product trusts most for the data
  std::string truth;   // a simulator truth.json: print relative errors against it
  bool json = false;
  bool no_refine = false;  // use the stored calibration as it is (every engine)
  bool slip_test = true;
  // Streaming engines: s of data between the convergence history's estimates (0: no history).
  double history_every_s = 1.0;
};

// A streaming engine's convergence history in the order the pipeline raised it: each state
// change and calibration update before the first estimate taken at or after its raw sample
// (by sample count: an estimate's t_s is its delay-aligned sample's, a change's the raw
// sample's). The lines `accelpos stream` prints live.
void PrintHistory(const session::MethodOutcome& outcome, bool json) {
  if (outcome.history.empty() && outcome.convergence.empty()) return;
  if (!json) std::printf("convergence history:\n");
  std::size_t change = 0, update = 0;
  auto print_changes_until = [&](long long sample_count) {
    const auto& changes = outcome.convergence;
    const auto& updates = outcome.calibration_update_history;
    while ((change < changes.size() && changes[change].sample_count <= sample_count) ||
           (update < updates.size() && updates[update].sample_count <= sample_count)) {
      if (update < updates.size() &&
          (change == changes.size() ||
           updates[update].sample_count <= changes[change].sample_count)) {
        const session::CalibrationUpdateRecord& u = updates[update++];
        std::vector<EventParameter> params;
        for (const calibration::RefinedParameter& p : u.parameters) {
          params.push_back({p.name, p.unit, p.prior, p.refined, p.posterior_sigma});
        }
        PrintCalibrationUpdateLine(u.t_s, u.update, u.holds, u.hold_angle_spread_rad, params, json);
        continue;
      }
      const session::ConvergenceEvent& c = changes[change++];
      PrintConvergenceLine(positioning::EngineKindName(c.engine), c.t_s,
                           positioning::ConvergenceStateName(c.from),
                           positioning::ConvergenceStateName(c.to), json);
    }
  };
  double last_shown_t_s = -1e300;
  for (std::size_t i = 0; i < outcome.history.size(); ++i) {
    const session::EstimateEvent& e = outcome.history[i];
    print_changes_until(e.sample_count);
    const bool last = i + 1 == outcome.history.size();
    if (!json && !last && e.t_s < last_shown_t_s + kTextHistoryEveryS) continue;
    last_shown_t_s = e.t_s;
    const positioning::DistanceTriple& d = e.distances;
    PrintEstimateLine(
        positioning::EngineKindName(e.engine), e.t_s, positioning::ConvergenceStateName(e.state),
        {d.a1_a2, d.joint_a1, d.joint_a2, d.sigma_a1_a2, d.sigma_joint_a1, d.sigma_joint_a2}, json);
  }
  print_changes_until(std::numeric_limits<long long>::max());
}

int RunSolve(const SolveOptions& options) {
  auto recording = ReadRecordingCsv(options.recording);
  if (!recording.ok()) {
    std::fprintf(stderr, "accelpos solve: %s: %s\n", options.recording.c_str(),
                 recording.status().message().c_str());
    return kExitFailed;
  }
  Calibration calibration;
  if (auto rc = LoadCalibrationFor("solve", options.calibration, *recording, &calibration)) {
    return *rc;
  }
  // One engine -> its result and a one-line summary (the dispatch the server's Upload shares).
  auto run = [&](const std::string& method, PositioningResult* r, std::string* message) {
    session::SolveMethodOptions so;
    so.refine = !options.no_refine;
    so.slip_test = options.slip_test;
    so.history_every_s = options.history_every_s;
    auto solved = session::SolveWithMethod(*recording, calibration, method, so);
    if (!solved.ok()) return solved.status();
    if (solved->refinement_attempted) {
      // positioning-math.md §10, §11: the report goes out before the result.
      if (solved->refinement) {
        const auto& ref = solved->refinement->refinement;
        if (options.json) {
          std::printf("%s\n", ref.ReportJson().dump().c_str());
        } else {
          std::printf("%s", ref.ReportText().c_str());
        }
      } else {
        const std::string why = solved->refinement_status.message();
        if (options.json) {
          const nlohmann::json j = {{"refinement", {{"accepted", false}, {"message", why}}}};
          std::printf("%s\n", j.dump().c_str());
        }
        std::fprintf(stderr, "accelpos solve: calibration not refined: %s\n", why.c_str());
      }
    }
    if (solved->streaming_refinement) {
      // The streaming engines' in-session refinement in force at the end, the same way.
      const auto& ref = *solved->streaming_refinement;
      if (options.json) {
        std::printf("%s\n", ref.ReportJson().dump().c_str());
      } else {
        std::printf("in-session refinement, %d update(s); the last:\n%s",
                    solved->calibration_updates, ref.ReportText().c_str());
      }
    }
    PrintHistory(*solved, options.json);
    *r = std::move(solved->result);
    *message = std::move(solved->message);
    return Status::Ok();
  };
  // Without --method (or with all): the engine the product trusts most for the data: batch-ls
  // with in-session refinement (the most accurate on the simulator's scenarios, see the
  // README's accuracy table) when a2 is present, else the norm constraint (the only engine
  // for a single accelerometer). --method all prints every engine first, one JSON line each.
  const std::string trusted = session::TrustedMethod(*recording);
  const std::string chosen =
      options.method.empty() || options.method == "all" ? trusted : options.method;
  if (options.method == "all") {
    for (const char* m : {"analytic", "ekf", "ekf-aug", "rls", "norm", "rts", "batch-ls"}) {
      if (m == chosen) continue;  // printed last, once
      PositioningResult r;
      std::string message;
      const Status st = run(m, &r, &message);
      if (!st.ok()) {
        std::fprintf(stderr, "accelpos solve: %s: %s\n", m, st.message().c_str());
        continue;
      }
      if (!options.json) std::printf("method %s: %s\n", m, message.c_str());
      std::printf("%s\n", PositioningResultToJson(r).dump().c_str());
    }
  }
  PositioningResult r;
  std::string message;
  const Status st = run(chosen, &r, &message);
  if (!st.ok()) {
    std::fprintf(stderr, "accelpos solve: %s\n", st.message().c_str());
    return kExitFailed;
  }
  if (!options.json) {
    std::printf("method %s: %s\n", r.method.c_str(), message.c_str());
    std::printf("|A1A2| = %.4f m (sigma %.4f)\n", r.distance_a1_a2_m,
                r.sigma.distance_a1_a2_m.value_or(0.0));
    std::printf("|O A1| = %.4f m (sigma %.4f)\n", r.distance_joint_a1_m,
                r.sigma.distance_joint_a1_m.value_or(0.0));
    std::printf("|O A2| = %.4f m (sigma %.4f)\n", r.distance_joint_a2_m,
                r.sigma.distance_joint_a2_m.value_or(0.0));
  }
  if (!options.truth.empty() && !options.json) {
    std::ifstream in(options.truth);
    const auto truth = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (truth.is_discarded() || !truth.contains("distance_a1_a2_m")) {
      std::fprintf(stderr, "accelpos solve: %s is not a simulator truth.json\n",
                   options.truth.c_str());
      return kExitFailed;
    }
    // positioning-math.md §12: relative error |estimate − truth| / truth.
    auto rel = [&](const char* key, double estimate) {
      const double t = truth[key].get<double>();
      std::printf("%s: truth %.4f m, estimate %.4f m, error %+.2f %%\n", key, t, estimate,
                  100.0 * (estimate - t) / t);
    };
    rel("distance_a1_a2_m", r.distance_a1_a2_m);
    rel("distance_joint_a1_m", r.distance_joint_a1_m);
    rel("distance_joint_a2_m", r.distance_joint_a2_m);
  }
  std::printf("%s\n", PositioningResultToJson(r).dump().c_str());
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(solve, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<SolveOptions>();
  auto* cmd =
      app.add_subcommand("solve", "Estimate the sensor positions from a recording, offline");
  cmd->footer(
      "Example: accelpos solve out/thesis/recording.csv --calibration "
      "out/thesis/calibration_perturbed.json --json");
  cmd->add_option("recording", options->recording, "recording CSV (formats.md)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--calibration", options->calibration,
                  "calibration JSON (required for volts/counts recordings)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--method", options->method,
                  "engine: analytic | ekf | ekf-aug | rls | norm | rts | batch-ls | all (default: "
                  "batch-ls with refinement, norm for a single accelerometer; all: one JSON "
                  "line per engine, the default one last)")
      ->check(
          CLI::IsMember({"analytic", "ekf", "ekf-aug", "rls", "norm", "rts", "batch-ls", "all"}));
  cmd->add_option("--truth", options->truth,
                  "simulator truth.json: also print the relative errors against it")
      ->check(CLI::ExistingFile);
  cmd->add_flag("--json", options->json,
                "print JSON lines only: the refinement report (batch-ls, norm, rts: from the "
                "recording's holds; the streaming engines': the in-session refinement in "
                "force), the streaming engines' convergence history "
                "(estimate and convergence event lines, as `accelpos stream --json` prints "
                "them) and, last, the result");
  cmd->add_option("--history-every", options->history_every_s,
                  "streaming engines: s of data between the convergence history's estimates "
                  "(0: no history; the text view shows one per 10 s and every state change)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag(
      "--no-refine", options->no_refine,
      "do not refine the calibration from the recording's static holds (batch-ls, norm, rts: "
      "before solving; the streaming engines: in-session, hold by hold)");
  cmd->add_flag(
      "--slip-test,!--no-slip-test", options->slip_test,
      "ekf, ekf-aug: detect a sensor that slips on the link (a jump of l) and re-converge "
      "(on by default; --no-slip-test turns it off)");
  return [options] { return RunSolve(*options); };
});

}  // namespace
}  // namespace accelpos::cli
