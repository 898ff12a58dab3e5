// PositioningService.Upload: a whole recording for the batch engines. A read reactor takes
// `start` (checked before any byte is accepted), appends the CSV chunks up to the byte limit,
// and at the client's half-close runs the work on its own thread (never on a gRPC callback
// thread): parse, SHA-256, calibration, engines through core's SolveWithMethod (the dispatch
// `accelpos solve` uses, so both give identical results), then a closed session with the
// final results and the streaming engines' convergence history ("periodic" results) in the
// store, in one transaction.
#include "server/positioning_upload.h"
#include "server/log.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <memory>
#include <mutex>
#include <random>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"
#include "core/io/result_json.h"
#include "core/io/sha256.h"
#include "core/session/solve_methods.h"
#include "server/auth.h"
#include "server/grpc_status.h"
#include "server/positioning_service.h"
#include "server/session_messages.h"
#include "server/time_fields.h"

namespace accelpos::server {

namespace v1 = accelpos::v1;

namespace {

std::atomic<int> g_uploads_running{0};

constexpr const char* kMethods[] = {"batch-ls", "norm", "rts", "rls", "ekf-aug", "ekf", "analytic"};

bool KnownMethod(const std::string& m) {
  return std::find(std::begin(kMethods), std::end(kMethods), m) != std::end(kMethods);
}

std::string NewUploadSessionId() {
  static std::mutex mu;
  static std::mt19937_64 rng(std::random_device{}());
  std::lock_guard<std::mutex> lock(mu);
  return fmt::format("s-{:016x}", rng());
}

// The calibration of an upload: inline, else stored versions chosen by the client, else the
// sensor set's in force, else the SI identity for SI data (as a live session's open does);
// `versions` lists the stored versions used.
Result<Calibration> ResolveCalibration(storage::Store* store, const v1::UploadStart& start,
                                       const storage::SensorSet& set, const Recording& recording,
                                       std::vector<storage::ComponentVersion>* versions) {
  const bool chosen = start.calibration_versions_size() > 0 || !start.calibration_as_of().empty();
  if (!start.calibration_json().empty()) {
    if (chosen) {
      return InvalidArgument(
          "start: calibration_json and calibration_versions/calibration_as_of exclude each other");
    }
    auto parsed = ParseCalibrationJson(start.calibration_json());
    if (!parsed.ok()) {
      return InvalidArgument("start.calibration_json: " + parsed.status().message());
    }
    return std::move(parsed).value();
  }
  if (chosen) {
    ACCELPOS_ASSIGN_OR_RETURN(
        const storage::TimeUs at_us,
        ParseTimeField(start.calibration_as_of(), "start.calibration_as_of", storage::kEndOfTime));
    std::vector<storage::ComponentVersion> picks;
    for (int i = 0; i < start.calibration_versions_size(); ++i) {
      const v1::CalibrationVersionRef& ref = start.calibration_versions(i);
      if (ref.component().empty() || ref.version() <= 0) {
        return InvalidArgument(
            fmt::format("start.calibration_versions[{}]: needs a component and a version ≥ 1", i));
      }
      picks.push_back({ref.component(), ref.version()});
    }
    std::vector<storage::CalibrationVersion> used;
    ACCELPOS_ASSIGN_OR_RETURN(
        Calibration calibration,
        store->CalibrationWithVersions(start.sensor_set(), at_us, picks, &used));
    for (const auto& v : used) versions->push_back({v.component, v.version});
    return calibration;
  }
  auto current = store->CurrentCalibration(start.sensor_set());
  if (current.ok()) {
    auto in_force = store->VersionsInForce(start.sensor_set(), storage::kEndOfTime);
    if (in_force.ok()) {
      for (const auto& v : *in_force) versions->push_back({v.component, v.version});
    }
    return std::move(current).value();
  }
  if (current.status().code() != StatusCode::kNotFound) return current.status();
  if (recording.header.units == RawUnits::kSi) {
    return Calibration::IdentitySi(std::max(1, recording.header.channels.AccelSpan()),
                                   set.gravity_mps2);
  }
  return FailedPrecondition(
      fmt::format("sensor set '{}' has no calibration in force, which {} input needs: send "
                  "start.calibration_json or store one",
                  start.sensor_set(), RawUnitsName(recording.header.units)));
}

class UploadReactor final : public grpc::ServerReadReactor<v1::UploadChunk> {
 public:
  UploadReactor(PositioningServiceImpl* service, grpc::CallbackServerContext* context,
                v1::UploadResult* response)
      : service_(service), context_(context), response_(response) {
    StartRead(&chunk_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client half-closed (or the call ended)
      if (!started_) {
        service_->metrics().UploadFailed();
        Finish(ToGrpcStatus(InvalidArgument("Upload: the stream ended before a start message")));
        return;
      }
      if (context_->IsCancelled()) {  // a broken or cancelled upload: its bytes are incomplete
        service_->metrics().UploadFailed();
        Finish(grpc::Status(grpc::StatusCode::CANCELLED, "Upload: cancelled by the client"));
        return;
      }
      Launch();
      return;
    }
    ++messages_;
    if (!started_) {
      if (!chunk_.has_start()) {
        service_->metrics().UploadFailed();
        Finish(ToGrpcStatus(InvalidArgument("message 1: must be start (sensor set, methods)")));
        return;
      }
      Status st;
      try {
        // server/auth.h: gateway:<set> (or admin) for the set the upload goes into.
        st = Authorize(service_->store(), *context_, Rpc::kUpload, chunk_.start().sensor_set())
                 .status();
        if (st.ok()) st = ValidateUploadStart(service_->store(), chunk_.start());
      } catch (const std::exception& e) {
        st = Internal(std::string("Upload: ") + e.what());
      }
      if (!st.ok()) {
        service_->metrics().UploadFailed();
        Finish(ToGrpcStatus(st));
        return;
      }
      job_->start = std::move(*chunk_.mutable_start());
      started_ = true;
    } else {
      if (chunk_.kind_case() != v1::UploadChunk::kCsv) {
        service_->metrics().UploadFailed();
        Finish(ToGrpcStatus(
            InvalidArgument(fmt::format("message {}: only csv may follow start", messages_))));
        return;
      }
      const std::size_t limit = service_->limits().max_upload_bytes;
      if (job_->csv.size() + chunk_.csv().size() > limit) {
        job_->csv = std::string();  // nothing is kept (nor stored)
        service_->metrics().UploadFailed();
        Finish(ToGrpcStatus(ResourceExhausted(
            fmt::format("recording: more than {} bytes (the server's upload limit)", limit))));
        return;
      }
      job_->csv.append(chunk_.csv());
    }
    StartRead(&chunk_);
  }

  void OnDone() override { delete this; }

 private:
  // What the worker thread needs, shared so that it never reaches into the reactor after
  // Finish (which may delete the reactor).
  struct Job {
    storage::Store* store = nullptr;
    v1::UploadStart start;
    std::string csv;
  };

  void Launch() {
    if (g_uploads_running.fetch_add(1) >= kMaxConcurrentUploads) {
      g_uploads_running.fetch_sub(1);
      service_->metrics().UploadFailed();
      Finish(ToGrpcStatus(ResourceExhausted(fmt::format(
          "Upload: {} uploads are being processed already; retry later", kMaxConcurrentUploads))));
      return;
    }
    job_->store = service_->store();
    std::thread([this, job = job_, metrics = &service_->metrics()] {
      Status status;
      try {
        auto out = ProcessUpload(
            job->store, job->start, job->csv, [this] { return context_->IsCancelled(); }, metrics);
        if (out.ok()) {
          metrics->UploadStored(job->csv.size(), out->samples());
          *response_ = std::move(out).value();
        } else {
          status = out.status();
        }
      } catch (const std::exception& e) {
        LogError("unexpected exception",
                 {{"rpc", "PositioningService.Upload"}, {"what", e.what()}});
        status = Internal(std::string("Upload: ") + e.what());
      }
      if (!status.ok()) metrics->UploadFailed();
      // The slot is free before the client hears back, so its next upload is never refused.
      g_uploads_running.fetch_sub(1);
      // The only Finish of a launched upload; `this` may be deleted from here on.
      Finish(ToGrpcStatus(status));
    }).detach();
  }

  PositioningServiceImpl* service_;
  grpc::CallbackServerContext* context_;
  v1::UploadResult* response_;
  v1::UploadChunk chunk_;
  std::shared_ptr<Job> job_ = std::make_shared<Job>();
  bool started_ = false;
  int messages_ = 0;
};

}  // namespace

Status ValidateUploadStart(storage::Store* store, const v1::UploadStart& start) {
  if (start.sensor_set().empty()) return InvalidArgument("start.sensor_set is required");
  if (!std::isfinite(start.history_every_s())) {
    return InvalidArgument("start.history_every_s must be a finite number of seconds");
  }
  for (int i = 0; i < start.methods_size(); ++i) {
    if (!KnownMethod(start.methods(i))) {
      return InvalidArgument(fmt::format(
          "start.methods[{}]: unknown method '{}' (batch-ls, norm, rls, ekf-aug, ekf, analytic)", i,
          start.methods(i)));
    }
  }
  auto set = store->GetSensorSet(start.sensor_set());
  if (!set.ok()) {
    if (set.status().code() == StatusCode::kNotFound && start.create_sensor_set()) {
      return Status::Ok();
    }
    return set.status();
  }
  return Status::Ok();
}

Result<v1::UploadResult> ProcessUpload(storage::Store* store, const v1::UploadStart& start,
                                       const std::string& csv,
                                       const std::function<bool()>& cancelled, Metrics* metrics) {
  ACCELPOS_RETURN_IF_ERROR(ValidateUploadStart(store, start));
  if (csv.empty()) return InvalidArgument("recording: no CSV bytes were sent");
  auto parsed = ParseRecordingCsv(csv);
  if (!parsed.ok()) {
    return Status(parsed.status().code(), "recording: " + parsed.status().message());
  }
  Recording recording = std::move(parsed).value();
  if (recording.samples.empty()) return InvalidArgument("recording: no samples");

  // The sensor set (created now when asked for: its units are the recording's).
  auto set = store->GetSensorSet(start.sensor_set());
  if (!set.ok()) {
    if (set.status().code() != StatusCode::kNotFound || !start.create_sensor_set()) {
      return set.status();
    }
    storage::SensorSet fresh;
    fresh.id = start.sensor_set();
    fresh.description = "created by an upload (create_sensor_set)";
    fresh.raw_units = recording.header.units;
    if (Status st = store->CreateSensorSet(fresh);
        !st.ok() && st.code() != StatusCode::kAlreadyExists) {
      return st;
    }
    set = store->GetSensorSet(start.sensor_set());
    if (!set.ok()) return set.status();
  }
  bool units_in_file = false;
  for (const auto& [key, value] : recording.header.metadata) units_in_file |= key == "units";
  if (units_in_file && recording.header.units != set->raw_units) {
    return InvalidArgument(fmt::format("recording: '# units: {}' but sensor set '{}' is {}",
                                       RawUnitsName(recording.header.units), set->id,
                                       RawUnitsName(set->raw_units)));
  }
  recording.header.units = set->raw_units;

  std::vector<storage::ComponentVersion> versions;
  ACCELPOS_ASSIGN_OR_RETURN(const Calibration calibration,
                            ResolveCalibration(store, start, *set, recording, &versions));

  std::vector<std::string> methods(start.methods().begin(), start.methods().end());
  if (methods.empty()) methods.push_back(session::TrustedMethod(recording));

  v1::UploadResult out;
  out.set_samples(recording.samples.size());
  out.set_recording_sha256(Sha256Hex(csv));
  for (const auto& v : versions) {
    v1::CalibrationVersionRef* ref = out.add_calibration_versions();
    ref->set_component(v.component);
    ref->set_version(v.version);
  }
  session::SolveMethodOptions options;
  options.refine = !start.no_refine();
  // UploadStart.history_every_s: 0 → 1 s, negative → none.
  constexpr double kDefaultHistoryEveryS = 1.0;
  options.history_every_s = start.history_every_s() == 0.0  ? kDefaultHistoryEveryS
                            : start.history_every_s() < 0.0 ? 0.0
                                                            : start.history_every_s();
  std::vector<session::MethodOutcome> outcomes(methods.size());
  std::vector<Status> statuses(methods.size());
  bool refinement_reported = false;
  const Calibration* refined = nullptr;  // into `outcomes`, sized once above
  for (std::size_t i = 0; i < methods.size(); ++i) {
    if (cancelled && cancelled()) return Status(StatusCode::kCancelled, "Upload: cancelled");
    auto solved = session::SolveWithMethod(recording, calibration, methods[i], options);
    if (!solved.ok()) {
      statuses[i] = solved.status();
      continue;
    }
    outcomes[i] = std::move(solved).value();
    const session::MethodOutcome& o = outcomes[i];
    // UploadResult.refinement_json: the first engine's that attempted one, as `accelpos solve`
    // prints it; the calibration it put in force is the one proposed below.
    if (!refinement_reported && (o.refinement_attempted || o.streaming_refinement)) {
      refinement_reported = true;
      if (o.refinement) {
        out.set_refinement_json(o.refinement->refinement.ReportJson().dump());
        if (o.refinement->refinement.summary.accepted) {
          refined = &o.refinement->refinement.calibration;
        }
      } else if (o.streaming_refinement) {
        out.set_refinement_json(o.streaming_refinement->ReportJson().dump());
        refined = &o.streaming_refinement->calibration;
      } else {
        const nlohmann::json j = {
            {"refinement", {{"accepted", false}, {"message", o.refinement_status.message()}}}};
        out.set_refinement_json(j.dump());
      }
    }
    if (out.calibration_updates_size() == 0) {
      for (const session::CalibrationUpdateRecord& u : o.calibration_update_history) {
        CalibrationUpdateToProto(u, out.add_calibration_updates());
      }
    }
  }
  if (cancelled && cancelled()) return Status(StatusCode::kCancelled, "Upload: cancelled");

  // A closed session holding the final results (its configuration says where they came from).
  nlohmann::json method_names = methods;
  const nlohmann::json config = {
      {"upload", true},
      {"file_name", start.file_name()},
      {"recording_sha256", out.recording_sha256()},
      {"samples", recording.samples.size()},
      {"units", RawUnitsName(recording.header.units)},
      {"engines", method_names},
      {"refine", !start.no_refine()},
      {"inline_calibration", !start.calibration_json().empty()},
      {"calibration", nlohmann::json::parse(CalibrationToJson(calibration))}};
  storage::SessionRecord record;
  record.id = NewUploadSessionId();
  record.sensor_set = set->id;
  record.config = config;
  record.calibration_versions = versions;
  out.set_session_id(record.id);
  const double data_t_s = recording.samples.back().t_s;
  // Every engine's history (periodic) and final result, stored in one transaction.
  std::vector<storage::StoredResult> rows;
  for (std::size_t i = 0; i < methods.size(); ++i) {
    v1::EngineResult* r = out.add_results();
    r->set_engine(methods[i]);
    if (!statuses[i].ok()) {
      r->set_error(statuses[i].message());
      continue;
    }
    for (const session::EstimateEvent& e : outcomes[i].history) {
      EstimateToProto(e, out.add_history());
      rows.push_back(PeriodicResultOf(record.id, e));
    }
    for (const session::ConvergenceEvent& c : outcomes[i].convergence) {
      ConvergenceToProto(c, out.add_convergence());
    }
    const PositioningResult& result = outcomes[i].result;
    r->set_result_json(PositioningResultToJsonLine(result));
    rows.push_back(FinalResultOf(record.id, data_t_s, result));
  }
  // The session, its history and its finals in one transaction: a failed upload stores nothing.
  ACCELPOS_RETURN_IF_ERROR(store->StoreClosedSession(record, rows));
  // As a live session's close: the results stand even when filing the proposal fails.
  if (refined != nullptr) {
    ProposeRefinedCalibration(store, set->id, record.id, *refined, metrics,
                              out.mutable_proposed_calibration_versions());
  }
  LogInfo("upload stored", {{"session", record.id},
                            {"sensor_set", set->id},
                            {"file", start.file_name()},
                            {"samples", recording.samples.size()},
                            {"recording_sha256", out.recording_sha256()}});
  return out;
}

grpc::ServerReadReactor<v1::UploadChunk>* PositioningServiceImpl::Upload(
    grpc::CallbackServerContext* context, v1::UploadResult* result) {
  return new UploadReactor(this, context, result);
}

}  // namespace accelpos::server
