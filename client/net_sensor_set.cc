// `accelpos sensor-set create|get|list` over SensorSetService (sensor_set.proto). With --json
// every command prints one JSON object per line, the last line the result.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "accelpos/v1/sensor_set.grpc.pb.h"
#include "client/command_registry.h"
#include "client/net_common.h"

namespace accelpos::cli {
namespace {

namespace v1 = accelpos::v1;
using Json = nlohmann::ordered_json;

struct SensorSetOptions {
  ServerFlags server;
  std::string id;
  std::string description;
  std::string units = "volts";
  double gravity_mps2 = 0.0;
  std::vector<std::string> sensors;  // ROLE[:MODEL[:SERIAL]]
  bool json = false;
};

const char* UnitsName(v1::Units u) {
  switch (u) {
    case v1::UNITS_VOLTS:
      return "volts";
    case v1::UNITS_COUNTS:
      return "counts";
    case v1::UNITS_SI:
      return "si";
    default:
      return "unspecified";
  }
}

Json SetJson(const v1::SensorSet& s) {
  Json sensors = Json::array();
  for (const auto& i : s.sensors()) {
    sensors.push_back({{"role", i.role()}, {"model", i.model()}, {"serial", i.serial()}});
  }
  return {{"id", s.id()},
          {"description", s.description()},
          {"units", UnitsName(s.units())},
          {"gravity_mps2", s.gravity_mps2()},
          {"sensors", sensors},
          {"created_at", s.created_at()},
          {"updated_at", s.updated_at()}};
}

void PrintSet(const v1::SensorSet& s, bool json) {
  if (json) {
    std::printf("%s\n", SetJson(s).dump().c_str());
    return;
  }
  std::printf("%-20s %-6s g=%.5f m/s^2  created %s  %s\n", s.id().c_str(), UnitsName(s.units()),
              s.gravity_mps2(), s.created_at().c_str(), s.description().c_str());
  for (const auto& i : s.sensors()) {
    std::printf("  %-5s %s %s\n", i.role().c_str(), i.model().c_str(), i.serial().c_str());
  }
}

int RunCreate(const SensorSetOptions& o) {
  v1::CreateSensorSetRequest request;
  v1::SensorSet* s = request.mutable_sensor_set();
  s->set_id(o.id);
  s->set_description(o.description);
  s->set_units(o.units == "si"       ? v1::UNITS_SI
               : o.units == "counts" ? v1::UNITS_COUNTS
                                     : v1::UNITS_VOLTS);
  s->set_gravity_mps2(o.gravity_mps2);
  for (const auto& text : o.sensors) {
    v1::SensorInfo* info = s->add_sensors();
    const auto a = text.find(':');
    info->set_role(text.substr(0, a));
    if (a != std::string::npos) {
      const auto b = text.find(':', a + 1);
      info->set_model(text.substr(a + 1, b == std::string::npos ? std::string::npos : b - a - 1));
      if (b != std::string::npos) info->set_serial(text.substr(b + 1));
    }
  }
  v1::SensorSetResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st =
      v1::SensorSetService::NewStub(MakeChannel(o.server))->Create(&context, request, &response);
  if (!st.ok()) return ExitForStatus("sensor-set create", o.server, st);
  PrintSet(response.sensor_set(), o.json);
  return kExitOk;
}

int RunGet(const SensorSetOptions& o) {
  v1::GetSensorSetRequest request;
  request.set_id(o.id);
  v1::SensorSetResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st =
      v1::SensorSetService::NewStub(MakeChannel(o.server))->Get(&context, request, &response);
  if (!st.ok()) return ExitForStatus("sensor-set get", o.server, st);
  PrintSet(response.sensor_set(), o.json);
  return kExitOk;
}

int RunList(const SensorSetOptions& o) {
  v1::ListSensorSetsRequest request;
  v1::ListSensorSetsResponse response;
  grpc::ClientContext context;
  PrepareContext(o.server, &context);
  const grpc::Status st =
      v1::SensorSetService::NewStub(MakeChannel(o.server))->List(&context, request, &response);
  if (!st.ok()) return ExitForStatus("sensor-set list", o.server, st);
  Json all = Json::array();
  for (const auto& s : response.sensor_sets()) {
    PrintSet(s, o.json);
    all.push_back(SetJson(s));
  }
  if (o.json) {
    std::printf("%s\n", Json{{"sensor_sets", all}}.dump().c_str());
  } else if (response.sensor_sets_size() == 0) {
    std::printf("no sensor sets\n");
  }
  return kExitOk;
}

ACCELPOS_REGISTER_COMMAND(sensor_set, [](CLI::App& app) -> std::function<int()> {
  auto o = std::make_shared<SensorSetOptions>();
  auto* cmd = app.add_subcommand("sensor-set", "Sensor sets on the server (create, get, list)");
  cmd->require_subcommand(1);

  auto* create = cmd->add_subcommand("create", "Create a sensor set");
  create->add_option("ID", o->id, "the set's id (what gateways send)")->required();
  create->add_option("--description", o->description, "free text");
  create->add_option("--units", o->units, "raw units of its recordings and calibrations")
      ->check(CLI::IsMember({"volts", "counts", "si"}))
      ->capture_default_str();
  create->add_option("--gravity", o->gravity_mps2, "local gravity, m/s^2 (default: 9.80665)")
      ->check(CLI::PositiveNumber);
  create->add_option("--sensor", o->sensors, "ROLE[:MODEL[:SERIAL]], e.g. a1:ADXL203:1234");
  create->footer(
      "Example: accelpos sensor-set create pendulum-1 --units volts --sensor a1:ADXL203:77");

  auto* get = cmd->add_subcommand("get", "Show one sensor set");
  get->add_option("ID", o->id, "the set's id")->required();
  get->footer("Example: accelpos sensor-set get pendulum-1 --json");

  auto* list = cmd->add_subcommand("list", "List every sensor set");
  list->footer("Example: accelpos sensor-set list");

  for (auto* sub : {create, get, list}) {
    AddServerFlags(sub, &o->server);
    sub->add_flag("--json", o->json, "one JSON object per line, the last line the result");
  }
  return [o, create, get, list]() -> int {
    if (create->parsed()) return RunCreate(*o);
    if (get->parsed()) return RunGet(*o);
    if (list->parsed()) return RunList(*o);
    return kExitUsage;
  };
});

}  // namespace
}  // namespace accelpos::cli
