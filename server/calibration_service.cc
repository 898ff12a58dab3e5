#include "server/calibration_service.h"

#include <exception>
#include <map>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "core/calibration/compute.h"
#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"
#include "core/io/sha256.h"
#include "server/authorized_unary.h"
#include "server/grpc_status.h"
#include "server/log.h"
#include "server/time_fields.h"
#include "storage/calibration_components.h"

namespace accelpos::server {

namespace v1 = accelpos::v1;
using storage::CalibrationVersion;

namespace {

constexpr const char* kComputeBy = "CalibrationService.Compute";

// JSON text of a request field; an empty text is null when allow_empty. Messages name the
// field and say where the text stops parsing.
Result<nlohmann::json> ParseJsonField(const std::string& text, const std::string& field,
                                      bool allow_empty) {
  if (text.empty()) {
    if (allow_empty) return nlohmann::json();
    return InvalidArgument(field + ": required (JSON text)");
  }
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    return InvalidArgument(field + ": not valid JSON (" + e.what() + ")");
  }
}

Status RequireSensorSet(const std::string& id, const std::string& field = "sensor_set") {
  if (id.empty()) return InvalidArgument(field + ": required");
  return Status::Ok();
}

Status RequireKnownComponent(const std::string& component, const std::string& field) {
  if (component.empty()) return InvalidArgument(field + ": required");
  if (!storage::IsKnownComponent(component)) {
    return InvalidArgument(field + ": unknown component '" + component +
                           "' (formats.md: gyro.offset, gyro.sensitivity, gyro.noise_model, "
                           "gyro.filter, accel.<k>.bias, accel.<k>.sensitivity, "
                           "accel.<k>.alignment with k = a1..a8)");
  }
  return Status::Ok();
}

// Empty: kEndOfTime (now).
Result<storage::TimeUs> ParseAsOf(const std::string& text) {
  return ParseTimeField(text, "as_of", storage::kEndOfTime);
}

v1::CalibrationProvenance ProvenanceToProto(const Provenance& p) {
  v1::CalibrationProvenance out;
  out.set_method(p.method);
  out.set_recording_sha256(p.recording_sha256);
  out.set_samples(p.samples);
  if (p.spread) out.set_spread(*p.spread);
  out.set_created_at(p.created_at);
  out.set_by(p.by);
  if (!p.details.is_null() && !(p.details.is_object() && p.details.empty())) {
    out.set_details_json(p.details.dump());
  }
  return out;
}

Result<Provenance> ProvenanceFromProto(const v1::CalibrationProvenance& p,
                                       const std::string& field) {
  Provenance out;
  out.method = p.method();
  out.recording_sha256 = p.recording_sha256();
  out.samples = p.samples();
  if (p.has_spread()) out.spread = p.spread();
  out.created_at = p.created_at();
  out.by = p.by();
  ACCELPOS_ASSIGN_OR_RETURN(out.details,
                            ParseJsonField(p.details_json(), field + ".details_json", true));
  if (out.details.is_null()) out.details = nlohmann::json::object();
  if (!out.details.is_object()) {
    return InvalidArgument(field + ".details_json: must be a JSON object");
  }
  return out;
}

Result<RawUnits> RawUnitsFromProto(v1::Units u, const std::string& field) {
  switch (u) {
    case v1::UNITS_VOLTS:
      return RawUnits::kVolts;
    case v1::UNITS_COUNTS:
      return RawUnits::kCounts;
    case v1::UNITS_SI:
      return RawUnits::kSi;
    default:
      return InvalidArgument(field + ": must be VOLTS, COUNTS or SI");
  }
}

// The first-message checks of Compute (before any byte is accepted).
Status ValidateComputeStart(storage::Store* store, const v1::ComputeCalibrationStart& start) {
  ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(start.sensor_set(), "start.sensor_set"));
  auto kind = calibration::ParseCalibrationKind(start.kind());
  if (!kind.ok()) return InvalidArgument("start.kind: " + kind.status().message());
  ACCELPOS_ASSIGN_OR_RETURN(const RawUnits units, RawUnitsFromProto(start.units(), "start.units"));
  if (start.has_adc_step() && !(start.adc_step() >= 0.0)) {
    return InvalidArgument("start.adc_step: must be >= 0");
  }
  if (start.has_gyro_saturation_raw() && !(start.gyro_saturation_raw() > 0.0)) {
    return InvalidArgument("start.gyro_saturation_raw: must be > 0");
  }
  if (start.has_sweep_window_s() && !(start.sweep_window_s() > 0.0)) {
    return InvalidArgument("start.sweep_window_s: must be > 0");
  }
  ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet set, store->GetSensorSet(start.sensor_set()));
  if (set.raw_units != units) {
    return InvalidArgument(fmt::format("start.units: {} but sensor set '{}' is {}",
                                       RawUnitsName(units), set.id, RawUnitsName(set.raw_units)));
  }
  return Status::Ok();
}

// formats.md's plausibility rules (ValidateCalibration) for one component: it is merged into
// the calibration in force (or, with none, a neutral start: core's defaults, the SI identity
// for si) and the result is checked. A start that fails the rules by itself cannot tell which
// part is wrong, so then only the store's shape check applies.
Status CheckPlausible(storage::Store* store, const CalibrationVersion& v) {
  ACCELPOS_ASSIGN_OR_RETURN(const storage::SensorSet set, store->GetSensorSet(v.sensor_set));
  Calibration base;
  auto current = store->CurrentCalibration(v.sensor_set);
  if (current.ok()) {
    base = std::move(current).value();
  } else if (current.status().code() != StatusCode::kNotFound) {
    return current.status();
  } else if (set.raw_units == RawUnits::kSi) {
    base = Calibration::IdentitySi(kMaxAccelerometers, set.gravity_mps2);
  }
  base.sensor_set = set.id;
  base.raw_units = set.raw_units;
  base.gravity_mps2 = set.gravity_mps2;
  if (!ValidateCalibration(base).ok()) return Status::Ok();
  auto merged = storage::MergeComponents(base, {{v.component, v.value, v.sigma, v.provenance}});
  if (!merged.ok()) return InvalidArgument("component.value_json: " + merged.status().message());
  if (Status st = ValidateCalibration(*merged); !st.ok()) {
    return InvalidArgument("component.value_json: implausible value: " + st.message());
  }
  return Status::Ok();
}

class ComputeReactor final : public grpc::ServerReadReactor<v1::ComputeCalibrationMessage> {
 public:
  // `principal`: Authorize's answer for this call; a refusal finishes the call at once.
  ComputeReactor(CalibrationServiceImpl* service, v1::ComputeCalibrationResponse* response,
                 const Result<Principal>& principal)
      : service_(service), response_(response) {
    if (!principal.ok()) {
      Finish(ToGrpcStatus(principal.status()));
      return;
    }
    created_by_ = principal->Name();
    StartRead(&message_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client half-closed (or the call ended)
      if (!started_) {
        Finish(ToGrpcStatus(InvalidArgument("Compute: the stream ended before a start message")));
        return;
      }
      Launch();
      return;
    }
    ++messages_;
    if (!started_) {
      if (!message_.has_start()) {
        Finish(ToGrpcStatus(InvalidArgument("message 1: must be start (sensor set, kind, units)")));
        return;
      }
      Status st;
      try {
        st = ValidateComputeStart(service_->store(), message_.start());
      } catch (const std::exception& e) {
        st = Internal(std::string("Compute: ") + e.what());
      }
      if (!st.ok()) {
        Finish(ToGrpcStatus(st));
        return;
      }
      start_ = message_.start();
      started_ = true;
    } else {
      if (!message_.has_csv_chunk()) {
        Finish(ToGrpcStatus(InvalidArgument(
            fmt::format("message {}: only csv_chunk may follow start", messages_))));
        return;
      }
      if (csv_.size() + message_.csv_chunk().size() > service_->limits().max_recording_bytes) {
        Finish(ToGrpcStatus(ResourceExhausted(
            fmt::format("recording: more than {} bytes (the server's max_recording_bytes)",
                        service_->limits().max_recording_bytes))));
        return;
      }
      csv_.append(message_.csv_chunk());
    }
    StartRead(&message_);
  }

  void OnDone() override { delete this; }

 private:
  // The procedure can take seconds: run it on its own thread, not on a gRPC callback thread.
  void Launch() {
    if (!service_->BeginCompute()) {
      Finish(ToGrpcStatus(
          ResourceExhausted(fmt::format("Compute: {} procedures are running already; retry later",
                                        service_->limits().max_concurrent_computes))));
      return;
    }
    std::thread([this] {
      Status status;
      try {
        auto out = ComputeAndPropose(service_->store(), start_, csv_, created_by_);
        if (out.ok()) {
          *response_ = std::move(out).value();
        } else {
          status = out.status();
        }
      } catch (const std::exception& e) {
        LogError("unexpected exception",
                 {{"rpc", "CalibrationService.Compute"}, {"what", e.what()}});
        status = Internal(std::string("Compute: ") + e.what());
      }
      CalibrationServiceImpl* service = service_;
      Finish(ToGrpcStatus(status));  // `this` may be deleted from here on
      service->EndCompute();
    }).detach();
  }

  CalibrationServiceImpl* service_;
  v1::ComputeCalibrationResponse* response_;
  v1::ComputeCalibrationMessage message_;
  v1::ComputeCalibrationStart start_;
  std::string csv_;
  std::string created_by_;  // the authenticated principal (stored as created_by)
  bool started_ = false;
  int messages_ = 0;
};

}  // namespace

v1::CalibrationComponentVersion VersionToProto(const CalibrationVersion& v) {
  v1::CalibrationComponentVersion out;
  out.set_sensor_set(v.sensor_set);
  out.set_component(v.component);
  out.set_version(v.version);
  out.set_status(v.status == storage::CalibrationStatus::kAccepted
                     ? v1::CALIBRATION_STATUS_ACCEPTED
                     : v1::CALIBRATION_STATUS_PROPOSED);
  out.set_value_json(v.value.dump());
  if (!v.sigma.is_null()) out.set_sigma_json(v.sigma.dump());
  if (v.provenance) *out.mutable_provenance() = ProvenanceToProto(*v.provenance);
  out.set_recording_file(v.recording_file);
  out.set_session_id(v.session_id);
  out.set_created_by(v.created_by);
  out.set_created_at(storage::FormatTimeUtc(v.created_at_us));
  if (v.accepted_at_us) out.set_accepted_at(storage::FormatTimeUtc(*v.accepted_at_us));
  out.set_accepted_by(v.accepted_by);
  return out;
}

Result<v1::ComputeCalibrationResponse> ComputeAndPropose(storage::Store* store,
                                                         const v1::ComputeCalibrationStart& start,
                                                         const std::string& csv,
                                                         const std::string& created_by) {
  ACCELPOS_RETURN_IF_ERROR(ValidateComputeStart(store, start));
  ACCELPOS_ASSIGN_OR_RETURN(const calibration::CalibrationKind kind,
                            calibration::ParseCalibrationKind(start.kind()));
  ACCELPOS_ASSIGN_OR_RETURN(const RawUnits units, RawUnitsFromProto(start.units(), "start.units"));
  if (csv.empty()) return InvalidArgument("recording: no CSV bytes were sent");
  auto parsed = ParseRecordingCsv(csv);
  if (!parsed.ok()) {
    return Status(parsed.status().code(), "recording: " + parsed.status().message());
  }
  Recording recording = std::move(parsed).value();
  bool units_in_file = false;
  for (const auto& [key, value] : recording.header.metadata) units_in_file |= key == "units";
  if (units_in_file && recording.header.units != units) {
    return InvalidArgument(fmt::format("recording: '# units: {}' but start.units is {}",
                                       RawUnitsName(recording.header.units), RawUnitsName(units)));
  }
  recording.header.units = units;

  // The procedure starts from the calibration in force (proposed versions are not in force).
  std::optional<Calibration> existing;
  auto current = store->CurrentCalibration(start.sensor_set());
  if (current.ok()) {
    existing = std::move(current).value();
  } else if (current.status().code() != StatusCode::kNotFound) {
    return current.status();
  }

  calibration::ComputeOptions options;
  options.recording_sha256 = Sha256Hex(csv);
  options.by = kComputeBy;
  options.created_at = calibration::NowIso8601Utc();
  if (start.has_adc_step()) options.adc_step = start.adc_step();
  if (start.has_gyro_saturation_raw()) options.gyro_saturation_raw = start.gyro_saturation_raw();
  if (start.has_sweep_window_s()) options.sweep_window_s = start.sweep_window_s();
  auto outcome = calibration::ComputeCalibrationComponent(kind, recording, existing, options);
  if (!outcome.ok()) {
    // core says "not implemented yet" with kUnavailable; over gRPC that would read as "server
    // unreachable", so it travels as UNIMPLEMENTED.
    if (outcome.status().code() == StatusCode::kUnavailable) {
      return Status(StatusCode::kUnimplemented, outcome.status().message());
    }
    return outcome.status();
  }

  // The components this run produced carry its provenance (same recording, time and author).
  std::vector<storage::ComponentValue> produced;
  for (auto& c : storage::SplitIntoComponents(outcome->calibration)) {
    if (c.provenance && c.provenance->by == options.by &&
        c.provenance->created_at == options.created_at &&
        c.provenance->recording_sha256 == options.recording_sha256) {
      produced.push_back(std::move(c));
    }
  }
  if (produced.empty()) {
    return FailedPrecondition(start.kind() + ": the procedure produced no component");
  }

  v1::ComputeCalibrationResponse response;
  std::vector<CalibrationVersion> versions;
  for (const auto& c : produced) {
    CalibrationVersion v = storage::ProposedVersionOf(start.sensor_set(), c);
    v.recording_file = start.recording_file();
    v.created_by = created_by;
    versions.push_back(std::move(v));
  }
  // One transaction: a procedure's components (e.g. dual-position's biases and sensitivities)
  // are proposed together or not at all.
  ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> stored,
                            store->ProposeCalibrations(versions));
  for (const CalibrationVersion& v : stored) *response.add_proposed() = VersionToProto(v);
  response.set_report_json(outcome->report.dump());
  // The Allan curve when the procedure computed one (formats.md "Noise analysis" shape).
  const nlohmann::json* allan = nullptr;
  if (outcome->report.contains("allan") && outcome->report["allan"].is_array()) {
    allan = &outcome->report["allan"];
  }
  if (allan) {
    for (const auto& p : *allan) {
      if (!p.is_object() || !p.contains("tau_s") || !p.contains("adev")) continue;
      v1::AllanPoint* point = response.add_allan();
      point->set_tau_s(p.value("tau_s", 0.0));
      point->set_adev(p.value("adev", 0.0));
      point->set_error(p.value("error", 0.0));
    }
  }
  response.set_samples(static_cast<std::int64_t>(recording.samples.size()));
  response.set_recording_sha256(options.recording_sha256);
  return response;
}

CalibrationServiceImpl::~CalibrationServiceImpl() {
  std::unique_lock<std::mutex> lock(mu_);
  idle_.wait(lock, [this] { return computing_ == 0; });
}

bool CalibrationServiceImpl::BeginCompute() {
  std::lock_guard<std::mutex> lock(mu_);
  if (computing_ >= limits_.max_concurrent_computes) return false;
  ++computing_;
  return true;
}

void CalibrationServiceImpl::EndCompute() {
  std::lock_guard<std::mutex> lock(mu_);
  --computing_;
  idle_.notify_all();
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::Get(grpc::CallbackServerContext* context,
                                                      const v1::GetCalibrationRequest* request,
                                                      v1::GetCalibrationResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationGet, request->sensor_set(), [&]() -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        if (request->version() < 0) return InvalidArgument("version: must be >= 0");
        if (request->version() > 0 && request->component().empty()) {
          return InvalidArgument("component: required with version");
        }
        if (request->version() > 0 && !request->as_of().empty()) {
          return InvalidArgument("as_of: not with version (a version is the same at any time)");
        }
        if (!request->component().empty()) {
          ACCELPOS_RETURN_IF_ERROR(RequireKnownComponent(request->component(), "component"));
        }
        ACCELPOS_ASSIGN_OR_RETURN(const storage::TimeUs at_us, ParseAsOf(request->as_of()));
        if (request->version() > 0) {
          ACCELPOS_ASSIGN_OR_RETURN(
              const CalibrationVersion v,
              store_->GetCalibrationVersion(request->sensor_set(), request->component(),
                                            request->version()));
          *response->add_versions() = VersionToProto(v);
          return Status::Ok();
        }
        ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> versions,
                                  store_->VersionsInForce(request->sensor_set(), at_us));
        if (!request->component().empty()) {
          for (const auto& v : versions) {
            if (v.component == request->component()) {
              *response->add_versions() = VersionToProto(v);
              return Status::Ok();
            }
          }
          return NotFound("sensor set '" + request->sensor_set() + "' has no version of '" +
                          request->component() + "' in force" +
                          (request->as_of().empty() ? "" : " at " + request->as_of()));
        }
        ACCELPOS_ASSIGN_OR_RETURN(const Calibration calibration,
                                  store_->CalibrationAsOf(request->sensor_set(), at_us));
        response->set_calibration_json(CalibrationToJson(calibration));
        for (const auto& v : versions) *response->add_versions() = VersionToProto(v);
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::List(grpc::CallbackServerContext* context,
                                                       const v1::ListCalibrationsRequest* request,
                                                       v1::ListCalibrationsResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationList, request->sensor_set(), [&]() -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        ACCELPOS_ASSIGN_OR_RETURN(const storage::TimeUs at_us, ParseAsOf(request->as_of()));
        // VersionsInForce of an unknown set is empty: say NOT_FOUND instead.
        ACCELPOS_RETURN_IF_ERROR(store_->GetSensorSet(request->sensor_set()).status());
        ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> in_force,
                                  store_->VersionsInForce(request->sensor_set(), at_us));
        std::map<std::string, int> in_force_version;
        for (const auto& v : in_force) {
          in_force_version[v.component] = v.version;
          *response->add_in_force() = VersionToProto(v);
        }
        if (request->include_proposed()) {
          ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> all,
                                    store_->CalibrationHistory(request->sensor_set(), ""));
          for (const auto& v : all) {
            if (v.status != storage::CalibrationStatus::kProposed) continue;
            if (at_us != storage::kEndOfTime && v.created_at_us > at_us) continue;
            const auto it = in_force_version.find(v.component);
            if (it == in_force_version.end() || v.version > it->second) {
              *response->add_proposed() = VersionToProto(v);
            }
          }
        }
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::History(
    grpc::CallbackServerContext* context, const v1::CalibrationHistoryRequest* request,
    v1::CalibrationHistoryResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationHistory, request->sensor_set(), [&]() -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        if (!request->component().empty()) {
          ACCELPOS_RETURN_IF_ERROR(RequireKnownComponent(request->component(), "component"));
        }
        ACCELPOS_RETURN_IF_ERROR(store_->GetSensorSet(request->sensor_set()).status());
        ACCELPOS_ASSIGN_OR_RETURN(
            const std::vector<CalibrationVersion> versions,
            store_->CalibrationHistory(request->sensor_set(), request->component()));
        for (const auto& v : versions) *response->add_versions() = VersionToProto(v);
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::Put(grpc::CallbackServerContext* context,
                                                      const v1::PutCalibrationRequest* request,
                                                      v1::PutCalibrationResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationPut, request->sensor_set(),
      [&](const Principal& principal) -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        if (request->has_component()) {
          const v1::ComponentValue& c = request->component();
          ACCELPOS_RETURN_IF_ERROR(RequireKnownComponent(c.component(), "component.component"));
          CalibrationVersion v;
          v.sensor_set = request->sensor_set();
          v.component = c.component();
          ACCELPOS_ASSIGN_OR_RETURN(v.value,
                                    ParseJsonField(c.value_json(), "component.value_json", false));
          if (!v.value.is_object()) {
            return InvalidArgument("component.value_json: must be a JSON object");
          }
          ACCELPOS_ASSIGN_OR_RETURN(v.sigma,
                                    ParseJsonField(c.sigma_json(), "component.sigma_json", true));
          if (c.has_provenance()) {
            ACCELPOS_ASSIGN_OR_RETURN(v.provenance,
                                      ProvenanceFromProto(c.provenance(), "component.provenance"));
          }
          v.recording_file = request->recording_file();
          v.created_by = principal.Name();
          ACCELPOS_RETURN_IF_ERROR(CheckPlausible(store_, v));
          // Store errors name the component and field ("gyro.offset: field 'offset' ...").
          auto stored = store_->PutCalibration(v);
          if (!stored.ok()) {
            if (stored.status().code() == StatusCode::kInvalidArgument) {
              return InvalidArgument("component.value_json: " + stored.status().message());
            }
            return stored.status();
          }
          *response->add_versions() = VersionToProto(*stored);
          return Status::Ok();
        }
        if (request->has_calibration_json()) {
          if (request->calibration_json().empty()) {
            return InvalidArgument("calibration_json: required (JSON text)");
          }
          auto parsed = ParseCalibrationJson(request->calibration_json());
          if (!parsed.ok()) {
            return Status(parsed.status().code(), "calibration_json: " + parsed.status().message());
          }
          Calibration calibration = std::move(parsed).value();
          if (!calibration.sensor_set.empty() && calibration.sensor_set != request->sensor_set()) {
            return InvalidArgument("calibration_json: sensor_set '" + calibration.sensor_set +
                                   "' is not '" + request->sensor_set() + "'");
          }
          calibration.sensor_set = request->sensor_set();
          storage::CalibrationWriteOptions options;
          options.accept = true;
          options.recording_file = request->recording_file();
          options.created_by = principal.Name();
          ACCELPOS_ASSIGN_OR_RETURN(const std::vector<CalibrationVersion> stored,
                                    store_->StoreCalibration(calibration, options));
          for (const auto& v : stored) *response->add_versions() = VersionToProto(v);
          return Status::Ok();
        }
        return InvalidArgument("value: give component or calibration_json");
      });
}

grpc::ServerReadReactor<v1::ComputeCalibrationMessage>* CalibrationServiceImpl::Compute(
    grpc::CallbackServerContext* context, v1::ComputeCalibrationResponse* response) {
  return new ComputeReactor(this, response, Authorize(store_, *context, Rpc::kCalibrationCompute));
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::Accept(
    grpc::CallbackServerContext* context, const v1::AcceptCalibrationRequest* request,
    v1::AcceptCalibrationResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationAccept, request->sensor_set(),
      [&](const Principal& principal) -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        ACCELPOS_RETURN_IF_ERROR(RequireKnownComponent(request->component(), "component"));
        if (request->version() < 1) return InvalidArgument("version: must be >= 1");
        ACCELPOS_ASSIGN_OR_RETURN(
            const CalibrationVersion v,
            store_->AcceptCalibration(request->sensor_set(), request->component(),
                                      request->version(),
                                      /*accepted_by=*/principal.Name()));
        *response->mutable_version() = VersionToProto(v);
        return Status::Ok();
      });
}

grpc::ServerUnaryReactor* CalibrationServiceImpl::Pin(grpc::CallbackServerContext* context,
                                                      const v1::PinCalibrationRequest* request,
                                                      v1::PinCalibrationResponse* response) {
  return AuthorizedUnary(
      store_, context, Rpc::kCalibrationPin, request->sensor_set(), [&]() -> Status {
        ACCELPOS_RETURN_IF_ERROR(RequireSensorSet(request->sensor_set()));
        ACCELPOS_RETURN_IF_ERROR(RequireKnownComponent(request->component(), "component"));
        if (request->unpin()) {
          ACCELPOS_RETURN_IF_ERROR(
              store_->UnpinCalibration(request->sensor_set(), request->component()));
        } else {
          if (request->version() < 1) return InvalidArgument("version: must be >= 1 (or unpin)");
          // Pinning a version that does not exist is NOT_FOUND (not a precondition failure).
          ACCELPOS_RETURN_IF_ERROR(store_
                                       ->GetCalibrationVersion(request->sensor_set(),
                                                               request->component(),
                                                               request->version())
                                       .status());
          ACCELPOS_RETURN_IF_ERROR(store_->PinCalibration(
              request->sensor_set(), request->component(), request->version()));
        }
        ACCELPOS_ASSIGN_OR_RETURN(
            const std::vector<CalibrationVersion> in_force,
            store_->VersionsInForce(request->sensor_set(), storage::kEndOfTime));
        for (const auto& v : in_force) {
          if (v.component == request->component()) {
            *response->mutable_in_force() = VersionToProto(v);
          }
        }
        return Status::Ok();
      });
}

}  // namespace accelpos::server
