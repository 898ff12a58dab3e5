// CalibrationService and SensorSetService end to end: the real server on an ephemeral
// loopback port, a real SQLite file, the generated clients. Round trips of put / get / list /
// history / accept / pin, Compute from a simulated calibration recording, and every
// validation error with its code and the field its message names.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

#include <unistd.h>

#include <grpcpp/grpcpp.h>
#include <grpcpp/server_builder.h>
#include <nlohmann/json.hpp>

#include "accelpos/v1/calibration.grpc.pb.h"
#include "accelpos/v1/sensor_set.grpc.pb.h"
#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"
#include "core/io/sha256.h"
#include "core/sim/simulator.h"
#include "server/calibration_service.h"
#include "server/server.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;

// The Compute response's own uncertainty bounds its error: 5 standard deviations leave a
// false-failure chance below 1e-6 for a Gaussian estimate.
constexpr double kSigmaMultiple = 5.0;

class CalibrationServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("accelpos_calibration_service_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = (dir_ / "server.sqlite").string();
    auto server = AccelposServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(server).value();
    auto channel =
        grpc::CreateChannel(server_->listen_address(), grpc::InsecureChannelCredentials());
    calibration_ = v1::CalibrationService::NewStub(channel);
    sensor_sets_ = v1::SensorSetService::NewStub(channel);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::milliseconds(100));
    server_.reset();
    std::filesystem::remove_all(dir_);
  }

  grpc::Status CreateSet(const std::string& id, v1::Units units) {
    v1::CreateSensorSetRequest request;
    request.mutable_sensor_set()->set_id(id);
    request.mutable_sensor_set()->set_units(units);
    v1::SensorSetResponse response;
    grpc::ClientContext context;
    return sensor_sets_->Create(&context, request, &response);
  }

  grpc::Status PutComponent(const std::string& set, const std::string& component,
                            const std::string& value, const std::string& sigma,
                            v1::PutCalibrationResponse* response) {
    v1::PutCalibrationRequest request;
    request.set_sensor_set(set);
    request.mutable_component()->set_component(component);
    request.mutable_component()->set_value_json(value);
    request.mutable_component()->set_sigma_json(sigma);
    grpc::ClientContext context;
    return calibration_->Put(&context, request, response);
  }

  grpc::Status Get(const std::string& set, const std::string& component, int version,
                   const std::string& as_of, v1::GetCalibrationResponse* response) {
    v1::GetCalibrationRequest request;
    request.set_sensor_set(set);
    request.set_component(component);
    request.set_version(version);
    request.set_as_of(as_of);
    grpc::ClientContext context;
    return calibration_->Get(&context, request, response);
  }

  // Streams `csv` after `start` in chunks of `chunk_bytes`.
  grpc::Status Compute(const v1::ComputeCalibrationStart& start, const std::string& csv,
                       v1::ComputeCalibrationResponse* response, size_t chunk_bytes = 65536,
                       bool send_start = true) {
    grpc::ClientContext context;
    auto writer = calibration_->Compute(&context, response);
    bool open = true;
    if (send_start) {
      v1::ComputeCalibrationMessage first;
      *first.mutable_start() = start;
      open = writer->Write(first);
    }
    for (size_t at = 0; open && at < csv.size(); at += chunk_bytes) {
      v1::ComputeCalibrationMessage m;
      m.set_csv_chunk(csv.substr(at, chunk_bytes));
      open = writer->Write(m);
    }
    if (open) writer->WritesDone();
    return writer->Finish();
  }

  static v1::ComputeCalibrationStart Start(const std::string& set, const std::string& kind,
                                           v1::Units units) {
    v1::ComputeCalibrationStart s;
    s.set_sensor_set(set);
    s.set_kind(kind);
    s.set_units(units);
    s.set_recording_file("gyro_static.csv");
    return s;
  }

  std::filesystem::path dir_;
  std::unique_ptr<AccelposServer> server_;
  std::unique_ptr<v1::CalibrationService::Stub> calibration_;
  std::unique_ptr<v1::SensorSetService::Stub> sensor_sets_;
};

// 20 s of the gyro_static calibration scenario at its 500 Hz, in volts.
struct GyroStaticRun {
  std::string csv;
  sim::SimulationOutput sim;
};
GyroStaticRun SimulateGyroStatic() {
  sim::ScenarioOptions o;
  o.name = "gyro_static";
  o.seed = 11;
  o.duration_s = 20.0;
  auto out = sim::Simulate(o);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  GyroStaticRun run{RecordingToCsv(out->recording), std::move(out).value()};
  return run;
}

TEST_F(CalibrationServiceTest, SensorSetsCreateGetListUpdateRoundTrip) {
  v1::CreateSensorSetRequest create;
  v1::SensorSet* s = create.mutable_sensor_set();
  s->set_id("pendulum-1");
  s->set_description("bench rig");
  s->set_units(v1::UNITS_VOLTS);
  s->add_sensors()->set_role("a1");
  s->mutable_sensors(0)->set_model("ADXL203");
  s->mutable_sensors(0)->set_serial("77");
  v1::SensorSetResponse created;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(sensor_sets_->Create(&context, create, &created).ok());
  }
  EXPECT_EQ(created.sensor_set().id(), "pendulum-1");
  EXPECT_EQ(created.sensor_set().gravity_mps2(), kStandardGravityMps2);  // 0 -> standard
  EXPECT_FALSE(created.sensor_set().created_at().empty());
  ASSERT_EQ(created.sensor_set().sensors_size(), 1);
  EXPECT_EQ(created.sensor_set().sensors(0).serial(), "77");
  {
    grpc::ClientContext context;
    v1::SensorSetResponse again;
    EXPECT_EQ(sensor_sets_->Create(&context, create, &again).error_code(),
              grpc::StatusCode::ALREADY_EXISTS);
  }
  v1::UpdateSensorSetRequest update;
  *update.mutable_sensor_set() = created.sensor_set();
  update.mutable_sensor_set()->set_description("moved to lab 2");
  update.mutable_sensor_set()->set_gravity_mps2(9.81);
  {
    grpc::ClientContext context;
    v1::SensorSetResponse updated;
    ASSERT_TRUE(sensor_sets_->Update(&context, update, &updated).ok());
    EXPECT_EQ(updated.sensor_set().description(), "moved to lab 2");
    EXPECT_EQ(updated.sensor_set().created_at(), created.sensor_set().created_at());
  }
  {
    grpc::ClientContext context;
    v1::GetSensorSetRequest get;
    get.set_id("pendulum-1");
    v1::SensorSetResponse got;
    ASSERT_TRUE(sensor_sets_->Get(&context, get, &got).ok());
    EXPECT_EQ(got.sensor_set().gravity_mps2(), 9.81);
  }
  ASSERT_TRUE(CreateSet("pendulum-0", v1::UNITS_SI).ok());
  {
    grpc::ClientContext context;
    v1::ListSensorSetsResponse list;
    ASSERT_TRUE(sensor_sets_->List(&context, v1::ListSensorSetsRequest(), &list).ok());
    ASSERT_EQ(list.sensor_sets_size(), 2);
    EXPECT_EQ(list.sensor_sets(0).id(), "pendulum-0");
    EXPECT_EQ(list.sensor_sets(1).id(), "pendulum-1");
  }
}

TEST_F(CalibrationServiceTest, SensorSetValidationErrorsNameTheField) {
  {
    const grpc::Status st = CreateSet("x", v1::UNITS_UNSPECIFIED);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("sensor_set.units"), std::string::npos) << st.error_message();
  }
  {
    const grpc::Status st = CreateSet("", v1::UNITS_SI);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("sensor_set.id"), std::string::npos) << st.error_message();
  }
  grpc::ClientContext context;
  v1::GetSensorSetRequest get;
  get.set_id("nobody");
  v1::SensorSetResponse got;
  const grpc::Status st = sensor_sets_->Get(&context, get, &got);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(st.error_message().find("nobody"), std::string::npos);
}

TEST_F(CalibrationServiceTest, PutGetHistoryAndAsOfRoundTrip) {
  ASSERT_TRUE(CreateSet("p", v1::UNITS_VOLTS).ok());
  v1::PutCalibrationResponse first, second;
  ASSERT_TRUE(PutComponent("p", "gyro.offset", R"({"offset": 2.40733})", "", &first).ok());
  ASSERT_TRUE(PutComponent("p", "gyro.offset", R"({"offset": 2.41, "offset_drift_per_s": 1e-5})",
                           "2e-4", &second)
                  .ok());
  ASSERT_EQ(first.versions_size(), 1);
  ASSERT_EQ(second.versions_size(), 1);
  EXPECT_EQ(first.versions(0).version(), 1);
  EXPECT_EQ(second.versions(0).version(), 2);
  EXPECT_EQ(second.versions(0).status(), v1::CALIBRATION_STATUS_ACCEPTED);
  EXPECT_FALSE(second.versions(0).accepted_at().empty());

  // In force now: version 2, as a component and as a whole calibration file.
  v1::GetCalibrationResponse now;
  ASSERT_TRUE(Get("p", "", 0, "", &now).ok());
  ASSERT_EQ(now.versions_size(), 1);
  EXPECT_EQ(now.versions(0).version(), 2);
  auto calibration = ParseCalibrationJson(now.calibration_json());
  ASSERT_TRUE(calibration.ok()) << calibration.status().ToString();
  ASSERT_TRUE(calibration->gyro.has_value());
  EXPECT_EQ(calibration->gyro->offset, 2.41);
  EXPECT_EQ(calibration->gyro->offset_drift_per_s, 1e-5);
  EXPECT_EQ(calibration->gyro->offset_sigma, 2e-4);

  // A stored version, and what was in force when version 1 was accepted.
  v1::GetCalibrationResponse v1_by_version, v1_as_of;
  ASSERT_TRUE(Get("p", "gyro.offset", 1, "", &v1_by_version).ok());
  ASSERT_EQ(v1_by_version.versions_size(), 1);
  EXPECT_EQ(nlohmann::json::parse(v1_by_version.versions(0).value_json()).at("offset"), 2.40733);
  EXPECT_TRUE(v1_by_version.calibration_json().empty());
  ASSERT_TRUE(Get("p", "", 0, first.versions(0).accepted_at(), &v1_as_of).ok());
  ASSERT_EQ(v1_as_of.versions_size(), 1);
  EXPECT_EQ(v1_as_of.versions(0).version(), 1);

  v1::CalibrationHistoryRequest history_request;
  history_request.set_sensor_set("p");
  v1::CalibrationHistoryResponse history;
  grpc::ClientContext context;
  ASSERT_TRUE(calibration_->History(&context, history_request, &history).ok());
  ASSERT_EQ(history.versions_size(), 2);
  EXPECT_EQ(history.versions(0).version(), 1);
  EXPECT_EQ(history.versions(1).version(), 2);
  // Put sent the bare number (the form of earlier builds); it is stored in the value's shape.
  EXPECT_EQ(nlohmann::json::parse(history.versions(1).sigma_json()),
            nlohmann::json({{"offset", 0.0002}}));
}

TEST_F(CalibrationServiceTest, PutWholeCalibrationFileStoresEveryComponent) {
  ASSERT_TRUE(CreateSet("sim", v1::UNITS_VOLTS).ok());
  sim::ScenarioOptions o;
  o.duration_s = 10.0;
  auto simulated = sim::Simulate(o);
  ASSERT_TRUE(simulated.ok());
  Calibration truth = simulated->true_calibration;
  truth.sensor_set = "sim";
  v1::PutCalibrationRequest request;
  request.set_sensor_set("sim");
  request.set_calibration_json(CalibrationToJson(truth));
  v1::PutCalibrationResponse response;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(calibration_->Put(&context, request, &response).ok());
  }
  EXPECT_GE(response.versions_size(), 5);  // gyro offset + sensitivity, a1/a2 bias + S, a2 align
  v1::GetCalibrationResponse now;
  ASSERT_TRUE(Get("sim", "", 0, "", &now).ok());
  auto back = ParseCalibrationJson(now.calibration_json());
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  // JSON numbers round-trip exactly (shortest representation), so the values are equal.
  EXPECT_EQ(back->gyro->offset, truth.gyro->offset);
  EXPECT_EQ(back->gyro->sensitivity_per_rad_s, truth.gyro->sensitivity_per_rad_s);
  EXPECT_EQ(back->accelerometers[1]->bias, truth.accelerometers[1]->bias);
  EXPECT_EQ(back->accelerometers[1]->sensitivity_per_g, truth.accelerometers[1]->sensitivity_per_g);
  EXPECT_EQ(back->accelerometers[1]->delta_rad, truth.accelerometers[1]->delta_rad);

  // A file for another sensor set is refused.
  truth.sensor_set = "other";
  request.set_calibration_json(CalibrationToJson(truth));
  grpc::ClientContext context;
  const grpc::Status st = calibration_->Put(&context, request, &response);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("calibration_json"), std::string::npos);
}

TEST_F(CalibrationServiceTest, ComputeProposesThenAcceptAndPinDecideWhatIsInForce) {
  ASSERT_TRUE(CreateSet("g", v1::UNITS_VOLTS).ok());
  const GyroStaticRun run = SimulateGyroStatic();
  v1::ComputeCalibrationResponse computed;
  const grpc::Status st =
      Compute(Start("g", "gyro-offset", v1::UNITS_VOLTS), run.csv, &computed, 40000);
  ASSERT_TRUE(st.ok()) << st.error_message();
  ASSERT_EQ(computed.proposed_size(), 1);
  const v1::CalibrationComponentVersion& proposed = computed.proposed(0);
  EXPECT_EQ(proposed.component(), "gyro.offset");
  EXPECT_EQ(proposed.version(), 1);
  EXPECT_EQ(proposed.status(), v1::CALIBRATION_STATUS_PROPOSED);
  EXPECT_TRUE(proposed.accepted_at().empty());
  EXPECT_EQ(proposed.recording_file(), "gyro_static.csv");
  ASSERT_TRUE(proposed.has_provenance());
  EXPECT_EQ(proposed.provenance().recording_sha256(), Sha256Hex(run.csv));
  EXPECT_EQ(computed.recording_sha256(), Sha256Hex(run.csv));
  EXPECT_EQ(computed.samples(), static_cast<std::int64_t>(run.sim.recording.samples.size()));
  EXPECT_GT(proposed.provenance().samples(), 0);
  EXPECT_FALSE(proposed.provenance().method().empty());
  EXPECT_TRUE(computed.allan().empty());  // gyro-offset computes no Allan curve
  EXPECT_TRUE(nlohmann::json::parse(computed.report_json()).is_object());
  const double offset = nlohmann::json::parse(proposed.value_json()).at("offset").get<double>();
  const double sigma = nlohmann::json::parse(proposed.sigma_json()).at("offset").get<double>();
  ASSERT_GT(sigma, 0.0);
  EXPECT_NEAR(offset, run.sim.true_calibration.gyro->offset, kSigmaMultiple * sigma);

  // Proposed: not in force; listed as awaiting acceptance.
  v1::GetCalibrationResponse none;
  EXPECT_EQ(Get("g", "", 0, "", &none).error_code(), grpc::StatusCode::NOT_FOUND);
  {
    v1::ListCalibrationsRequest request;
    request.set_sensor_set("g");
    request.set_include_proposed(true);
    v1::ListCalibrationsResponse list;
    grpc::ClientContext context;
    ASSERT_TRUE(calibration_->List(&context, request, &list).ok());
    EXPECT_EQ(list.in_force_size(), 0);
    ASSERT_EQ(list.proposed_size(), 1);
    EXPECT_EQ(list.proposed(0).version(), 1);
  }
  {
    v1::AcceptCalibrationRequest request;
    request.set_sensor_set("g");
    request.set_component("gyro.offset");
    request.set_version(1);
    v1::AcceptCalibrationResponse accepted;
    grpc::ClientContext context;
    ASSERT_TRUE(calibration_->Accept(&context, request, &accepted).ok());
    EXPECT_EQ(accepted.version().status(), v1::CALIBRATION_STATUS_ACCEPTED);
  }
  v1::GetCalibrationResponse in_force;
  ASSERT_TRUE(Get("g", "gyro.offset", 0, "", &in_force).ok());
  ASSERT_EQ(in_force.versions_size(), 1);
  EXPECT_EQ(in_force.versions(0).version(), 1);

  // A newer accepted value takes over, unless version 1 is pinned.
  v1::PutCalibrationResponse put;
  ASSERT_TRUE(PutComponent("g", "gyro.offset", R"({"offset": 2.5})", "", &put).ok());
  ASSERT_TRUE(Get("g", "gyro.offset", 0, "", &in_force).ok());
  EXPECT_EQ(in_force.versions(0).version(), 2);
  auto pin = [&](int version, bool unpin, v1::PinCalibrationResponse* response) {
    v1::PinCalibrationRequest request;
    request.set_sensor_set("g");
    request.set_component("gyro.offset");
    request.set_version(version);
    request.set_unpin(unpin);
    grpc::ClientContext context;
    return calibration_->Pin(&context, request, response);
  };
  v1::PinCalibrationResponse pinned, unpinned;
  ASSERT_TRUE(pin(1, false, &pinned).ok());
  EXPECT_EQ(pinned.in_force().version(), 1);
  ASSERT_TRUE(Get("g", "gyro.offset", 0, "", &in_force).ok());
  EXPECT_EQ(in_force.versions(0).version(), 1);
  ASSERT_TRUE(pin(0, true, &unpinned).ok());
  EXPECT_EQ(unpinned.in_force().version(), 2);
  v1::PinCalibrationResponse missing;
  EXPECT_EQ(pin(9, false, &missing).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(CalibrationServiceTest, ComputeValidationErrors) {
  ASSERT_TRUE(CreateSet("g", v1::UNITS_VOLTS).ok());
  const GyroStaticRun run = SimulateGyroStatic();
  struct Case {
    const char* what;
    v1::ComputeCalibrationStart start;
    std::string csv;
    grpc::StatusCode code;
    const char* names;
    bool send_start = true;
  };
  const Case cases[] = {
      {"bad kind", Start("g", "gyro-wobble", v1::UNITS_VOLTS), run.csv,
       grpc::StatusCode::INVALID_ARGUMENT, "start.kind"},
      {"unknown set", Start("nobody", "gyro-offset", v1::UNITS_VOLTS), run.csv,
       grpc::StatusCode::NOT_FOUND, "nobody"},
      {"no units", Start("g", "gyro-offset", v1::UNITS_UNSPECIFIED), run.csv,
       grpc::StatusCode::INVALID_ARGUMENT, "start.units"},
      {"units not the set's", Start("g", "gyro-offset", v1::UNITS_SI), run.csv,
       grpc::StatusCode::INVALID_ARGUMENT, "start.units"},
      {"malformed csv", Start("g", "gyro-offset", v1::UNITS_VOLTS), "t,gyro\n0.0,1.0\n0.1,abc\n",
       grpc::StatusCode::INVALID_ARGUMENT, "recording: line 3"},
      {"no bytes", Start("g", "gyro-offset", v1::UNITS_VOLTS), "",
       grpc::StatusCode::INVALID_ARGUMENT, "recording"},
      {"no start", Start("g", "gyro-offset", v1::UNITS_VOLTS), run.csv,
       grpc::StatusCode::INVALID_ARGUMENT, "message 1", false},
  };
  for (const Case& c : cases) {
    v1::ComputeCalibrationResponse response;
    const grpc::Status st = Compute(c.start, c.csv, &response, 65536, c.send_start);
    EXPECT_EQ(st.error_code(), c.code) << c.what << ": " << st.error_message();
    EXPECT_NE(st.error_message().find(c.names), std::string::npos)
        << c.what << ": " << st.error_message();
  }
  // Nothing was stored by the refused calls.
  v1::CalibrationHistoryRequest request;
  request.set_sensor_set("g");
  v1::CalibrationHistoryResponse history;
  grpc::ClientContext context;
  ASSERT_TRUE(calibration_->History(&context, request, &history).ok());
  EXPECT_EQ(history.versions_size(), 0);
}

TEST_F(CalibrationServiceTest, PutGetAcceptValidationErrors) {
  ASSERT_TRUE(CreateSet("p", v1::UNITS_VOLTS).ok());
  v1::PutCalibrationResponse put;
  struct PutCase {
    const char* what;
    std::string set, component, value, sigma;
    grpc::StatusCode code;
    const char* names;
  };
  const PutCase puts[] = {
      {"bad json", "p", "gyro.offset", R"({"offset": )", "", grpc::StatusCode::INVALID_ARGUMENT,
       "component.value_json"},
      {"not an object", "p", "gyro.offset", "2.4", "", grpc::StatusCode::INVALID_ARGUMENT,
       "component.value_json"},
      {"wrong field type", "p", "gyro.offset", R"({"offset": "high"})", "",
       grpc::StatusCode::INVALID_ARGUMENT, "offset"},
      {"bad sigma json", "p", "gyro.offset", R"({"offset": 2.4})", "[",
       grpc::StatusCode::INVALID_ARGUMENT, "component.sigma_json"},
      {"asymmetric sensitivity", "p", "accel.a1.sensitivity",
       R"({"sensitivity_per_g": [[-0.145, 0.01], [0.02, -0.145]]})", "",
       grpc::StatusCode::INVALID_ARGUMENT, "symmetric"},
      {"a1 defines the frame", "p", "accel.a1.alignment", R"({"delta_rad": 0.1})", "",
       grpc::StatusCode::INVALID_ARGUMENT, "component.value_json"},
      {"unknown component", "p", "gyro.colour", R"({"offset": 2.4})", "",
       grpc::StatusCode::INVALID_ARGUMENT, "component.component"},
      {"unknown set", "nobody", "gyro.offset", R"({"offset": 2.4})", "",
       grpc::StatusCode::NOT_FOUND, "nobody"},
  };
  for (const PutCase& c : puts) {
    const grpc::Status st = PutComponent(c.set, c.component, c.value, c.sigma, &put);
    EXPECT_EQ(st.error_code(), c.code) << c.what << ": " << st.error_message();
    EXPECT_NE(st.error_message().find(c.names), std::string::npos)
        << c.what << ": " << st.error_message();
  }
  // The plausibility rules follow the set's units: S = g I is the SI identity, 1 V/g is not.
  ASSERT_TRUE(CreateSet("si", v1::UNITS_SI).ok());
  EXPECT_TRUE(PutComponent("si", "accel.a2.sensitivity",
                           R"({"sensitivity_per_g": [[9.8, 0], [0, 9.81]]})", "", &put)
                  .ok());
  {
    const grpc::Status st = PutComponent("si", "accel.a2.sensitivity",
                                         R"({"sensitivity_per_g": [[1, 0], [0, 1]]})", "", &put);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("implausible"), std::string::npos) << st.error_message();
  }
  {
    v1::PutCalibrationRequest request;
    request.set_sensor_set("p");
    request.mutable_component()->set_component("gyro.offset");
    request.mutable_component()->set_value_json(R"({"offset": 2.4})");
    request.mutable_component()->mutable_provenance()->set_details_json("{oops");
    grpc::ClientContext context;
    const grpc::Status st = calibration_->Put(&context, request, &put);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("component.provenance.details_json"), std::string::npos)
        << st.error_message();
  }
  {
    v1::PutCalibrationRequest request;
    request.set_sensor_set("p");
    request.set_calibration_json(R"({"gyro": {"offset": [1, 2]}})");
    grpc::ClientContext context;
    const grpc::Status st = calibration_->Put(&context, request, &put);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("calibration_json"), std::string::npos) << st.error_message();
  }
  v1::GetCalibrationResponse got;
  EXPECT_EQ(Get("nobody", "", 0, "", &got).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Get("p", "gyro.offset", 3, "", &got).error_code(), grpc::StatusCode::NOT_FOUND);
  {
    const grpc::Status st = Get("p", "", 0, "yesterday", &got);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("as_of"), std::string::npos) << st.error_message();
  }
  {
    const grpc::Status st = Get("p", "", 2, "", &got);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("component"), std::string::npos) << st.error_message();
  }
  {
    v1::AcceptCalibrationRequest request;
    request.set_sensor_set("p");
    request.set_component("gyro.offset");
    request.set_version(7);
    v1::AcceptCalibrationResponse accepted;
    grpc::ClientContext context;
    EXPECT_EQ(calibration_->Accept(&context, request, &accepted).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }
  {
    v1::CalibrationHistoryRequest request;
    request.set_sensor_set("nobody");
    v1::CalibrationHistoryResponse history;
    grpc::ClientContext context;
    EXPECT_EQ(calibration_->History(&context, request, &history).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }
}

// The recording is held in memory: beyond max_recording_bytes the call is refused while
// streaming, before anything is parsed or stored.
TEST(CalibrationServiceLimits, RecordingLargerThanTheLimitIsResourceExhausted) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("accelpos_calibration_limits_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  auto store = OpenStore((dir / "db.sqlite").string());
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  storage::SensorSet set;
  set.id = "g";
  ASSERT_TRUE((*store)->CreateSensorSet(set).ok());
  CalibrationLimits limits;
  limits.max_recording_bytes = 1000;
  auto service = std::make_unique<CalibrationServiceImpl>(store->get(), limits);
  int port = 0;
  grpc::ServerBuilder builder;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(service.get());
  auto server = builder.BuildAndStart();
  ASSERT_TRUE(server && port > 0);
  auto stub = v1::CalibrationService::NewStub(
      grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials()));

  v1::ComputeCalibrationResponse response;
  grpc::ClientContext context;
  auto writer = stub->Compute(&context, &response);
  v1::ComputeCalibrationMessage first;
  first.mutable_start()->set_sensor_set("g");
  first.mutable_start()->set_kind("gyro-offset");
  first.mutable_start()->set_units(v1::UNITS_VOLTS);
  bool open = writer->Write(first);
  for (int i = 0; open && i < 5; ++i) {
    v1::ComputeCalibrationMessage chunk;
    chunk.set_csv_chunk(std::string(400, '0'));
    open = writer->Write(chunk);
  }
  if (open) writer->WritesDone();
  const grpc::Status st = writer->Finish();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(st.error_message().find("max_recording_bytes"), std::string::npos)
      << st.error_message();
  auto history = (*store)->CalibrationHistory("g", "");
  ASSERT_TRUE(history.ok());
  EXPECT_TRUE(history->empty());
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(100));
  server->Wait();
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace accelpos::server
