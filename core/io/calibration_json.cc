// Calibration JSON reader and writer (formats.md, "Calibration (JSON)"); the validation rules
// are in calibration_validation.cc.
#include "core/io/calibration_json.h"

#include <cmath>
#include <limits>
#include <set>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "core/io/file_util.h"

namespace accelpos {
namespace {

using nlohmann::json;
using nlohmann::ordered_json;

// Deeper nesting is refused before anything recursive (comparison, dump) touches it.
constexpr int kMaxJsonDepth = 64;
// Calibration files are small; this bounds what a reader loads.
constexpr std::size_t kMaxCalibrationFileBytes = std::size_t{16} << 20;

const char* TypeName(const json& v) { return v.type_name(); }

// One JSON object being read: remembers which members were used so that the others can be
// kept in the unknown-field tree at the same path.
struct ObjectView {
  const json* value = nullptr;    // an object (or nullptr when absent)
  std::string path;               // "accelerometers.a2"
  std::vector<std::string> keys;  // the same path as keys
  std::set<std::string, std::less<>> used;
};

// Reads with a sticky first error: after a failure every call returns its default and the
// caller checks status() once at the end.
class Reader {
 public:
  const Status& status() const { return status_; }
  json TakeUnknown() { return std::move(unknown_); }

  void Fail(std::string message) {
    if (status_.ok()) status_ = InvalidArgument(std::move(message));
  }

  static std::string Join(const std::string& path, std::string_view key) {
    return path.empty() ? std::string(key) : path + "." + std::string(key);
  }

  // A child object of `parent` (absent -> nullopt; wrong type -> error).
  std::optional<ObjectView> Object(ObjectView& parent, std::string_view key) {
    const json* v = Member(parent, key);
    if (v == nullptr) return std::nullopt;
    const std::string path = Join(parent.path, key);
    if (!v->is_object()) {
      Fail(fmt::format("{}: expected an object (got {})", path, TypeName(*v)));
      return std::nullopt;
    }
    ObjectView child{v, path, parent.keys, {}};
    child.keys.emplace_back(key);
    return child;
  }

  const json* Member(ObjectView& o, std::string_view key) {
    if (o.value == nullptr) return nullptr;
    const auto it = o.value->find(key);
    if (it == o.value->end()) return nullptr;
    o.used.emplace(key);
    return &*it;
  }

  std::optional<double> Number(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    return AsNumber(*v, Join(o.path, key));
  }

  std::optional<double> AsNumber(const json& v, const std::string& path) {
    if (!v.is_number()) {
      Fail(fmt::format("{}: expected a number (got {})", path, TypeName(v)));
      return std::nullopt;
    }
    const double d = v.get<double>();
    if (!std::isfinite(d)) {
      Fail(path + ": not a finite number");
      return std::nullopt;
    }
    return d;
  }

  std::optional<std::int64_t> Integer(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    const std::string path = Join(o.path, key);
    if (v->is_number_integer() && !v->is_number_unsigned()) return v->get<std::int64_t>();
    if (v->is_number_unsigned() &&
        v->get<std::uint64_t>() <= std::uint64_t{std::numeric_limits<std::int64_t>::max()}) {
      return static_cast<std::int64_t>(v->get<std::uint64_t>());
    }
    // 2^62: integral doubles below it convert exactly and leave room for any count we use.
    constexpr double kMaxIntegralDouble = 4611686018427387904.0;
    if (v->is_number_float()) {
      const double d = v->get<double>();
      if (std::isfinite(d) && d == std::floor(d) && std::abs(d) < kMaxIntegralDouble) {
        return static_cast<std::int64_t>(d);
      }
    }
    Fail(fmt::format("{}: expected an integer (got {})", path, v->dump()));
    return std::nullopt;
  }

  std::optional<int> SmallInt(ObjectView& o, std::string_view key) {
    const std::optional<std::int64_t> v = Integer(o, key);
    if (!v) return std::nullopt;
    if (*v < std::numeric_limits<int>::min() || *v > std::numeric_limits<int>::max()) {
      Fail(fmt::format("{}: integer out of range ({})", Join(o.path, key), *v));
      return std::nullopt;
    }
    return static_cast<int>(*v);
  }

  std::optional<bool> Bool(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    if (!v->is_boolean()) {
      Fail(fmt::format("{}: expected true or false (got {})", Join(o.path, key), TypeName(*v)));
      return std::nullopt;
    }
    return v->get<bool>();
  }

  std::optional<std::string> String(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    if (!v->is_string()) {
      Fail(fmt::format("{}: expected a string (got {})", Join(o.path, key), TypeName(*v)));
      return std::nullopt;
    }
    return v->get<std::string>();
  }

  std::optional<std::vector<double>> NumberArray(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    return AsNumberArray(*v, Join(o.path, key), -1);
  }

  // expected_size < 0: any size.
  std::optional<std::vector<double>> AsNumberArray(const json& v, const std::string& path,
                                                   int expected_size) {
    if (!v.is_array() ||
        (expected_size >= 0 && v.size() != static_cast<std::size_t>(expected_size))) {
      Fail(expected_size >= 0
               ? fmt::format("{}: expected an array of {} numbers", path, expected_size)
               : fmt::format("{}: expected an array of numbers (got {})", path, TypeName(v)));
      return std::nullopt;
    }
    std::vector<double> out;
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::optional<double> d = AsNumber(v[i], fmt::format("{}[{}]", path, i));
      if (!d) return std::nullopt;
      out.push_back(*d);
    }
    return out;
  }

  std::optional<Vec2> Vector2(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    const auto a = AsNumberArray(*v, Join(o.path, key), 2);
    if (!a) return std::nullopt;
    return Vec2((*a)[0], (*a)[1]);
  }

  std::optional<Mat2> Matrix2(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return std::nullopt;
    const std::string path = Join(o.path, key);
    if (!v->is_array() || v->size() != 2) {
      Fail(path + ": expected a 2x2 matrix [[a, b], [c, d]]");
      return std::nullopt;
    }
    Mat2 m;
    for (int r = 0; r < 2; ++r) {
      const auto row = AsNumberArray((*v)[r], fmt::format("{}[{}]", path, r), 2);
      if (!row) return std::nullopt;
      m(r, 0) = (*row)[0];
      m(r, 1) = (*row)[1];
    }
    return m;
  }

  // A member that must be an object or absent and is kept as JSON (allan, details).
  json FreeObject(ObjectView& o, std::string_view key) {
    const json* v = Member(o, key);
    if (v == nullptr) return json();
    if (!v->is_object()) {
      Fail(fmt::format("{}: expected an object (got {})", Join(o.path, key), TypeName(*v)));
      return json();
    }
    return *v;
  }

  // Moves the members of `o` that nobody read into the unknown tree.
  void Finish(const ObjectView& o) {
    if (o.value == nullptr) return;
    for (auto it = o.value->begin(); it != o.value->end(); ++it) {
      if (o.used.count(it.key()) > 0) continue;
      json* node = &unknown_;
      for (const std::string& k : o.keys) node = &(*node)[k];
      (*node)[it.key()] = it.value();
    }
  }

  std::optional<Provenance> ProvenanceAt(ObjectView& parent, std::string_view key) {
    std::optional<ObjectView> o = Object(parent, key);
    if (!o) return std::nullopt;
    return ProvenanceIn(*o);
  }

  Provenance ProvenanceIn(ObjectView& o) {
    Provenance p;
    p.method = String(o, "method").value_or("");
    p.recording_sha256 = String(o, "recording_sha256").value_or("");
    p.samples = Integer(o, "samples").value_or(0);
    p.spread = Number(o, "spread");
    p.created_at = String(o, "created_at").value_or("");
    p.by = String(o, "by").value_or("");
    p.details = FreeObject(o, "details");
    Finish(o);
    return p;
  }

 private:
  Status status_;
  json unknown_ = json::object();
};

void ReadGyro(Reader& rd, ObjectView& top, Calibration* cal) {
  std::optional<ObjectView> g = rd.Object(top, "gyro");
  if (!g) return;
  GyroCalibration gyro;
  gyro.offset = rd.Number(*g, "offset").value_or(0.0);
  gyro.offset_drift_per_s = rd.Number(*g, "offset_drift_per_s").value_or(0.0);
  gyro.sensitivity_per_rad_s = rd.Number(*g, "sensitivity_per_rad_s").value_or(1.0);
  if (std::optional<ObjectView> sigma = rd.Object(*g, "sigma")) {
    gyro.offset_sigma = rd.Number(*sigma, "offset");
    gyro.sensitivity_sigma = rd.Number(*sigma, "sensitivity_per_rad_s");
    rd.Finish(*sigma);
  }
  if (std::optional<ObjectView> prov = rd.Object(*g, "provenance")) {
    gyro.offset_provenance = rd.ProvenanceAt(*prov, "offset");
    gyro.sensitivity_provenance = rd.ProvenanceAt(*prov, "sensitivity");
    rd.Finish(*prov);
  }
  if (std::optional<ObjectView> nm = rd.Object(*g, "noise_model")) {
    GyroNoiseModel model;
    if (std::optional<ObjectView> a = rd.Object(*nm, "arma")) {
      ArmaModel arma;
      arma.ar = rd.NumberArray(*a, "ar").value_or(std::vector<double>{});
      arma.ma = rd.NumberArray(*a, "ma").value_or(std::vector<double>{});
      arma.p = rd.SmallInt(*a, "p").value_or(static_cast<int>(arma.ar.size()));
      arma.q = rd.SmallInt(*a, "q").value_or(static_cast<int>(arma.ma.size()));
      arma.sigma2 = rd.Number(*a, "sigma2").value_or(0.0);
      rd.Finish(*a);
      model.arma = std::move(arma);
    }
    model.notch_hz = rd.Number(*nm, "notch_hz");
    model.allan = rd.FreeObject(*nm, "allan");
    model.provenance = rd.ProvenanceAt(*nm, "provenance");
    rd.Finish(*nm);
    gyro.noise_model = std::move(model);
  }
  if (std::optional<ObjectView> f = rd.Object(*g, "filter")) {
    GyroFilterSettings filter;
    filter.sg_order = rd.SmallInt(*f, "sg_order").value_or(filter.sg_order);
    filter.sg_window = rd.SmallInt(*f, "sg_window").value_or(filter.sg_window);
    filter.notch_hz = rd.Number(*f, "notch_hz");
    filter.notch_bandwidth_hz = rd.Number(*f, "notch_bandwidth_hz").value_or(0.5);
    filter.hf_q = rd.Number(*f, "hf_q");
    filter.provenance = rd.ProvenanceAt(*f, "provenance");
    rd.Finish(*f);
    gyro.filter = std::move(filter);
  }
  rd.Finish(*g);
  cal->gyro = std::move(gyro);
}

// a1..a8 -> 0..7; other a<digits> -> -2 (refused); anything else -> -1 (kept as unknown).
int AccelIndex(std::string_view name) {
  if (name.size() < 2 || name[0] != 'a') return -1;
  for (char c : name.substr(1)) {
    if (c < '0' || c > '9') return -1;
  }
  if (name.size() == 2 && name[1] >= '1' && name[1] < '1' + kMaxAccelerometers) {
    return name[1] - '1';
  }
  return -2;
}

void ReadAccel(Reader& rd, ObjectView& o, const Calibration& cal, AccelCalibration* a) {
  a->bias = rd.Vector2(o, "bias").value_or(Vec2::Zero());
  const Mat2 default_s =
      cal.raw_units == RawUnits::kSi ? Mat2(cal.gravity_mps2 * Mat2::Identity()) : Mat2::Identity();
  a->sensitivity_per_g = rd.Matrix2(o, "sensitivity_per_g").value_or(default_s);
  a->delta_rad = rd.Number(o, "delta_rad").value_or(0.0);
  a->mirrored = rd.Bool(o, "mirrored").value_or(false);
  if (std::optional<ObjectView> sigma = rd.Object(o, "sigma")) {
    a->bias_sigma = rd.Vector2(*sigma, "bias");
    a->sensitivity_sigma = rd.Matrix2(*sigma, "sensitivity_per_g");
    a->delta_sigma_rad = rd.Number(*sigma, "delta_rad");
    rd.Finish(*sigma);
  }
  if (std::optional<ObjectView> prov = rd.Object(o, "provenance")) {
    a->bias_provenance = rd.ProvenanceAt(*prov, "bias");
    a->sensitivity_provenance = rd.ProvenanceAt(*prov, "sensitivity");
    a->alignment_provenance = rd.ProvenanceAt(*prov, "alignment");
    rd.Finish(*prov);
  }
}

void ReadAccelerometers(Reader& rd, ObjectView& top, Calibration* cal) {
  std::optional<ObjectView> accs = rd.Object(top, "accelerometers");
  if (!accs) return;
  for (auto it = accs->value->begin(); it != accs->value->end(); ++it) {
    const int k = AccelIndex(it.key());
    if (k == -1) continue;  // kept by Finish
    if (k == -2) {
      rd.Fail(fmt::format("accelerometers.{}: unknown accelerometer (a1..a{} are supported)",
                          it.key(), kMaxAccelerometers));
      return;
    }
    std::optional<ObjectView> o = rd.Object(*accs, it.key());
    if (!o) return;
    AccelCalibration a;
    ReadAccel(rd, *o, *cal, &a);
    rd.Finish(*o);
    cal->accelerometers[k] = std::move(a);
  }
  rd.Finish(*accs);
}

Result<json> ParseJsonText(std::string_view text) {
  bool too_deep = false;
  const json::parser_callback_t limit_depth = [&too_deep](int depth, json::parse_event_t, json&) {
    if (depth > kMaxJsonDepth) too_deep = true;
    return !too_deep;
  };
  try {
    json j = json::parse(text.begin(), text.end(), limit_depth);
    if (too_deep) return InvalidArgument(fmt::format("JSON nested deeper than {}", kMaxJsonDepth));
    return j;
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("not valid JSON: ") + e.what());
  }
}

}  // namespace

Result<Provenance> ProvenanceFromJson(const json& value, const std::string& path) {
  if (!value.is_object()) {
    return InvalidArgument(fmt::format("{}: expected an object (got {})", path, TypeName(value)));
  }
  Reader rd;
  ObjectView o{&value, path, {}, {}};
  Provenance p = rd.ProvenanceIn(o);
  if (!rd.status().ok()) return rd.status();
  return p;
}

Result<Calibration> CalibrationFromJson(const json& value) {
  if (!value.is_object()) {
    return InvalidArgument(
        fmt::format("calibration must be a JSON object (got {})", TypeName(value)));
  }
  Reader rd;
  ObjectView top{&value, "", {}, {}};
  Calibration cal;
  try {
    if (std::optional<std::string> format = rd.String(top, "format")) {
      if (*format != kCalibrationFormat) {
        return InvalidArgument(
            fmt::format("format: unsupported '{}' (expected {})", *format, kCalibrationFormat));
      }
    }
    cal.sensor_set = rd.String(top, "sensor_set").value_or("");
    if (std::optional<std::string> units = rd.String(top, "raw_units")) {
      Result<RawUnits> parsed = ParseRawUnits(*units);
      if (!parsed.ok()) return parsed.status().WithContext("raw_units");
      cal.raw_units = *parsed;
    }
    cal.gravity_mps2 = rd.Number(top, "gravity_mps2").value_or(kStandardGravityMps2);
    ReadGyro(rd, top, &cal);
    ReadAccelerometers(rd, top, &cal);
    rd.Finish(top);
  } catch (const json::exception& e) {
    return Internal(std::string("reading calibration: ") + e.what());
  }
  if (!rd.status().ok()) return rd.status();
  cal.unknown_fields = rd.TakeUnknown();
  ACCELPOS_RETURN_IF_ERROR(ValidateCalibration(cal));
  return cal;
}

Result<Calibration> ParseCalibrationJson(std::string_view text) {
  ACCELPOS_ASSIGN_OR_RETURN(const json value, ParseJsonText(text));
  return CalibrationFromJson(value);
}

Result<Calibration> ReadCalibrationFile(const std::string& path) {
  ACCELPOS_ASSIGN_OR_RETURN(const std::string text,
                            ReadFileToString(path, kMaxCalibrationFileBytes));
  Result<Calibration> cal = ParseCalibrationJson(text);
  if (!cal.ok()) return cal.status().WithContext(path);
  return cal;
}

// ---- Writing ----

namespace {

ordered_json Vec2Json(const Vec2& v) { return ordered_json::array({v.x(), v.y()}); }
ordered_json Mat2Json(const Mat2& m) {
  return ordered_json::array(
      {ordered_json::array({m(0, 0), m(0, 1)}), ordered_json::array({m(1, 0), m(1, 1)})});
}

ordered_json GyroJson(const GyroCalibration& g) {
  ordered_json o = ordered_json::object();
  o["offset"] = g.offset;
  o["offset_drift_per_s"] = g.offset_drift_per_s;
  o["sensitivity_per_rad_s"] = g.sensitivity_per_rad_s;
  ordered_json sigma = ordered_json::object();
  if (g.offset_sigma) sigma["offset"] = *g.offset_sigma;
  if (g.sensitivity_sigma) sigma["sensitivity_per_rad_s"] = *g.sensitivity_sigma;
  if (!sigma.empty()) o["sigma"] = sigma;
  ordered_json prov = ordered_json::object();
  if (g.offset_provenance) prov["offset"] = ProvenanceToJson(*g.offset_provenance);
  if (g.sensitivity_provenance) prov["sensitivity"] = ProvenanceToJson(*g.sensitivity_provenance);
  if (!prov.empty()) o["provenance"] = prov;
  if (g.noise_model) {
    const GyroNoiseModel& m = *g.noise_model;
    ordered_json nm = ordered_json::object();
    if (m.arma) {
      nm["arma"] = {{"p", m.arma->p},
                    {"q", m.arma->q},
                    {"ar", m.arma->ar},
                    {"ma", m.arma->ma},
                    {"sigma2", m.arma->sigma2}};
    }
    if (m.notch_hz) nm["notch_hz"] = *m.notch_hz;
    if (!m.allan.is_null()) nm["allan"] = ordered_json(m.allan);
    if (m.provenance) nm["provenance"] = ProvenanceToJson(*m.provenance);
    o["noise_model"] = nm;
  }
  if (g.filter) {
    const GyroFilterSettings& f = *g.filter;
    ordered_json fj = {{"sg_order", f.sg_order}, {"sg_window", f.sg_window}};
    if (f.notch_hz) fj["notch_hz"] = *f.notch_hz;
    fj["notch_bandwidth_hz"] = f.notch_bandwidth_hz;
    if (f.hf_q) fj["hf_q"] = *f.hf_q;
    if (f.provenance) fj["provenance"] = ProvenanceToJson(*f.provenance);
    o["filter"] = fj;
  }
  return o;
}

ordered_json AccelJson(const AccelCalibration& a) {
  ordered_json o = {{"bias", Vec2Json(a.bias)},
                    {"sensitivity_per_g", Mat2Json(a.sensitivity_per_g)},
                    {"delta_rad", a.delta_rad},
                    {"mirrored", a.mirrored}};
  ordered_json sigma = ordered_json::object();
  if (a.bias_sigma) sigma["bias"] = Vec2Json(*a.bias_sigma);
  if (a.sensitivity_sigma) sigma["sensitivity_per_g"] = Mat2Json(*a.sensitivity_sigma);
  if (a.delta_sigma_rad) sigma["delta_rad"] = *a.delta_sigma_rad;
  if (!sigma.empty()) o["sigma"] = sigma;
  ordered_json prov = ordered_json::object();
  if (a.bias_provenance) prov["bias"] = ProvenanceToJson(*a.bias_provenance);
  if (a.sensitivity_provenance) prov["sensitivity"] = ProvenanceToJson(*a.sensitivity_provenance);
  if (a.alignment_provenance) prov["alignment"] = ProvenanceToJson(*a.alignment_provenance);
  if (!prov.empty()) o["provenance"] = prov;
  return o;
}

// Adds unknown members without overriding anything written from the struct.
void MergeUnknown(const json& unknown, ordered_json* target) {
  for (auto it = unknown.begin(); it != unknown.end(); ++it) {
    const auto existing = target->find(it.key());
    if (existing == target->end()) {
      (*target)[it.key()] = ordered_json(it.value());
    } else if (existing->is_object() && it.value().is_object()) {
      MergeUnknown(it.value(), &*existing);
    }
  }
}

}  // namespace

ordered_json ProvenanceToJson(const Provenance& p) {
  ordered_json o = {{"method", p.method}};
  if (!p.recording_sha256.empty()) o["recording_sha256"] = p.recording_sha256;
  o["samples"] = p.samples;
  if (p.spread) o["spread"] = *p.spread;
  if (!p.created_at.empty()) o["created_at"] = p.created_at;
  if (!p.by.empty()) o["by"] = p.by;
  if (!p.details.is_null()) o["details"] = ordered_json(p.details);
  return o;
}

ordered_json CalibrationToJsonValue(const Calibration& cal) {
  ordered_json o = {{"format", kCalibrationFormat},
                    {"sensor_set", cal.sensor_set},
                    {"raw_units", RawUnitsName(cal.raw_units)},
                    {"gravity_mps2", cal.gravity_mps2}};
  if (cal.gyro) o["gyro"] = GyroJson(*cal.gyro);
  ordered_json accs = ordered_json::object();
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (cal.accelerometers[k]) accs[AccelName(k)] = AccelJson(*cal.accelerometers[k]);
  }
  if (!accs.empty()) o["accelerometers"] = accs;
  if (cal.unknown_fields.is_object() && !cal.unknown_fields.empty()) {
    // Unknown members inside a component the struct no longer has go with the component.
    json unknown = cal.unknown_fields;
    if (!cal.gyro) unknown.erase("gyro");
    if (cal.gyro && unknown.contains("gyro") && unknown["gyro"].is_object()) {
      if (!cal.gyro->noise_model) unknown["gyro"].erase("noise_model");
      if (!cal.gyro->filter) unknown["gyro"].erase("filter");
    }
    if (unknown.contains("accelerometers") && unknown["accelerometers"].is_object()) {
      for (int k = 0; k < kMaxAccelerometers; ++k) {
        if (!cal.accelerometers[k]) unknown["accelerometers"].erase(AccelName(k));
      }
    }
    MergeUnknown(unknown, &o);
  }
  return o;
}

std::string CalibrationToJson(const Calibration& cal, int indent) {
  return CalibrationToJsonValue(cal).dump(indent, ' ', false, json::error_handler_t::replace) +
         "\n";
}

Status WriteCalibrationFile(const std::string& path, const Calibration& cal) {
  ACCELPOS_RETURN_IF_ERROR(ValidateCalibration(cal));
  return WriteFileAtomically(path, CalibrationToJson(cal));
}

}  // namespace accelpos
