#include "core/io/result_json.h"

#include <cmath>
#include <set>

#include <fmt/format.h>

namespace accelpos {
namespace {

using nlohmann::json;
using nlohmann::ordered_json;

const std::set<std::string, std::less<>>& DocumentedKeys() {
  static const std::set<std::string, std::less<>> keys = {"method",
                                                          "converged",
                                                          "converged_after_s",
                                                          "l",
                                                          "r",
                                                          "joint_in_a1",
                                                          "distance_a1_a2_m",
                                                          "distance_joint_a1_m",
                                                          "distance_joint_a2_m",
                                                          "sigma",
                                                          "delta_rad",
                                                          "accelerometers"};
  return keys;
}

ordered_json Vec2Json(const Vec2& v) { return ordered_json::array({v.x(), v.y()}); }

Status ReadNumber(const json& obj, std::string_view key, const std::string& path, bool required,
                  std::optional<double>* out) {
  const auto it = obj.find(key);
  if (it == obj.end()) {
    if (required) return InvalidArgument(fmt::format("{}{}: missing", path, key));
    return Status::Ok();
  }
  if (!it->is_number() || !std::isfinite(it->get<double>())) {
    return InvalidArgument(fmt::format("{}{}: expected a finite number", path, key));
  }
  *out = it->get<double>();
  return Status::Ok();
}

Status ReadRequiredNumber(const json& obj, std::string_view key, const std::string& path,
                          double* out) {
  std::optional<double> v;
  ACCELPOS_RETURN_IF_ERROR(ReadNumber(obj, key, path, true, &v));
  *out = *v;
  return Status::Ok();
}

Status ReadVec2(const json& obj, std::string_view key, const std::string& path, Vec2* out) {
  const auto it = obj.find(key);
  if (it == obj.end()) return InvalidArgument(fmt::format("{}{}: missing", path, key));
  if (!it->is_array() || it->size() != 2 || !(*it)[0].is_number() || !(*it)[1].is_number()) {
    return InvalidArgument(fmt::format("{}{}: expected [x, y]", path, key));
  }
  *out = Vec2((*it)[0].get<double>(), (*it)[1].get<double>());
  if (!out->allFinite()) return InvalidArgument(fmt::format("{}{}: not finite", path, key));
  return Status::Ok();
}

Status ReadAccelPosition(const json& j, const std::string& path, AccelPosition* a) {
  if (!j.is_object()) return InvalidArgument(path + ": expected an object");
  const auto name = j.find("name");
  if (name == j.end() || !name->is_string())
    return InvalidArgument(path + ".name: expected a string");
  a->name = name->get<std::string>();
  const std::string prefix = path + ".";
  ACCELPOS_RETURN_IF_ERROR(ReadVec2(j, "p_in_a1", prefix, &a->p_in_a1));
  ACCELPOS_RETURN_IF_ERROR(ReadRequiredNumber(j, "distance_joint_m", prefix, &a->distance_joint_m));
  ACCELPOS_RETURN_IF_ERROR(ReadRequiredNumber(j, "delta_rad", prefix, &a->delta_rad));
  const auto mirrored = j.find("mirrored");
  if (mirrored != j.end()) {
    if (!mirrored->is_boolean())
      return InvalidArgument(prefix + "mirrored: expected true or false");
    a->mirrored = mirrored->get<bool>();
  }
  return Status::Ok();
}

}  // namespace

ordered_json PositioningResultToJson(const PositioningResult& r) {
  ordered_json o = {{"method", r.method}, {"converged", r.converged}};
  if (r.converged_after_s) o["converged_after_s"] = *r.converged_after_s;
  ordered_json sigma = ordered_json::object();
  if (r.has_a2) {
    o["l"] = Vec2Json(r.l_in_a1);
    o["r"] = Vec2Json(r.r_in_a1);
    o["joint_in_a1"] = Vec2Json(r.joint_in_a1);
    o["distance_a1_a2_m"] = r.distance_a1_a2_m;
    o["distance_joint_a1_m"] = r.distance_joint_a1_m;
    o["distance_joint_a2_m"] = r.distance_joint_a2_m;
    if (r.sigma.distance_a1_a2_m) sigma["distance_a1_a2_m"] = *r.sigma.distance_a1_a2_m;
    if (r.sigma.distance_joint_a1_m) sigma["distance_joint_a1_m"] = *r.sigma.distance_joint_a1_m;
    if (r.sigma.distance_joint_a2_m) sigma["distance_joint_a2_m"] = *r.sigma.distance_joint_a2_m;
  } else {
    o["joint_in_a1"] = Vec2Json(r.joint_in_a1);
    o["distance_joint_a1_m"] = r.distance_joint_a1_m;
    if (r.sigma.distance_joint_a1_m) sigma["distance_joint_a1_m"] = *r.sigma.distance_joint_a1_m;
  }
  if (!sigma.empty()) o["sigma"] = sigma;
  if (r.has_a2 && r.delta_rad) o["delta_rad"] = *r.delta_rad;
  if (r.has_a2 && !r.accelerometers.empty()) {
    ordered_json list = ordered_json::array();
    for (const AccelPosition& a : r.accelerometers) {
      list.push_back({{"name", a.name},
                      {"p_in_a1", Vec2Json(a.p_in_a1)},
                      {"distance_joint_m", a.distance_joint_m},
                      {"delta_rad", a.delta_rad},
                      {"mirrored", a.mirrored}});
    }
    o["accelerometers"] = list;
  }
  if (r.extra.is_object()) {
    for (auto it = r.extra.begin(); it != r.extra.end(); ++it) {
      if (DocumentedKeys().count(it.key()) == 0) o[it.key()] = ordered_json(it.value());
    }
  }
  return o;
}

std::string PositioningResultToJsonLine(const PositioningResult& result) {
  return PositioningResultToJson(result).dump(-1, ' ', false, json::error_handler_t::replace);
}

Result<PositioningResult> PositioningResultFromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("positioning result must be a JSON object");
  PositioningResult r;
  const auto method = j.find("method");
  if (method == j.end() || !method->is_string())
    return InvalidArgument("method: expected a string");
  r.method = method->get<std::string>();
  const auto converged = j.find("converged");
  if (converged == j.end() || !converged->is_boolean()) {
    return InvalidArgument("converged: expected true or false");
  }
  r.converged = converged->get<bool>();
  ACCELPOS_RETURN_IF_ERROR(ReadNumber(j, "converged_after_s", "", false, &r.converged_after_s));
  r.has_a2 = j.contains("l");
  ACCELPOS_RETURN_IF_ERROR(ReadVec2(j, "joint_in_a1", "", &r.joint_in_a1));
  ACCELPOS_RETURN_IF_ERROR(
      ReadRequiredNumber(j, "distance_joint_a1_m", "", &r.distance_joint_a1_m));
  if (r.has_a2) {
    ACCELPOS_RETURN_IF_ERROR(ReadVec2(j, "l", "", &r.l_in_a1));
    ACCELPOS_RETURN_IF_ERROR(ReadVec2(j, "r", "", &r.r_in_a1));
    ACCELPOS_RETURN_IF_ERROR(ReadRequiredNumber(j, "distance_a1_a2_m", "", &r.distance_a1_a2_m));
    ACCELPOS_RETURN_IF_ERROR(
        ReadRequiredNumber(j, "distance_joint_a2_m", "", &r.distance_joint_a2_m));
    ACCELPOS_RETURN_IF_ERROR(ReadNumber(j, "delta_rad", "", false, &r.delta_rad));
  }
  if (const auto sigma = j.find("sigma"); sigma != j.end()) {
    if (!sigma->is_object()) return InvalidArgument("sigma: expected an object");
    ACCELPOS_RETURN_IF_ERROR(
        ReadNumber(*sigma, "distance_a1_a2_m", "sigma.", false, &r.sigma.distance_a1_a2_m));
    ACCELPOS_RETURN_IF_ERROR(
        ReadNumber(*sigma, "distance_joint_a1_m", "sigma.", false, &r.sigma.distance_joint_a1_m));
    ACCELPOS_RETURN_IF_ERROR(
        ReadNumber(*sigma, "distance_joint_a2_m", "sigma.", false, &r.sigma.distance_joint_a2_m));
  }
  if (const auto list = j.find("accelerometers"); list != j.end()) {
    if (!list->is_array()) return InvalidArgument("accelerometers: expected an array");
    for (std::size_t i = 0; i < list->size(); ++i) {
      AccelPosition a;
      ACCELPOS_RETURN_IF_ERROR(
          ReadAccelPosition((*list)[i], fmt::format("accelerometers[{}]", i), &a));
      r.accelerometers.push_back(std::move(a));
    }
  }
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (DocumentedKeys().count(it.key()) == 0) r.extra[it.key()] = it.value();
  }
  return r;
}

Result<PositioningResult> ParsePositioningResultJson(std::string_view text) {
  json j;
  try {
    j = json::parse(text.begin(), text.end());
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("not valid JSON: ") + e.what());
  }
  return PositioningResultFromJson(j);
}

}  // namespace accelpos
