// `accelpos stream RECORDING --sensor-set ID`: behaves as a sensor gateway. Paces the
// recording's samples in real time (or N× faster, or as fast as the server takes them), sends
// them as numbered batches over PositioningService.Stream, prints estimates and convergence
// changes as they arrive, then closes the session and prints each engine's final result
// (with --json: one JSON object per line, the last line the formats.md result).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <grpcpp/grpcpp.h>
#include <nlohmann/json.hpp>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "client/command_registry.h"
#include "client/net_common.h"
#include "client/net_print.h"
#include "core/io/recording_csv.h"
#include "server/sample_batch.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;

struct StreamOptions {
  std::string recording;
  std::string sensor_set;
  ServerFlags server;       // --server, --token, TLS (net_common.h); no call deadline
  std::string calibration;  // a calibration file sent inline instead of the stored one
  std::string speed = "1";  // 1 = real time, N = N× faster, max = no pacing
  std::vector<std::string> engines;
  int batch_samples = 50;
  int estimate_every = 500;
  bool create_sensor_set = false;
  bool json = false;
  double retry_for_s = 60.0;  // give up after this long without a working connection
};

v1::Units ToProtoUnits(RawUnits u) {
  switch (u) {
    case RawUnits::kVolts:
      return v1::UNITS_VOLTS;
    case RawUnits::kCounts:
      return v1::UNITS_COUNTS;
    case RawUnits::kSi:
      return v1::UNITS_SI;
  }
  return v1::UNITS_UNSPECIFIED;
}

int ExitForStatus(const grpc::Status& st, const std::string& server) {
  std::fprintf(stderr, "accelpos stream: %s: %s\n", server.c_str(), st.error_message().c_str());
  return st.error_code() == grpc::StatusCode::UNAVAILABLE ||
                 st.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
             ? kExitUnreachable
             : kExitRefused;
}

int RunStream(const StreamOptions& options) {
  double speed = 0.0;  // 0: as fast as possible
  if (options.speed != "max") {
    try {
      speed = std::stod(options.speed);
    } catch (...) {
      speed = -1.0;
    }
    if (!(speed > 0.0)) {
      std::fprintf(stderr, "accelpos stream: --speed must be a positive number or 'max'\n");
      return kExitUsage;
    }
  }
  if (options.batch_samples < 1 || options.batch_samples > 10000) {
    std::fprintf(stderr, "accelpos stream: --batch must be in [1, 10000]\n");
    return kExitUsage;
  }
  // A file (not stdin) is read through once before anything is sent, so a malformed row
  // anywhere fails here, naming its line, instead of after a session was opened and part of it
  // streamed (memory stays constant: rows are checked, not kept). Stdin can only be checked
  // as it arrives; the server then rejects the bad batch and the session keeps what came before.
  if (options.recording != "-") {
    auto check = RecordingCsvReader::Open(options.recording);
    if (!check.ok()) {
      std::fprintf(stderr, "accelpos stream: %s\n", check.status().message().c_str());
      return kExitFailed;
    }
    Sample row;
    double last_t_s = -std::numeric_limits<double>::infinity();
    for (;;) {
      auto more = check->Next(&row);
      if (!more.ok()) {
        std::fprintf(stderr, "accelpos stream: %s\n", more.status().message().c_str());
        return kExitFailed;
      }
      if (!*more) break;
      if (!(row.t_s > last_t_s)) {
        std::fprintf(stderr, "accelpos stream: %s: line %lld: t is not strictly increasing\n",
                     options.recording.c_str(), static_cast<long long>(check->line_number()));
        return kExitFailed;
      }
      last_t_s = row.t_s;
    }
  }
  // "-": a gateway process pipes its CSV in; read as it arrives (the reader never seeks).
  auto reader =
      RecordingCsvReader::Open(options.recording == "-" ? "/dev/stdin" : options.recording);
  if (!reader.ok()) {
    std::fprintf(stderr, "accelpos stream: %s\n", reader.status().message().c_str());
    return kExitFailed;
  }
  const RecordingHeader header = reader->header();
  if (!header.channels.gyro || !header.channels.accel[0] || !header.channels.accel[1]) {
    std::fprintf(stderr, "accelpos stream: %s: needs the gyro, a1 and a2 columns\n",
                 options.recording.c_str());
    return kExitFailed;
  }
  // The nominal rate from the first samples (the server refuses steps far from it).
  Sample first, second;
  auto r1 = reader->Next(&first);
  auto r2 = r1.ok() && *r1 ? reader->Next(&second) : Result<bool>(false);
  if (!r1.ok() || !r2.ok() || !*r1 || !*r2 || !(second.t_s > first.t_s)) {
    std::fprintf(stderr, "accelpos stream: %s: needs at least two samples with increasing t\n",
                 options.recording.c_str());
    return kExitFailed;
  }
  std::string calibration_text;
  if (!options.calibration.empty()) {
    std::ifstream in(options.calibration, std::ios::binary);
    if (!in) {
      std::fprintf(stderr, "accelpos stream: cannot read %s\n", options.calibration.c_str());
      return kExitFailed;
    }
    std::ostringstream ss;
    ss << in.rdbuf();
    calibration_text = ss.str();
  }

  grpc::ChannelArguments args = DefaultChannelArguments();
  // Reconnect promptly after a server restart (gRPC's own backoff would start at 1 s).
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 2000);
  auto channel = MakeChannel(options.server, args);
  auto stub = v1::PositioningService::NewStub(channel);

  v1::GatewayMessage open;
  v1::SessionOpen* o = open.mutable_open();
  o->set_sensor_set(options.sensor_set);
  o->set_units(ToProtoUnits(header.units));
  o->set_nominal_rate_hz(1.0 / (second.t_s - first.t_s));
  for (const auto& e : options.engines) o->add_engines(e);
  o->set_estimate_every_samples(static_cast<std::uint32_t>(options.estimate_every));
  o->set_calibration_json(calibration_text);
  o->set_create_sensor_set(options.create_sensor_set);

  StreamState state;
  // Batches sent but not yet covered by durable_seq (service.md: a gateway may discard a batch
  // only then), oldest first; resent after a reconnection. Guarded by state.mu.
  std::deque<v1::GatewayMessage> retained;
  std::uint64_t durable = 0;

  const auto wall0 = std::chrono::steady_clock::now();
  const double t0 = first.t_s;
  std::uint64_t seq = 0;
  bool more = true;
  Sample pending[2] = {first, second};
  int pending_n = 2;
  int exit_code = kExitOk;
  bool close_sent = false;
  // Reconnection: exponential backoff from 100 ms to 2 s, for at most --retry-for seconds of
  // consecutive failures.
  auto backoff = std::chrono::milliseconds(100);
  auto failing_since = std::chrono::steady_clock::time_point::max();

  // Reads the next batch of the recording into *msg (false at the end).
  auto next_batch = [&](v1::GatewayMessage* msg) -> bool {
    v1::SampleBatch* b = msg->mutable_batch();
    b->Clear();
    auto add = [&](const Sample& s) { server::AppendSample(s, b); };
    for (int i = 0; i < pending_n; ++i) add(pending[i]);
    pending_n = 0;
    while (more && b->t_s_size() < options.batch_samples) {
      Sample s;
      auto next = reader->Next(&s);
      if (!next.ok()) {
        std::fprintf(stderr, "accelpos stream: %s\n", next.status().message().c_str());
        exit_code = kExitFailed;
        more = false;
        break;
      }
      if (!*next) {
        more = false;
        break;
      }
      add(s);
    }
    if (b->t_s_size() == 0) return false;
    b->set_seq(++seq);
    return true;
  };

  for (;;) {
    int opened_before = 0;
    {
      std::lock_guard<std::mutex> lock(state.mu);
      opened_before = state.opened;
    }
    grpc::ClientContext context;
    context.AddMetadata("x-accelpos-sensor-set", options.sensor_set);
    AddToken(options.server, &context);
    auto stream = stub->Stream(&context);
    std::string session_id;
    {
      std::lock_guard<std::mutex> lock(state.mu);
      session_id = state.session_id;
    }
    v1::GatewayMessage first_message = open;
    if (!session_id.empty()) {
      first_message.Clear();
      first_message.mutable_resume()->set_session_id(session_id);
      first_message.mutable_resume()->set_last_acked_seq(durable);
    }
    bool broken = !stream->Write(first_message);
    std::thread reader_thread([&] {
      v1::ServerMessage m;
      while (stream->Read(&m)) {
        if (m.has_ack() || m.has_opened()) {
          const std::uint64_t d = m.has_ack() ? m.ack().durable_seq() : m.opened().durable_seq();
          std::lock_guard<std::mutex> lock(state.mu);
          durable = std::max(durable, d);
          while (!retained.empty() && retained.front().batch().seq() <= durable) {
            retained.pop_front();
          }
          if (m.has_ack()) continue;
        }
        PrintMessage(m, options.json, &state);
      }
    });
    if (!broken) {  // resend what the server may not have made durable, in order
      std::vector<v1::GatewayMessage> resend;
      {
        std::lock_guard<std::mutex> lock(state.mu);
        resend.assign(retained.begin(), retained.end());
      }
      for (const auto& m : resend) {
        if (!stream->Write(m)) {
          broken = true;
          break;
        }
      }
    }
    v1::GatewayMessage msg;
    while (!broken && !close_sent) {
      if (!next_batch(&msg)) {
        v1::GatewayMessage close;
        close.mutable_close();
        broken = !stream->Write(close);
        if (!broken) {
          close_sent = true;
          stream->WritesDone();
        }
        break;
      }
      const v1::SampleBatch& b = msg.batch();
      if (speed > 0.0) {  // a gateway sends a batch once its newest sample exists
        const double last_t = b.t_s(b.t_s_size() - 1);
        std::this_thread::sleep_until(
            wall0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                        std::chrono::duration<double>((last_t - t0) / speed)));
      }
      {
        std::lock_guard<std::mutex> lock(state.mu);
        retained.push_back(msg);
      }
      broken = !stream->Write(msg);
    }
    // A failed Write means the stream has ended (the server finished it or the connection
    // broke), so the reader stops by itself; after a close it waits for the final result.
    reader_thread.join();
    const grpc::Status st = stream->Finish();
    {
      std::lock_guard<std::mutex> lock(state.mu);
      if (state.have_closed) break;
    }
    const bool transient = st.error_code() == grpc::StatusCode::UNAVAILABLE ||
                           st.error_code() == grpc::StatusCode::CANCELLED ||
                           st.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
                           st.error_code() == grpc::StatusCode::OK;
    std::string sid;
    bool connected = false;
    {
      std::lock_guard<std::mutex> lock(state.mu);
      sid = state.session_id;
      connected = state.opened > opened_before;
    }
    // A server never reached, or a refusal (bad sensor set, bad calibration, ...): no retry.
    if (!transient || sid.empty()) return ExitForStatus(st, options.server.server);
    if (connected) {
      failing_since = std::chrono::steady_clock::time_point::max();
      backoff = std::chrono::milliseconds(100);
    }
    const auto now = std::chrono::steady_clock::now();
    if (failing_since == std::chrono::steady_clock::time_point::max()) failing_since = now;
    if (now - failing_since > std::chrono::duration<double>(options.retry_for_s)) {
      return ExitForStatus(st, options.server.server);
    }
    std::fprintf(stderr, "accelpos stream: connection lost (%s); resuming within %lld ms\n",
                 st.error_message().c_str(), static_cast<long long>(backoff.count()));
    WaitToRetry(channel.get(), backoff);
    backoff = std::min(backoff * 2, std::chrono::milliseconds(2000));
    close_sent = false;  // a close the server never answered is sent again after the resume
  }
  std::lock_guard<std::mutex> lock(state.mu);
  const bool have_result = PrintFinalResults(state.closed, "stream");
  if (!options.json) {
    std::printf("session %s closed after %llu batches, %d rejected\n",
                state.closed.session_id().c_str(),
                static_cast<unsigned long long>(state.closed.applied_seq()), state.rejected);
  }
  if (!have_result || state.rejected > 0) return kExitFailed;
  return exit_code;
}

ACCELPOS_REGISTER_COMMAND(stream, [](CLI::App& app) -> std::function<int()> {
  auto options = std::make_shared<StreamOptions>();
  auto* cmd = app.add_subcommand(
      "stream", "Stream a recording into a server session like a sensor gateway, paced in time");
  cmd->footer(
      "Example: accelpos stream out/thesis/recording.csv --sensor-set demo --speed 20 "
      "--calibration out/thesis/calibration_perturbed.json --create-sensor-set\n"
      "         my-gateway | accelpos stream - --sensor-set rig-7 --speed max");
  cmd->add_option("recording", options->recording,
                  "recording CSV (formats.md); - reads it from stdin as a gateway pipes it in")
      ->required();
  cmd->add_option("--sensor-set", options->sensor_set, "sensor set id")->required();
  AddConnectionFlags(cmd, &options->server);
  cmd->add_option("--calibration", options->calibration,
                  "calibration JSON to use instead of the sensor set's stored one");
  cmd->add_option("--speed", options->speed, "1 = real time, N = N times faster, max")
      ->capture_default_str();
  cmd->add_option("--engine", options->engines, "rls, ekf-aug, ekf, analytic (repeatable)");
  cmd->add_option("--batch", options->batch_samples, "samples per batch")->capture_default_str();
  cmd->add_option("--estimate-every", options->estimate_every, "samples between estimates")
      ->capture_default_str();
  cmd->add_flag("--create-sensor-set", options->create_sensor_set,
                "create the sensor set when the server does not know it (development)");
  cmd->add_option("--retry-for", options->retry_for_s,
                  "seconds to keep reconnecting (then resuming the session) after a failure")
      ->capture_default_str();
  cmd->add_flag("--json", options->json, "one JSON object per line; the last line the result");
  return [options] { return RunStream(*options); };
});

}  // namespace
}  // namespace accelpos::cli
