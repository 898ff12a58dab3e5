// `accelpos upload RECORDING --sensor-set ID`: sends a whole recording to the server's batch
// engines (PositioningService.Upload) in 1 MiB chunks with constant memory, then prints the
// streaming engines' convergence history and the results the server stored under a new
// closed session. With --json: the refinement report (when one was made), the history as
// `accelpos stream --json` event lines, and one JSON result per engine, the first engine's
// (the product's choice) LAST, as `accelpos solve --json` prints it (formats.md).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "client/command_registry.h"
#include "client/event_lines.h"
#include "client/net_common.h"
#include "client/net_print.h"
#include "core/io/recording_csv.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;

constexpr std::size_t kChunkBytes = std::size_t{1} << 20;  // 1 MiB per message
constexpr double kProgressEveryS = 0.2;                    // TTY progress refresh period
constexpr double kPlainProgressEveryS = 2.0;               // not a TTY: one line per period

struct UploadOptions {
  std::string recording;
  std::string sensor_set;
  std::string calibration;  // a calibration file sent inline instead of the stored one
  std::vector<std::string> calibration_versions;  // "COMPONENT=VERSION", checked at parse time
  std::string calibration_as_of;                  // RFC 3339 UTC; the server checks it
  std::vector<std::string> methods;
  bool no_refine = false;
  bool create_sensor_set = false;
  bool json = false;
  double history_every_s = 1.0;
  bool no_history = false;
  ServerFlags server;
};

// Bytes sent, rates and time left: one refreshed line on a TTY; otherwise (unless quiet) one
// plain line when the bytes are all sent.
class Progress {
 public:
  Progress(std::uint64_t total_bytes, std::uint64_t samples, bool quiet)
      : total_(total_bytes), samples_(samples), tty_(isatty(STDERR_FILENO) == 1), quiet_(quiet) {}

  void Update(std::uint64_t sent, bool last) {
    const auto now = std::chrono::steady_clock::now();
    const double elapsed_s = std::chrono::duration<double>(now - start_).count();
    if (!tty_) {
      if (quiet_) return;
      if (last) {
        std::fprintf(
            stderr, "uploaded %.1f MB (%llu samples) in %.1f s; processing on the server\n",
            static_cast<double>(sent) / 1e6, static_cast<unsigned long long>(samples_), elapsed_s);
      } else if (std::chrono::duration<double>(now - shown_).count() >= kPlainProgressEveryS) {
        // A log file gets a plain line now and then rather than carriage returns.
        shown_ = now;
        std::fprintf(stderr, "uploading: %.1f / %.1f MB after %.1f s\n",
                     static_cast<double>(sent) / 1e6, static_cast<double>(total_) / 1e6, elapsed_s);
      }
      return;
    }
    if (!last && std::chrono::duration<double>(now - shown_).count() < kProgressEveryS) return;
    shown_ = now;
    const double fraction =
        total_ > 0 ? static_cast<double>(sent) / static_cast<double>(total_) : 1;
    const double mb = static_cast<double>(sent) / 1e6;
    const double rate_mb_s = elapsed_s > 0.0 ? mb / elapsed_s : 0.0;
    const double samples_per_s =
        elapsed_s > 0.0 ? fraction * static_cast<double>(samples_) / elapsed_s : 0.0;
    const double left_s = fraction > 0.0 ? elapsed_s * (1.0 - fraction) / fraction : 0.0;
    std::fprintf(stderr, "\ruploading: %.1f / %.1f MB  %.1f MB/s  %.0f samples/s  ETA %.0f s   ",
                 mb, static_cast<double>(total_) / 1e6, rate_mb_s, samples_per_s, left_s);
    if (last) std::fprintf(stderr, "\nprocessing on the server...\n");
    std::fflush(stderr);
  }

 private:
  std::uint64_t total_;
  std::uint64_t samples_;
  bool tty_;
  bool quiet_;
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point shown_ = start_;
};

// The streaming engines' convergence history, engine by engine, each in the order the live
// stream sends it (the lines `accelpos stream` prints; `accelpos solve` prints the same): each
// state change and calibration update before the first estimate taken at or after its raw
// sample, by sample count. Text: state changes, updates and one estimate per kTextHistoryEveryS
// per engine; JSON: everything. The calibration updates, shared by the streaming engines, go
// with the first engine.
void PrintHistory(const v1::UploadResult& result, bool json) {
  if (result.history_size() == 0 && result.convergence_size() == 0) return;
  if (!json) std::printf("convergence history:\n");
  StreamState unused;
  auto print = [&](auto set_kind) {
    v1::ServerMessage m;
    set_kind(&m);
    PrintMessage(m, json, &unused, "upload");
  };
  std::vector<std::string> engines;
  for (const auto& e : result.history()) {
    if (std::find(engines.begin(), engines.end(), e.engine()) == engines.end()) {
      engines.push_back(e.engine());
    }
  }
  for (std::size_t k = 0; k < engines.size(); ++k) {
    const std::string& engine = engines[k];
    std::vector<const v1::ConvergenceChange*> changes;
    for (const auto& c : result.convergence()) {
      if (c.engine() == engine) changes.push_back(&c);
    }
    std::vector<const v1::CalibrationUpdate*> updates;
    if (k == 0) {
      for (const auto& u : result.calibration_updates()) updates.push_back(&u);
    }
    std::size_t change = 0, update = 0;
    auto print_events_until = [&](std::uint64_t sample_count) {
      for (;;) {
        const bool c_due =
            change < changes.size() && changes[change]->sample_count() <= sample_count;
        const bool u_due =
            update < updates.size() && updates[update]->sample_count() <= sample_count;
        if (!c_due && !u_due) return;
        if (u_due &&
            (!c_due || updates[update]->sample_count() <= changes[change]->sample_count())) {
          print([&](v1::ServerMessage* m) { *m->mutable_calibration_update() = *updates[update]; });
          ++update;
        } else {
          print([&](v1::ServerMessage* m) { *m->mutable_convergence() = *changes[change]; });
          ++change;
        }
      }
    };
    double last_shown_t_s = -1e300;
    const v1::Estimate* last = nullptr;
    for (const auto& e : result.history()) {
      if (e.engine() != engine) continue;
      print_events_until(e.sample_count());
      last = &e;
      if (!json && e.t_s() < last_shown_t_s + kTextHistoryEveryS) continue;
      last_shown_t_s = e.t_s();
      print([&](v1::ServerMessage* m) { *m->mutable_estimate() = e; });
    }
    print_events_until(std::numeric_limits<std::uint64_t>::max());
    if (!json && last != nullptr && last->t_s() != last_shown_t_s) {
      print([&](v1::ServerMessage* m) { *m->mutable_estimate() = *last; });
    }
  }
}

void PrintTextResult(const v1::EngineResult& r) {
  const auto j = nlohmann::json::parse(r.result_json(), nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return;
  const auto sigma = j.value("sigma", nlohmann::json::object());
  auto line = [&](const char* label, const char* key) {
    std::printf("  %s = %.4f m (sigma %.4f)\n", label, j.value(key, 0.0),
                sigma.is_object() ? sigma.value(key, 0.0) : 0.0);
  };
  std::printf("method %s:\n", r.engine().c_str());
  line("|A1A2|", "distance_a1_a2_m");
  line("|O A1|", "distance_joint_a1_m");
  line("|O A2|", "distance_joint_a2_m");
}

int RunUpload(const UploadOptions& options) {
  // A file that does not parse is refused here, with its line, before anything is sent (one
  // streaming pass: constant memory); it also gives the sample count for the progress line.
  std::uint64_t samples = 0;
  {
    auto reader = RecordingCsvReader::Open(options.recording);
    if (!reader.ok()) {
      std::fprintf(stderr, "accelpos upload: %s\n", reader.status().message().c_str());
      return kExitFailed;
    }
    Sample sample;
    for (;;) {
      auto more = reader->Next(&sample);
      if (!more.ok()) {
        // The reader's messages name the file and the line.
        std::fprintf(stderr, "accelpos upload: %s\n", more.status().message().c_str());
        return kExitFailed;
      }
      if (!*more) break;
      ++samples;
    }
  }
  std::ifstream file(options.recording, std::ios::binary);
  if (!file) {
    std::fprintf(stderr, "accelpos upload: cannot read %s\n", options.recording.c_str());
    return kExitFailed;
  }
  file.seekg(0, std::ios::end);
  const auto total = static_cast<std::uint64_t>(std::max<std::streamoff>(0, file.tellg()));
  file.seekg(0, std::ios::beg);
  std::string calibration_text;
  if (!options.calibration.empty()) {
    std::ifstream in(options.calibration, std::ios::binary);
    if (!in) {
      std::fprintf(stderr, "accelpos upload: cannot read %s\n", options.calibration.c_str());
      return kExitFailed;
    }
    std::ostringstream ss;
    ss << in.rdbuf();
    calibration_text = ss.str();
  }

  auto channel = MakeChannel(options.server);
  if (!channel->WaitForConnected(
          std::chrono::system_clock::now() +
          std::chrono::milliseconds(static_cast<long>(options.server.timeout_s * 1000.0)))) {
    std::fprintf(stderr, "accelpos upload: %s: server unreachable\n",
                 options.server.server.c_str());
    return kExitUnreachable;
  }
  auto stub = v1::PositioningService::NewStub(channel);
  // No deadline on the call: the server's processing time grows with the recording; --timeout
  // bounds the wait for a connection only.
  grpc::ClientContext context;
  AddToken(options.server, &context);
  v1::UploadResult result;
  auto writer = stub->Upload(&context, &result);

  v1::UploadChunk chunk;
  v1::UploadStart* start = chunk.mutable_start();
  start->set_sensor_set(options.sensor_set);
  start->set_calibration_json(calibration_text);
  for (const auto& cv : options.calibration_versions) {
    const auto eq = cv.find('=');
    v1::CalibrationVersionRef* ref = start->add_calibration_versions();
    ref->set_component(cv.substr(0, eq));
    ref->set_version(std::stoi(cv.substr(eq + 1)));
  }
  start->set_calibration_as_of(options.calibration_as_of);
  for (const auto& m : options.methods) start->add_methods(m);
  start->set_no_refine(options.no_refine);
  start->set_history_every_s(options.no_history ? -1.0 : options.history_every_s);
  start->set_create_sensor_set(options.create_sensor_set);
  const auto slash = options.recording.find_last_of('/');
  start->set_file_name(slash == std::string::npos ? options.recording
                                                  : options.recording.substr(slash + 1));
  bool broken = !writer->Write(chunk);
  Progress progress(total, samples, options.json);
  std::uint64_t sent = 0;
  std::string buffer(kChunkBytes, '\0');
  while (!broken && file) {
    file.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    const auto n = static_cast<std::size_t>(file.gcount());
    if (n == 0) break;
    chunk.Clear();
    chunk.mutable_csv()->assign(buffer.data(), n);
    broken = !writer->Write(chunk);  // a failed Write: the server finished the call (see below)
    sent += n;
    progress.Update(sent, false);
  }
  if (!broken && file.bad()) {
    std::fprintf(stderr, "accelpos upload: reading %s failed\n", options.recording.c_str());
    context.TryCancel();
    writer->Finish();
    return kExitFailed;
  }
  if (!broken) progress.Update(sent, true);
  writer->WritesDone();
  const grpc::Status st = writer->Finish();
  if (!st.ok()) return ExitForStatus("upload", options.server, st);

  if (!options.json) {
    std::printf("session %s: %llu samples, sha256 %s\n", result.session_id().c_str(),
                static_cast<unsigned long long>(result.samples()),
                result.recording_sha256().c_str());
    if (result.calibration_versions_size() > 0) {
      std::string used;
      for (const auto& v : result.calibration_versions()) {
        used += fmt::format("{}{} v{}", used.empty() ? "" : ", ", v.component(), v.version());
      }
      std::printf("stored calibration used: %s\n", used.c_str());
    }
  }
  if (!result.refinement_json().empty()) {
    if (options.json) {
      std::printf("%s\n", result.refinement_json().c_str());
    } else {
      const auto j = nlohmann::json::parse(result.refinement_json(), nullptr, false);
      const bool accepted =
          j.is_object() && (j.contains("refinement") ? j["refinement"].value("accepted", false)
                                                     : j.value("accepted", false));
      std::printf("calibration %s in-session\n", accepted ? "refined" : "not refined");
    }
  }
  PrintHistory(result, options.json);
  PrintProposedVersions(result.proposed_calibration_versions(), "upload");
  // Every other engine first, the first engine (the product's choice) last.
  int failed_first = 0;
  for (int i = 1; i < result.results_size(); ++i) {
    const v1::EngineResult& r = result.results(i);
    if (!r.error().empty()) {
      std::fprintf(stderr, "accelpos upload: %s: %s\n", r.engine().c_str(), r.error().c_str());
      continue;
    }
    if (!options.json) PrintTextResult(r);
    std::printf("%s\n", r.result_json().c_str());
  }
  if (result.results_size() == 0) {
    std::fprintf(stderr, "accelpos upload: the server returned no result\n");
    return kExitFailed;
  }
  const v1::EngineResult& first = result.results(0);
  if (!first.error().empty()) {
    std::fprintf(stderr, "accelpos upload: %s: %s\n", first.engine().c_str(),
                 first.error().c_str());
    failed_first = 1;
  } else {
    if (!options.json) PrintTextResult(first);
    std::printf("%s\n", first.result_json().c_str());
  }
  return failed_first ? kExitFailed : kExitOk;
}

ACCELPOS_REGISTER_COMMAND(upload, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<UploadOptions>();
  auto* cmd = app.add_subcommand(
      "upload", "Send a whole recording to the server's batch engines; results are stored");
  cmd->footer(
      "Example: accelpos upload out/thesis/recording.csv --sensor-set demo --calibration "
      "out/thesis/calibration_perturbed.json --create-sensor-set --json\n"
      "         accelpos upload rec.csv --sensor-set arm-3 --calibration-version gyro.offset=2");
  cmd->add_option("recording", options->recording, "recording CSV (formats.md)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--sensor-set", options->sensor_set, "sensor set id")->required();
  cmd->add_option("--calibration", options->calibration,
                  "calibration JSON to use instead of the sensor set's stored one")
      ->check(CLI::ExistingFile);
  // Calibration versions are per component (formats.md, storage): a version number alone would
  // not say which component it belongs to.
  auto* versions =
      cmd->add_option("--calibration-version", options->calibration_versions,
                      "COMPONENT=VERSION: start from that stored version of the component "
                      "(any status; repeatable) and the versions in force for the others")
          ->check(
              [](const std::string& v) -> std::string {
                const auto eq = v.find('=');
                if (eq == std::string::npos || eq == 0 || eq + 1 == v.size()) {
                  return "expected COMPONENT=VERSION, e.g. gyro.offset=3";
                }
                const std::string n = v.substr(eq + 1);
                if (n.size() > 6 || n.find_first_not_of("0123456789") != std::string::npos ||
                    std::stoi(n) < 1) {
                  return "VERSION must be an integer ≥ 1: '" + n + "'";
                }
                return "";
              },
              "COMPONENT=VERSION");
  auto* as_of = cmd->add_option("--calibration-as-of", options->calibration_as_of,
                                "use the calibration that was in force at this RFC 3339 UTC time");
  auto* inline_cal = cmd->get_option("--calibration");
  inline_cal->excludes(versions);
  inline_cal->excludes(as_of);
  cmd->add_option("--method", options->methods,
                  "engine (repeatable; the first is printed last): batch-ls | norm | rts | rls | "
                  "ekf-aug | ekf | analytic (default: batch-ls, norm for one accelerometer)")
      ->check(CLI::IsMember({"analytic", "ekf", "ekf-aug", "rls", "norm", "rts", "batch-ls"}));
  cmd->add_flag("--no-refine", options->no_refine,
                "do not refine the calibration from the recording's static holds");
  cmd->add_flag("--create-sensor-set", options->create_sensor_set,
                "create the sensor set when the server does not know it");
  auto* every = cmd->add_option("--history-every", options->history_every_s,
                                "s of data between the streaming engines' history estimates "
                                "(returned and stored as periodic results)")
                    ->check(CLI::PositiveNumber)
                    ->capture_default_str();
  cmd->add_flag("--no-history", options->no_history,
                "no convergence history (only the final results are stored)")
      ->excludes(every);
  cmd->add_flag("--json", options->json,
                "JSON lines only: the refinement report, the convergence history (estimate and "
                "convergence events), then the results, the first engine's last");
  AddServerFlags(cmd, &options->server);
  return [options] { return RunUpload(*options); };
});

}  // namespace
}  // namespace accelpos::cli
