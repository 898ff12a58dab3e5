#include "storage/calibration_components.h"

#include <cstdlib>

namespace accelpos::storage {
namespace {

using nlohmann::json;

Status FieldError(const std::string& component, const std::string& field, const std::string& what) {
  return InvalidArgument(component + ": field '" + field + "' " + what);
}

Result<double> GetNumber(const json& obj, const char* field, const std::string& component) {
  const auto it = obj.find(field);
  if (it == obj.end()) return FieldError(component, field, "is missing");
  if (!it->is_number()) return FieldError(component, field, "must be a number");
  return it->get<double>();
}

// Absent or null -> nullopt.
Result<std::optional<double>> GetOptionalNumber(const json& obj, const char* field,
                                                const std::string& component) {
  const auto it = obj.find(field);
  if (it == obj.end() || it->is_null()) return std::optional<double>();
  if (!it->is_number()) return FieldError(component, field, "must be a number");
  return std::optional<double>(it->get<double>());
}

Result<int> GetInt(const json& obj, const char* field, const std::string& component) {
  const auto it = obj.find(field);
  if (it == obj.end()) return FieldError(component, field, "is missing");
  if (!it->is_number_integer()) return FieldError(component, field, "must be an integer");
  return it->get<int>();
}

Result<Vec2> ToVec2(const json& j, const std::string& component, const std::string& field) {
  if (!j.is_array() || j.size() != 2 || !j[0].is_number() || !j[1].is_number()) {
    return FieldError(component, field, "must be an array of 2 numbers");
  }
  return Vec2(j[0].get<double>(), j[1].get<double>());
}

Result<Mat2> ToMat2(const json& j, const std::string& component, const std::string& field) {
  if (!j.is_array() || j.size() != 2) {
    return FieldError(component, field, "must be a 2x2 array of numbers");
  }
  Mat2 m;
  for (int r = 0; r < 2; ++r) {
    const auto row = ToVec2(j[r], component, field);
    if (!row.ok()) return FieldError(component, field, "must be a 2x2 array of numbers");
    m.row(r) = row->transpose();
  }
  return m;
}

json FromVec2(const Vec2& v) { return json::array({v.x(), v.y()}); }
json FromMat2(const Mat2& m) {
  return json::array({json::array({m(0, 0), m(0, 1)}), json::array({m(1, 0), m(1, 1)})});
}

// A component's sigma has the shape of its value (formats.md: "same shape as the value"):
// an object keyed by the value's field names, e.g. {"offset": 4e-4} for gyro.offset, as the
// calibration file nests it under "sigma". Rows stored by earlier builds hold the bare field
// (a number, [x, y] or a 2x2 array); they are read as that field's sigma.
// Returns the JSON of `field`'s sigma, or null when absent.
json SigmaField(const json& sigma, const char* field) {
  if (sigma.is_null()) return json();
  if (!sigma.is_object()) return sigma;  // the bare form of earlier builds
  const auto it = sigma.find(field);
  if (it == sigma.end()) return json();
  return *it;
}

Result<std::optional<double>> SigmaNumber(const json& sigma, const std::string& component,
                                          const char* field) {
  const json s = SigmaField(sigma, field);
  if (s.is_null()) return std::optional<double>();
  if (!s.is_number()) {
    return FieldError(component, std::string("sigma.") + field, "must be a number");
  }
  return std::optional<double>(s.get<double>());
}

json SigmaObject(const char* field, json value) {
  if (value.is_null()) return json();
  return json{{field, std::move(value)}};
}

json OptionalToJson(const std::optional<double>& v) { return v ? json(*v) : json(); }

// "accel.a2.bias" -> index 1 and "bias"; -1 when not an accelerometer component.
int AccelIndex(const std::string& component, std::string* part) {
  if (component.rfind("accel.a", 0) != 0) return -1;
  const std::size_t dot = component.find('.', 7);
  if (dot == std::string::npos || dot == 7) return -1;
  const std::string digits = component.substr(7, dot - 7);
  for (char ch : digits) {
    if (ch < '0' || ch > '9') return -1;
  }
  if (digits.size() > 1) return -1;  // a1..a8 only
  const int k = digits[0] - '0';
  if (k < 1 || k > kMaxAccelerometers) return -1;
  *part = component.substr(dot + 1);
  return k - 1;
}

json NoiseModelToJson(const GyroNoiseModel& m) {
  json j = json::object();
  if (m.arma) {
    j["arma"] = {{"p", m.arma->p},
                 {"q", m.arma->q},
                 {"ar", m.arma->ar},
                 {"ma", m.arma->ma},
                 {"sigma2", m.arma->sigma2}};
  }
  if (m.notch_hz) j["notch_hz"] = *m.notch_hz;
  if (!m.allan.is_null()) j["allan"] = m.allan;
  return j;
}

Result<std::vector<double>> ToDoubles(const json& j, const std::string& component,
                                      const std::string& field) {
  if (!j.is_array()) return FieldError(component, field, "must be an array of numbers");
  std::vector<double> out;
  for (const auto& x : j) {
    if (!x.is_number()) return FieldError(component, field, "must be an array of numbers");
    out.push_back(x.get<double>());
  }
  return out;
}

Result<GyroNoiseModel> NoiseModelFromJson(const json& v, const std::string& c) {
  GyroNoiseModel m;
  if (const auto it = v.find("arma"); it != v.end() && !it->is_null()) {
    if (!it->is_object()) return FieldError(c, "arma", "must be an object");
    ArmaModel a;
    ACCELPOS_ASSIGN_OR_RETURN(a.p, GetInt(*it, "p", c + ".arma"));
    ACCELPOS_ASSIGN_OR_RETURN(a.q, GetInt(*it, "q", c + ".arma"));
    ACCELPOS_ASSIGN_OR_RETURN(a.ar, ToDoubles(it->value("ar", json::array()), c, "arma.ar"));
    ACCELPOS_ASSIGN_OR_RETURN(a.ma, ToDoubles(it->value("ma", json::array()), c, "arma.ma"));
    ACCELPOS_ASSIGN_OR_RETURN(a.sigma2, GetNumber(*it, "sigma2", c + ".arma"));
    if (static_cast<int>(a.ar.size()) != a.p || static_cast<int>(a.ma.size()) != a.q) {
      return FieldError(c, "arma", "must have p 'ar' and q 'ma' coefficients");
    }
    m.arma = a;
  }
  ACCELPOS_ASSIGN_OR_RETURN(m.notch_hz, GetOptionalNumber(v, "notch_hz", c));
  if (const auto it = v.find("allan"); it != v.end()) {
    if (!it->is_object() && !it->is_null()) return FieldError(c, "allan", "must be an object");
    m.allan = *it;
  }
  return m;
}

json FilterToJson(const GyroFilterSettings& f) {
  json j = {{"sg_order", f.sg_order},
            {"sg_window", f.sg_window},
            {"notch_bandwidth_hz", f.notch_bandwidth_hz}};
  if (f.notch_hz) j["notch_hz"] = *f.notch_hz;
  if (f.hf_q) j["hf_q"] = *f.hf_q;
  return j;
}

Result<GyroFilterSettings> FilterFromJson(const json& v, const std::string& c) {
  GyroFilterSettings f;
  ACCELPOS_ASSIGN_OR_RETURN(f.sg_order, GetInt(v, "sg_order", c));
  ACCELPOS_ASSIGN_OR_RETURN(f.sg_window, GetInt(v, "sg_window", c));
  ACCELPOS_ASSIGN_OR_RETURN(f.notch_hz, GetOptionalNumber(v, "notch_hz", c));
  ACCELPOS_ASSIGN_OR_RETURN(const std::optional<double> bw,
                            GetOptionalNumber(v, "notch_bandwidth_hz", c));
  if (bw) f.notch_bandwidth_hz = *bw;
  ACCELPOS_ASSIGN_OR_RETURN(f.hf_q, GetOptionalNumber(v, "hf_q", c));
  return f;
}

Status ApplyGyro(Calibration& cal, const ComponentValue& cv) {
  const std::string& c = cv.component;
  const json& v = cv.value;
  GyroCalibration g = cal.gyro.value_or(GyroCalibration{});
  if (c == "gyro.offset") {
    ACCELPOS_ASSIGN_OR_RETURN(g.offset, GetNumber(v, "offset", c));
    ACCELPOS_ASSIGN_OR_RETURN(const std::optional<double> drift,
                              GetOptionalNumber(v, "offset_drift_per_s", c));
    g.offset_drift_per_s = drift.value_or(0.0);
    ACCELPOS_ASSIGN_OR_RETURN(g.offset_sigma, SigmaNumber(cv.sigma, c, "offset"));
    g.offset_provenance = cv.provenance;
  } else if (c == "gyro.sensitivity") {
    ACCELPOS_ASSIGN_OR_RETURN(g.sensitivity_per_rad_s, GetNumber(v, "sensitivity_per_rad_s", c));
    if (g.sensitivity_per_rad_s == 0.0) {
      return FieldError(c, "sensitivity_per_rad_s", "must not be 0");
    }
    ACCELPOS_ASSIGN_OR_RETURN(g.sensitivity_sigma,
                              SigmaNumber(cv.sigma, c, "sensitivity_per_rad_s"));
    g.sensitivity_provenance = cv.provenance;
  } else if (c == "gyro.noise_model") {
    ACCELPOS_ASSIGN_OR_RETURN(GyroNoiseModel m, NoiseModelFromJson(v, c));
    m.provenance = cv.provenance;
    g.noise_model = m;
  } else if (c == "gyro.filter") {
    ACCELPOS_ASSIGN_OR_RETURN(GyroFilterSettings f, FilterFromJson(v, c));
    f.provenance = cv.provenance;
    g.filter = f;
  } else {
    return InvalidArgument("unknown calibration component '" + c + "'");
  }
  cal.gyro = g;
  return Status::Ok();
}

Status ApplyAccel(Calibration& cal, int k, const std::string& part, const ComponentValue& cv) {
  const std::string& c = cv.component;
  const json& v = cv.value;
  AccelCalibration a = cal.accelerometers[k].value_or(AccelCalibration{});
  if (part == "bias") {
    if (!v.contains("bias")) return FieldError(c, "bias", "is missing");
    ACCELPOS_ASSIGN_OR_RETURN(a.bias, ToVec2(v["bias"], c, "bias"));
    a.bias_sigma.reset();
    const json sigma = SigmaField(cv.sigma, "bias");
    if (!sigma.is_null()) {
      ACCELPOS_ASSIGN_OR_RETURN(a.bias_sigma, ToVec2(sigma, c, "sigma.bias"));
    }
    a.bias_provenance = cv.provenance;
  } else if (part == "sensitivity") {
    if (!v.contains("sensitivity_per_g")) return FieldError(c, "sensitivity_per_g", "is missing");
    ACCELPOS_ASSIGN_OR_RETURN(a.sensitivity_per_g,
                              ToMat2(v["sensitivity_per_g"], c, "sensitivity_per_g"));
    if (a.sensitivity_per_g.determinant() == 0.0) {
      return FieldError(c, "sensitivity_per_g", "must not be singular");
    }
    a.sensitivity_sigma.reset();
    const json sigma = SigmaField(cv.sigma, "sensitivity_per_g");
    if (!sigma.is_null()) {
      ACCELPOS_ASSIGN_OR_RETURN(a.sensitivity_sigma, ToMat2(sigma, c, "sigma.sensitivity_per_g"));
    }
    a.sensitivity_provenance = cv.provenance;
  } else if (part == "alignment") {
    ACCELPOS_ASSIGN_OR_RETURN(a.delta_rad, GetNumber(v, "delta_rad", c));
    const auto it = v.find("mirrored");
    if (it != v.end() && !it->is_boolean()) return FieldError(c, "mirrored", "must be a boolean");
    a.mirrored = it != v.end() && it->get<bool>();
    ACCELPOS_ASSIGN_OR_RETURN(a.delta_sigma_rad, SigmaNumber(cv.sigma, c, "delta_rad"));
    a.alignment_provenance = cv.provenance;
  } else {
    return InvalidArgument("unknown calibration component '" + c + "'");
  }
  cal.accelerometers[k] = a;
  return Status::Ok();
}

Status ApplyComponent(Calibration& cal, const ComponentValue& cv) {
  if (!cv.value.is_object()) {
    return InvalidArgument(cv.component + ": value must be a JSON object");
  }
  if (cv.component.rfind("gyro.", 0) == 0) return ApplyGyro(cal, cv);
  std::string part;
  const int k = AccelIndex(cv.component, &part);
  if (k < 0) return InvalidArgument("unknown calibration component '" + cv.component + "'");
  return ApplyAccel(cal, k, part, cv);
}

}  // namespace

bool IsKnownComponent(const std::string& component) {
  if (component == "gyro.offset" || component == "gyro.sensitivity" ||
      component == "gyro.noise_model" || component == "gyro.filter") {
    return true;
  }
  std::string part;
  return AccelIndex(component, &part) >= 0 &&
         (part == "bias" || part == "sensitivity" || part == "alignment");
}

std::vector<ComponentValue> SplitIntoComponents(const Calibration& cal) {
  std::vector<ComponentValue> out;
  if (cal.gyro) {
    const GyroCalibration& g = *cal.gyro;
    out.push_back({"gyro.offset",
                   {{"offset", g.offset}, {"offset_drift_per_s", g.offset_drift_per_s}},
                   SigmaObject("offset", OptionalToJson(g.offset_sigma)),
                   g.offset_provenance});
    out.push_back({"gyro.sensitivity",
                   {{"sensitivity_per_rad_s", g.sensitivity_per_rad_s}},
                   SigmaObject("sensitivity_per_rad_s", OptionalToJson(g.sensitivity_sigma)),
                   g.sensitivity_provenance});
    if (g.noise_model) {
      out.push_back({"gyro.noise_model", NoiseModelToJson(*g.noise_model), json(),
                     g.noise_model->provenance});
    }
    if (g.filter) {
      out.push_back({"gyro.filter", FilterToJson(*g.filter), json(), g.filter->provenance});
    }
  }
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!cal.accelerometers[k]) continue;
    const AccelCalibration& a = *cal.accelerometers[k];
    const std::string prefix = "accel." + AccelName(k) + ".";
    out.push_back({prefix + "bias",
                   {{"bias", FromVec2(a.bias)}},
                   SigmaObject("bias", a.bias_sigma ? FromVec2(*a.bias_sigma) : json()),
                   a.bias_provenance});
    out.push_back({prefix + "sensitivity",
                   {{"sensitivity_per_g", FromMat2(a.sensitivity_per_g)}},
                   SigmaObject("sensitivity_per_g",
                               a.sensitivity_sigma ? FromMat2(*a.sensitivity_sigma) : json()),
                   a.sensitivity_provenance});
    const bool identity_alignment =
        a.delta_rad == 0.0 && !a.mirrored && !a.delta_sigma_rad && !a.alignment_provenance;
    if (k > 0 || !identity_alignment) {
      out.push_back({prefix + "alignment",
                     {{"delta_rad", a.delta_rad}, {"mirrored", a.mirrored}},
                     SigmaObject("delta_rad", OptionalToJson(a.delta_sigma_rad)),
                     a.alignment_provenance});
    }
  }
  return out;
}

Result<Calibration> MergeComponents(Calibration base,
                                    const std::vector<ComponentValue>& components) {
  for (const ComponentValue& cv : components) {
    ACCELPOS_RETURN_IF_ERROR(ApplyComponent(base, cv));
  }
  return base;
}

nlohmann::json CanonicalSigma(const std::string& component, const json& sigma) {
  if (sigma.is_null() || sigma.is_object()) return sigma;
  const char* field = nullptr;
  std::string part;
  if (component == "gyro.offset") {
    field = "offset";
  } else if (component == "gyro.sensitivity") {
    field = "sensitivity_per_rad_s";
  } else if (AccelIndex(component, &part) >= 0) {
    if (part == "bias") field = "bias";
    if (part == "sensitivity") field = "sensitivity_per_g";
    if (part == "alignment") field = "delta_rad";
  }
  return field != nullptr ? SigmaObject(field, sigma) : sigma;
}

Status ValidateComponent(const ComponentValue& component) {
  if (!IsKnownComponent(component.component)) {
    return InvalidArgument("unknown calibration component '" + component.component +
                           "' (formats.md: gyro.offset, gyro.sensitivity, gyro.noise_model, "
                           "gyro.filter, accel.<a1..a8>.bias|sensitivity|alignment)");
  }
  Calibration scratch;
  return ApplyComponent(scratch, component);
}

json ProvenanceToJson(const Provenance& p) {
  json j = {{"method", p.method}, {"samples", p.samples}};
  if (!p.recording_sha256.empty()) j["recording_sha256"] = p.recording_sha256;
  if (p.spread) j["spread"] = *p.spread;
  if (!p.created_at.empty()) j["created_at"] = p.created_at;
  if (!p.by.empty()) j["by"] = p.by;
  if (!p.details.is_null()) j["details"] = p.details;
  return j;
}

Result<Provenance> ProvenanceFromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("provenance must be a JSON object");
  Provenance p;
  const auto text = [&](const char* field, std::string* out) -> Status {
    const auto it = j.find(field);
    if (it == j.end() || it->is_null()) return Status::Ok();
    if (!it->is_string()) return FieldError("provenance", field, "must be a string");
    *out = it->get<std::string>();
    return Status::Ok();
  };
  ACCELPOS_RETURN_IF_ERROR(text("method", &p.method));
  ACCELPOS_RETURN_IF_ERROR(text("recording_sha256", &p.recording_sha256));
  ACCELPOS_RETURN_IF_ERROR(text("created_at", &p.created_at));
  ACCELPOS_RETURN_IF_ERROR(text("by", &p.by));
  if (const auto it = j.find("samples"); it != j.end() && !it->is_null()) {
    if (!it->is_number_integer()) return FieldError("provenance", "samples", "must be an integer");
    p.samples = it->get<std::int64_t>();
  }
  ACCELPOS_ASSIGN_OR_RETURN(p.spread, GetOptionalNumber(j, "spread", "provenance"));
  if (const auto it = j.find("details"); it != j.end()) p.details = *it;
  return p;
}

CalibrationVersion ProposedVersionOf(const std::string& sensor_set,
                                     const ComponentValue& component) {
  CalibrationVersion v;
  v.sensor_set = sensor_set;
  v.component = component.component;
  v.value = component.value;
  v.sigma = component.sigma;
  v.provenance = component.provenance;
  return v;
}

}  // namespace accelpos::storage
