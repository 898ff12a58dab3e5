// The networked `accelpos calib` commands over CalibrationService (calibration.proto):
//   calib get      --sensor-set ID [--component C [--version N]] [--as-of T] [--out FILE]
//   calib list     --sensor-set ID [--as-of T] [--proposed]
//   calib history  --sensor-set ID [--component C]
//   calib put      [FILE] --sensor-set ID | --component C --value JSON [--sigma JSON]
//   calib accept   COMPONENT VERSION --sensor-set ID
//   calib pin      COMPONENT VERSION --sensor-set ID | COMPONENT --unpin
//   calib compute  KIND RECORDING --store --sensor-set ID
// They extend the `calib` registration of cmd_calib.cc (calib_command.h). With --json every
// command prints one JSON object per line, the last line the result.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "accelpos/v1/calibration.grpc.pb.h"
#include "client/calib_command.h"
#include "client/net_common.h"
#include "core/calibration/compute.h"
#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;
using Json = nlohmann::ordered_json;

// Recording bytes per Compute message (the server accepts up to 4 MiB per message).
constexpr std::size_t kChunkBytes = std::size_t{1} << 20;

struct CalibNetOptions {
  ServerFlags server;
  std::string sensor_set;
  std::string component;
  int version = 0;
  std::string as_of;
  std::string out;
  std::string file;
  std::string value_json;
  std::string sigma_json;
  bool proposed = false;
  bool unpin = false;
  bool store = false;
  bool json = false;
};

// JSON text from the server; a text that does not parse is kept as a string.
Json ParseOrString(const std::string& text) {
  if (text.empty()) return nullptr;
  Json j = Json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return text;
  return j;
}

const char* StatusName(v1::CalibrationStatus s) {
  switch (s) {
    case v1::CALIBRATION_STATUS_PROPOSED:
      return "proposed";
    case v1::CALIBRATION_STATUS_ACCEPTED:
      return "accepted";
    default:
      return "unknown";
  }
}

Json VersionJson(const v1::CalibrationComponentVersion& v) {
  Json j = {{"sensor_set", v.sensor_set()},
            {"component", v.component()},
            {"version", v.version()},
            {"status", StatusName(v.status())},
            {"value", ParseOrString(v.value_json())},
            {"sigma", ParseOrString(v.sigma_json())}};
  if (v.has_provenance()) {
    const auto& p = v.provenance();
    Json pj = {{"method", p.method()},
               {"recording_sha256", p.recording_sha256()},
               {"samples", p.samples()},
               {"created_at", p.created_at()},
               {"by", p.by()}};
    if (p.has_spread()) pj["spread"] = p.spread();
    if (!p.details_json().empty()) pj["details"] = ParseOrString(p.details_json());
    j["provenance"] = pj;
  } else {
    j["provenance"] = nullptr;
  }
  j["recording_file"] = v.recording_file();
  j["session_id"] = v.session_id();
  j["created_by"] = v.created_by();
  j["created_at"] = v.created_at();
  j["accepted_at"] = v.accepted_at().empty() ? Json(nullptr) : Json(v.accepted_at());
  j["accepted_by"] = v.accepted_by();
  return j;
}

void PrintLine(const Json& j) { std::printf("%s\n", j.dump().c_str()); }

std::string Compact(const std::string& json_text) {
  const Json j = ParseOrString(json_text);
  return j.is_string() ? j.get<std::string>() : j.dump();
}

std::string ProvenanceLine(const v1::CalibrationComponentVersion& v) {
  if (!v.has_provenance()) return v.recording_file().empty() ? "no provenance" : v.recording_file();
  const auto& p = v.provenance();
  std::string s = p.method().empty() ? "method ?" : p.method();
  if (p.samples() > 0) s += fmt::format(", {} samples", p.samples());
  if (p.has_spread()) s += fmt::format(", spread {:g}", p.spread());
  if (!p.recording_sha256().empty()) s += ", sha256 " + p.recording_sha256().substr(0, 12);
  if (!v.recording_file().empty()) s += ", " + v.recording_file();
  if (!p.by().empty()) s += ", by " + p.by();
  return s;
}

void PrintVersionHuman(const v1::CalibrationComponentVersion& v) {
  std::printf("%-22s v%-3d %-8s %s\n", v.component().c_str(), v.version(), StatusName(v.status()),
              Compact(v.value_json()).c_str());
  if (!v.sigma_json().empty()) std::printf("%28s sigma %s\n", "", Compact(v.sigma_json()).c_str());
  std::printf("%28s created %s%s; %s\n", "", v.created_at().c_str(),
              v.accepted_at().empty() ? "" : (", accepted " + v.accepted_at()).c_str(),
              ProvenanceLine(v).c_str());
}

// Numeric leaves that differ between two values of one component ("bias[1]": from, to).
void DiffNumbers(const Json& before, const Json& after, const std::string& path, Json* out) {
  if (before.is_number() && after.is_number()) {
    const double a = before.get<double>(), b = after.get<double>();
    if (a != b) (*out)[path] = {{"from", a}, {"to", b}, {"change", b - a}};
    return;
  }
  if (before.is_object() && after.is_object()) {
    for (auto it = after.begin(); it != after.end(); ++it) {
      const std::string key = path.empty() ? it.key() : path + "." + it.key();
      if (before.contains(it.key())) {
        DiffNumbers(before.at(it.key()), it.value(), key, out);
      } else {
        (*out)[key] = {{"from", nullptr}, {"to", it.value()}};
      }
    }
    for (auto it = before.begin(); it != before.end(); ++it) {
      if (!after.contains(it.key())) {
        (*out)[path.empty() ? it.key() : path + "." + it.key()] = {{"from", it.value()},
                                                                   {"to", nullptr}};
      }
    }
    return;
  }
  if (before.is_array() && after.is_array() && before.size() == after.size()) {
    for (std::size_t i = 0; i < after.size(); ++i) {
      DiffNumbers(before.at(i), after.at(i), fmt::format("{}[{}]", path, i), out);
    }
    return;
  }
  if (before != after) (*out)[path.empty() ? "value" : path] = {{"from", before}, {"to", after}};
}

bool ReadText(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream ss;
  ss << in.rdbuf();
  *out = ss.str();
  return static_cast<bool>(in) || in.eof();
}

int Usage(const std::string& command, const std::string& message) {
  std::fprintf(stderr, "accelpos calib %s: %s\n", command.c_str(), message.c_str());
  return kExitUsage;
}

std::unique_ptr<v1::CalibrationService::Stub> Stub(const ServerFlags& flags) {
  return v1::CalibrationService::NewStub(MakeChannel(flags));
}

int RunGet(const CalibNetOptions& o) {
  if (o.version > 0 && o.component.empty()) return Usage("get", "--version needs --component");
  v1::GetCalibrationRequest request;
  request.set_sensor_set(o.sensor_set);
  request.set_component(o.component);
  request.set_version(o.version);
  request.set_as_of(o.as_of);
  v1::GetCalibrationResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->Get(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib get", o.server, st);
  if (!o.out.empty()) {
    if (response.calibration_json().empty()) {
      return Usage("get", "--out writes a whole calibration (leave out --component)");
    }
    auto calibration = ParseCalibrationJson(response.calibration_json());
    if (!calibration.ok()) {
      std::fprintf(stderr, "accelpos calib get: the server's calibration: %s\n",
                   calibration.status().message().c_str());
      return kExitFailed;
    }
    if (Status s = WriteCalibrationFile(o.out, *calibration); !s.ok()) {
      std::fprintf(stderr, "accelpos calib get: %s: %s\n", o.out.c_str(), s.message().c_str());
      return kExitFailed;
    }
  }
  if (o.json) {
    for (const auto& v : response.versions()) PrintLine(VersionJson(v));
    if (!response.calibration_json().empty()) {
      PrintLine(ParseOrString(response.calibration_json()));
    }
    return kExitOk;
  }
  for (const auto& v : response.versions()) PrintVersionHuman(v);
  if (!response.calibration_json().empty()) {
    if (o.out.empty()) {
      std::printf("%s\n", response.calibration_json().c_str());
    } else {
      std::printf("wrote %s (%d components)\n", o.out.c_str(), response.versions_size());
    }
  }
  return kExitOk;
}

int RunList(const CalibNetOptions& o) {
  v1::ListCalibrationsRequest request;
  request.set_sensor_set(o.sensor_set);
  request.set_as_of(o.as_of);
  request.set_include_proposed(o.proposed);
  v1::ListCalibrationsResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->List(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib list", o.server, st);
  if (o.json) {
    Json result = {
        {"sensor_set", o.sensor_set}, {"in_force", Json::array()}, {"proposed", Json::array()}};
    for (const auto& v : response.in_force()) {
      Json j = VersionJson(v);
      j["in_force"] = true;
      PrintLine(j);
      result["in_force"].push_back(j);
    }
    for (const auto& v : response.proposed()) {
      Json j = VersionJson(v);
      j["in_force"] = false;
      PrintLine(j);
      result["proposed"].push_back(j);
    }
    PrintLine(result);
    return kExitOk;
  }
  if (response.in_force_size() == 0) std::printf("no calibration in force\n");
  for (const auto& v : response.in_force()) PrintVersionHuman(v);
  if (response.proposed_size() > 0) std::printf("proposed, awaiting accept:\n");
  for (const auto& v : response.proposed()) PrintVersionHuman(v);
  return kExitOk;
}

int RunHistory(const CalibNetOptions& o) {
  v1::CalibrationHistoryRequest request;
  request.set_sensor_set(o.sensor_set);
  request.set_component(o.component);
  v1::CalibrationHistoryResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->History(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib history", o.server, st);
  // Versions come by component then version: each one is compared with the one before it.
  Json history = Json::array();
  std::map<std::string, Json> previous;
  std::string current_component;
  for (const auto& v : response.versions()) {
    Json j = VersionJson(v);
    Json changes = Json::object();
    if (const auto it = previous.find(v.component()); it != previous.end()) {
      DiffNumbers(it->second, j["value"], "", &changes);
    }
    j["changes"] = changes;
    previous[v.component()] = j["value"];
    if (o.json) {
      PrintLine(j);
    } else {
      if (v.component() != current_component) {
        current_component = v.component();
        std::printf("%s\n", current_component.c_str());
      }
      std::printf("  v%-3d %-8s created %s%s\n", v.version(), StatusName(v.status()),
                  v.created_at().c_str(),
                  v.accepted_at().empty() ? "" : (", accepted " + v.accepted_at()).c_str());
      std::printf("       value %s\n", Compact(v.value_json()).c_str());
      if (!v.sigma_json().empty()) {
        std::printf("       sigma %s\n", Compact(v.sigma_json()).c_str());
      }
      for (auto it = changes.begin(); it != changes.end(); ++it) {
        const Json& c = it.value();
        if (c.contains("change")) {
          std::printf("       %s: %.9g -> %.9g (%+.3g)\n", it.key().c_str(),
                      c["from"].get<double>(), c["to"].get<double>(), c["change"].get<double>());
        } else {
          std::printf("       %s: %s -> %s\n", it.key().c_str(), c["from"].dump().c_str(),
                      c["to"].dump().c_str());
        }
      }
      std::printf("       %s\n", ProvenanceLine(v).c_str());
    }
    history.push_back(std::move(j));
  }
  if (o.json) {
    PrintLine(Json{{"sensor_set", o.sensor_set}, {"history", history}});
  } else if (response.versions_size() == 0) {
    std::printf("no versions stored\n");
  }
  return kExitOk;
}

int PrintVersions(
    const CalibNetOptions& o,
    const google::protobuf::RepeatedPtrField<v1::CalibrationComponentVersion>& versions,
    const std::string& verb) {
  Json all = Json::array();
  for (const auto& v : versions) {
    Json j = VersionJson(v);
    if (o.json) {
      PrintLine(j);
    } else {
      std::printf("%s ", verb.c_str());
      PrintVersionHuman(v);
    }
    all.push_back(std::move(j));
  }
  if (o.json) PrintLine(Json{{"sensor_set", o.sensor_set}, {"versions", all}});
  return kExitOk;
}

int RunPut(const CalibNetOptions& o) {
  v1::PutCalibrationRequest request;
  request.set_sensor_set(o.sensor_set);
  if (!o.file.empty()) {
    if (!o.component.empty() || !o.value_json.empty()) {
      return Usage("put", "give FILE or --component with --value, not both");
    }
    std::string text;
    if (!ReadText(o.file, &text)) {
      std::fprintf(stderr, "accelpos calib put: cannot read %s\n", o.file.c_str());
      return kExitFailed;
    }
    // Nothing is sent for a file that does not parse.
    if (auto parsed = ParseCalibrationJson(text); !parsed.ok()) {
      std::fprintf(stderr, "accelpos calib put: %s: %s\n", o.file.c_str(),
                   parsed.status().message().c_str());
      return kExitFailed;
    }
    request.set_calibration_json(text);
    request.set_recording_file("");
  } else {
    if (o.component.empty() || o.value_json.empty()) {
      return Usage("put", "give a calibration FILE, or --component C --value JSON");
    }
    for (const auto* text : {&o.value_json, &o.sigma_json}) {
      if (!text->empty() && Json::parse(*text, nullptr, false).is_discarded()) {
        return Usage("put", (text == &o.value_json ? "--value" : "--sigma") +
                                std::string(": not valid JSON: ") + *text);
      }
    }
    v1::ComponentValue* c = request.mutable_component();
    c->set_component(o.component);
    c->set_value_json(o.value_json);
    c->set_sigma_json(o.sigma_json);
  }
  v1::PutCalibrationResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->Put(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib put", o.server, st);
  return PrintVersions(o, response.versions(), "stored");
}

int RunAccept(const CalibNetOptions& o) {
  v1::AcceptCalibrationRequest request;
  request.set_sensor_set(o.sensor_set);
  request.set_component(o.component);
  request.set_version(o.version);
  v1::AcceptCalibrationResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->Accept(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib accept", o.server, st);
  if (o.json) {
    PrintLine(VersionJson(response.version()));
  } else {
    std::printf("accepted ");
    PrintVersionHuman(response.version());
  }
  return kExitOk;
}

int RunPin(const CalibNetOptions& o) {
  if (!o.unpin && o.version < 1) return Usage("pin", "give VERSION (>= 1), or --unpin");
  v1::PinCalibrationRequest request;
  request.set_sensor_set(o.sensor_set);
  request.set_component(o.component);
  request.set_version(o.version);
  request.set_unpin(o.unpin);
  v1::PinCalibrationResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st = Stub(o.server)->Pin(&context, request, &response);
  if (!st.ok()) return ExitForStatus("calib pin", o.server, st);
  if (o.json) {
    PrintLine(Json{
        {"sensor_set", o.sensor_set},
        {"component", o.component},
        {"pinned", !o.unpin},
        {"in_force", response.has_in_force() ? VersionJson(response.in_force()) : Json(nullptr)}});
  } else if (response.has_in_force()) {
    std::printf("%s; in force: ", o.unpin ? "unpinned" : "pinned");
    PrintVersionHuman(response.in_force());
  } else {
    std::printf("%s; no version in force\n", o.unpin ? "unpinned" : "pinned");
  }
  return kExitOk;
}

v1::Units UnitsToProto(RawUnits u) {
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

int RunComputeStore(const CalibNetOptions& o, const CalibComputeArgs& args,
                    const CLI::App& compute) {
  if (o.sensor_set.empty()) return Usage("compute", "--store needs --sensor-set ID");
  if (auto kind = calibration::ParseCalibrationKind(args.kind); !kind.ok()) {
    return Usage("compute", kind.status().message());
  }
  if (!args.out.empty() || !args.calibration.empty()) {
    return Usage("compute",
                 "--store computes on the server from its calibration in force: "
                 "--out and --calibration do not apply");
  }
  v1::ComputeCalibrationMessage first;
  {
    // Nothing is sent for a file that does not parse (read through once, constant memory).
    auto reader = RecordingCsvReader::Open(args.recording);
    Status parsed = reader.status();
    Sample sample;
    while (parsed.ok()) {
      auto more = reader->Next(&sample);
      parsed = more.status();
      if (!more.ok() || !*more) break;
    }
    if (!parsed.ok()) {
      std::fprintf(stderr, "accelpos calib compute: %s\n", parsed.message().c_str());
      return kExitFailed;
    }
    v1::ComputeCalibrationStart* start = first.mutable_start();
    start->set_sensor_set(o.sensor_set);
    start->set_kind(args.kind);
    start->set_units(UnitsToProto(reader->header().units));
    start->set_recording_file(std::filesystem::path(args.recording).filename().string());
    if (compute.get_option("--adc-step")->count() > 0) start->set_adc_step(args.adc_step);
    if (compute.get_option("--gyro-saturation")->count() > 0) {
      start->set_gyro_saturation_raw(args.gyro_saturation);
    }
    if (compute.get_option("--sweep-window")->count() > 0) {
      start->set_sweep_window_s(args.sweep_window_s);
    }
  }

  std::ifstream in(args.recording, std::ios::binary);
  if (!in) {
    std::fprintf(stderr, "accelpos calib compute: cannot read %s\n", args.recording.c_str());
    return kExitFailed;
  }
  v1::ComputeCalibrationResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  auto writer = Stub(o.server)->Compute(&context, &response);
  bool open = writer->Write(first);
  std::string buffer(kChunkBytes, '\0');
  while (open && in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    const std::streamsize n = in.gcount();
    if (n <= 0) break;
    v1::ComputeCalibrationMessage chunk;
    chunk.set_csv_chunk(buffer.data(), static_cast<std::size_t>(n));
    open = writer->Write(chunk);
  }
  if (open) writer->WritesDone();
  const grpc::Status st = writer->Finish();
  if (!st.ok()) return ExitForStatus("calib compute", o.server, st);

  Json proposed = Json::array();
  for (const auto& v : response.proposed()) {
    Json j = VersionJson(v);
    if (args.json) {
      PrintLine(j);
    } else {
      std::printf("proposed ");
      PrintVersionHuman(v);
    }
    proposed.push_back(std::move(j));
  }
  Json allan = Json::array();
  for (const auto& p : response.allan()) {
    allan.push_back({{"tau_s", p.tau_s()}, {"adev", p.adev()}, {"error", p.error()}});
  }
  if (args.json) {
    PrintLine(Json{{"sensor_set", o.sensor_set},
                   {"kind", args.kind},
                   {"samples", response.samples()},
                   {"recording_sha256", response.recording_sha256()},
                   {"proposed", proposed},
                   {"allan", allan},
                   {"report", ParseOrString(response.report_json())}});
  } else {
    std::printf("%s: %lld samples (sha256 %s); %d proposed version(s)\n", args.kind.c_str(),
                static_cast<long long>(response.samples()),
                response.recording_sha256().substr(0, 12).c_str(), response.proposed_size());
    for (const auto& v : response.proposed()) {
      std::printf("  accept with: accelpos calib accept %s %d --sensor-set %s\n",
                  v.component().c_str(), v.version(), o.sensor_set.c_str());
    }
  }
  return kExitOk;
}

void AddCommon(CLI::App* cmd, CalibNetOptions* o) {
  AddServerFlags(cmd, &o->server);
  cmd->add_option("--sensor-set", o->sensor_set, "the sensor set's id")->required();
  cmd->add_flag("--json", o->json, "one JSON object per line, the last line the result");
}

const CalibExtensionRegistrar kNetCalib([](CLI::App& calib, CLI::App& compute,
                                           const std::shared_ptr<const CalibComputeArgs>& args)
                                            -> std::function<std::optional<int>()> {
  auto o = std::make_shared<CalibNetOptions>();

  auto* get = calib.add_subcommand("get", "The calibration in force, at a time, or one version");
  AddCommon(get, o.get());
  get->add_option("--component", o->component, "one component, e.g. gyro.offset");
  get->add_option("--version", o->version, "a stored version of --component (default: in force)")
      ->check(CLI::NonNegativeNumber);
  get->add_option("--as-of", o->as_of, "what was in force then, YYYY-MM-DDTHH:MM:SS[.ffffff]Z");
  get->add_option("--out", o->out, "write the whole calibration to this JSON file");
  get->footer("Example: accelpos calib get --sensor-set pendulum-1 --out cal.json");

  auto* list = calib.add_subcommand("list", "The version of each component in force");
  AddCommon(list, o.get());
  list->add_option("--as-of", o->as_of, "what was in force then (RFC 3339 UTC)");
  list->add_flag("--proposed", o->proposed, "also the proposed versions awaiting accept");
  list->footer("Example: accelpos calib list --sensor-set pendulum-1 --proposed");

  auto* history = calib.add_subcommand(
      "history", "Every version: how each value changed over time, with provenance");
  AddCommon(history, o.get());
  history->add_option("--component", o->component, "one component (default: all)");
  history->footer(
      "Example: accelpos calib history --sensor-set pendulum-1 --component gyro.offset");

  auto* put = calib.add_subcommand(
      "put", "Store values as new accepted versions (a whole calibration file or one component)");
  AddCommon(put, o.get());
  put->add_option("FILE", o->file, "calibration JSON (formats.md)");
  put->add_option("--component", o->component, "one component, e.g. accel.a2.bias");
  put->add_option("--value", o->value_json, "its value, JSON in the formats.md shape");
  put->add_option("--sigma", o->sigma_json, "its standard uncertainty, JSON (same shape)");
  put->footer(
      "Examples: accelpos calib put cal.json --sensor-set pendulum-1\n"
      "          accelpos calib put --sensor-set pendulum-1 --component gyro.offset "
      "--value '{\"offset\": 2.40733}'");

  auto* accept = calib.add_subcommand("accept", "Make a proposed version current");
  AddCommon(accept, o.get());
  accept->add_option("COMPONENT", o->component, "e.g. gyro.offset")->required();
  accept->add_option("VERSION", o->version, "the proposed version")->required();
  accept->footer("Example: accelpos calib accept gyro.offset 3 --sensor-set pendulum-1");

  auto* pin = calib.add_subcommand("pin", "Freeze a component at an accepted version");
  AddCommon(pin, o.get());
  pin->add_option("COMPONENT", o->component, "e.g. gyro.offset")->required();
  pin->add_option("VERSION", o->version, "the accepted version to keep in force");
  pin->add_flag("--unpin", o->unpin, "remove the pin (the newest accepted version is in force)");
  pin->footer("Example: accelpos calib pin gyro.offset 2 --sensor-set pendulum-1");

  // compute --store: stream the recording to CalibrationService.Compute instead.
  auto compute_flags = std::make_shared<CalibNetOptions>();
  CLI::App* compute_cmd = &compute;
  compute.add_flag("--store", compute_flags->store,
                   "compute on the server (CalibrationService.Compute), store a proposed version");
  compute.add_option("--sensor-set", compute_flags->sensor_set, "with --store: the sensor set");
  compute_flags->server.timeout_s = 600.0;  // uploading and computing a long recording
  AddServerFlags(&compute, &compute_flags->server);
  compute.footer(compute.get_footer() +
                 "\n         accelpos calib compute gyro-offset static.csv --store --sensor-set "
                 "pendulum-1");

  return [=]() -> std::optional<int> {
    if (get->parsed()) return RunGet(*o);
    if (list->parsed()) return RunList(*o);
    if (history->parsed()) return RunHistory(*o);
    if (put->parsed()) return RunPut(*o);
    if (accept->parsed()) return RunAccept(*o);
    if (pin->parsed()) return RunPin(*o);
    if (compute_cmd->parsed()) {
      if (compute_flags->store) return RunComputeStore(*compute_flags, *args, *compute_cmd);
      if (!compute_flags->sensor_set.empty()) {
        return Usage("compute", "--sensor-set applies with --store only");
      }
    }
    return std::nullopt;
  };
});

}  // namespace
}  // namespace accelpos::cli
