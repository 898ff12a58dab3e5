#include "core/io/calibration_json.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/core/io/io_testing.h"

namespace accelpos {
namespace {

using nlohmann::json;
using ::testing::HasSubstr;

// formats.md, "Calibration (JSON)", verbatim.
constexpr const char* kExample = R"({
  "format": "accelpos-calibration-v1",
  "sensor_set": "pendulum-1",
  "raw_units": "volts",
  "gravity_mps2": 9.80665,
  "gyro": { "offset": 2.40733, "sensitivity_per_rad_s": 1.4324 },
  "accelerometers": {
    "a1": { "bias": [1.3582, 1.3477],
            "sensitivity_per_g": [[-0.143378, -0.000160], [-0.000160, -0.145368]] },
    "a2": { "bias": [1.3594, 1.3550],
            "sensitivity_per_g": [[-0.145674, 0.000316], [0.000316, -0.144904]],
            "delta_rad": 0.0132, "mirrored": false }
  }
})";

json Example() { return json::parse(kExample); }

std::string ErrorOf(const json& j) {
  Result<Calibration> r = CalibrationFromJson(j);
  EXPECT_FALSE(r.ok()) << "accepted: " << j.dump();
  return r.ok() ? "" : r.status().message();
}

TEST(CalibrationJson, FormatsMdExampleParses) {
  Result<Calibration> r = ParseCalibrationJson(kExample);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->sensor_set, "pendulum-1");
  EXPECT_EQ(r->raw_units, RawUnits::kVolts);
  EXPECT_EQ(r->gravity_mps2, 9.80665);
  ASSERT_TRUE(r->gyro.has_value());
  EXPECT_EQ(r->gyro->offset, 2.40733);
  EXPECT_EQ(r->gyro->sensitivity_per_rad_s, 1.4324);
  ASSERT_TRUE(r->accelerometers[1].has_value());
  EXPECT_EQ(r->accelerometers[1]->sensitivity_per_g(0, 1), 0.000316);
  EXPECT_EQ(r->accelerometers[1]->delta_rad, 0.0132);
  EXPECT_FALSE(r->accelerometers[2].has_value());
  EXPECT_TRUE(r->unknown_fields.empty());
}

TEST(CalibrationJson, ExampleInTheSpecFileParses) {
  const std::string path = std::string(ACCELPOS_SHARED_DIR) + "/spec/formats.md";
  std::ifstream in(path);
  if (!in) GTEST_SKIP() << "no " << path;
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string md = ss.str();
  const std::size_t start = md.find("```json", md.find("## Calibration (JSON)"));
  ASSERT_NE(start, std::string::npos);
  const std::size_t body = md.find('\n', start) + 1;
  const std::string text = md.substr(body, md.find("```", body) - body);
  Result<Calibration> r = ParseCalibrationJson(text);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(*r, *ParseCalibrationJson(kExample));
}

TEST(CalibrationJson, FullCalibrationRoundTripsEqual) {
  json j = Example();
  j["gyro"]["offset_drift_per_s"] = -1.5e-6;
  j["gyro"]["sigma"] = {{"offset", 1e-4}, {"sensitivity_per_rad_s", 2e-3}};
  j["gyro"]["provenance"]["offset"] = {
      {"method", "gyro-offset"},
      {"recording_sha256", "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"},
      {"samples", 60000},
      {"spread", 0.02},
      {"created_at", "2026-12-13T12:00:00Z"},
      {"by", "accelpos calib compute gyro-offset"},
      {"details", {{"segments", 3}}}};
  j["gyro"]["noise_model"] = {
      {"arma", {{"p", 2}, {"q", 1}, {"ar", {0.5, -0.1}}, {"ma", {0.3}}, {"sigma2", 1.2e-7}}},
      {"notch_hz", 49.8},
      {"allan", {{"arw_rad_per_sqrt_s", 3e-4}}},
      {"provenance", {{"method", "noise-model"}, {"samples", 10}}}};
  j["gyro"]["filter"] = {{"sg_order", 3},
                         {"sg_window", 201},
                         {"notch_hz", 50.0},
                         {"notch_bandwidth_hz", 1.0},
                         {"hf_q", 1e-9}};
  j["accelerometers"]["a2"]["mirrored"] = true;
  j["accelerometers"]["a2"]["sigma"] = {{"bias", {1e-4, 2e-4}},
                                        {"sensitivity_per_g", {{1e-5, 2e-5}, {2e-5, 3e-5}}},
                                        {"delta_rad", 1e-3}};
  j["accelerometers"]["a2"]["provenance"]["alignment"] = {{"method", "alignment"}};
  Result<Calibration> first = CalibrationFromJson(j);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->gyro->noise_model->arma->ar, (std::vector<double>{0.5, -0.1}));
  EXPECT_EQ(first->gyro->offset_provenance->samples, 60000);
  EXPECT_EQ(*first->accelerometers[1]->bias_sigma, Vec2(1e-4, 2e-4));
  Result<Calibration> second = ParseCalibrationJson(CalibrationToJson(*first));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  EXPECT_EQ(*first, *second);
}

TEST(CalibrationJson, WrittenKeysFollowTheDocumentedOrder) {
  const std::string text = CalibrationToJson(*ParseCalibrationJson(kExample));
  EXPECT_LT(text.find("\"format\""), text.find("\"sensor_set\""));
  EXPECT_LT(text.find("\"raw_units\""), text.find("\"gyro\""));
  EXPECT_LT(text.find("\"gyro\""), text.find("\"accelerometers\""));
}

TEST(CalibrationJson, UnknownFieldsAreKeptAtEveryDepthAndWrittenBack) {
  json j = Example();
  j["vendor"] = {{"serial", "X-17"}};
  j["gyro"]["temperature_coefficient"] = 0.001;
  j["accelerometers"]["a1"]["mount"] = "left";
  j["accelerometers"]["ref_sensor"] = {{"bias", {0, 0}}};  // not a<digit>: kept
  Result<Calibration> first = CalibrationFromJson(j);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->unknown_fields["vendor"]["serial"], "X-17");
  EXPECT_EQ(first->unknown_fields["gyro"]["temperature_coefficient"], 0.001);
  EXPECT_EQ(first->unknown_fields["accelerometers"]["a1"]["mount"], "left");
  const json written = json::parse(CalibrationToJson(*first));
  EXPECT_EQ(written["vendor"], j["vendor"]);
  EXPECT_EQ(written["gyro"]["temperature_coefficient"], 0.001);
  EXPECT_EQ(written["accelerometers"]["ref_sensor"], j["accelerometers"]["ref_sensor"]);
  EXPECT_EQ(written["accelerometers"]["a1"]["mount"], "left");
  EXPECT_EQ(*first, *CalibrationFromJson(written));
}

TEST(CalibrationJson, FormatMissingIsV1OtherFormatRefused) {
  json j = Example();
  j.erase("format");
  EXPECT_TRUE(CalibrationFromJson(j).ok());
  j["format"] = "accelpos-calibration-v2";
  EXPECT_EQ(ErrorOf(j),
            "format: unsupported 'accelpos-calibration-v2' (expected accelpos-calibration-v1)");
}

TEST(CalibrationJson, SiDefaultsAndIdentityAreValid) {
  Result<Calibration> r =
      ParseCalibrationJson(R"({"raw_units": "si", "accelerometers": {"a1": {}}})");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->accelerometers[0]->sensitivity_per_g, kStandardGravityMps2 * Mat2::Identity());
  EXPECT_TRUE(ValidateCalibration(Calibration::IdentitySi(3)).ok());
}

TEST(CalibrationValidation, SensitivityMustBeSymmetric) {
  json j = Example();
  j["accelerometers"]["a2"]["sensitivity_per_g"] = {{-0.145674, -0.00016}, {0.0002, -0.144904}};
  EXPECT_EQ(ErrorOf(j),
            "accelerometers.a2.sensitivity_per_g: matrix is not symmetric (S12=-0.00016, "
            "S21=0.0002)");
}

TEST(CalibrationValidation, SensitivityMustNotBeSingular) {
  json j = Example();
  j["accelerometers"]["a1"]["sensitivity_per_g"] = {{-0.1, -0.1}, {-0.1, -0.1}};
  EXPECT_EQ(ErrorOf(j), "accelerometers.a1.sensitivity_per_g: matrix is singular (det=0)");
}

TEST(CalibrationValidation, GyroSensitivityNonZeroAndPlausible) {
  json j = Example();
  j["gyro"]["sensitivity_per_rad_s"] = 0;
  EXPECT_EQ(ErrorOf(j), "gyro.sensitivity_per_rad_s: must not be 0");
  j["gyro"]["sensitivity_per_rad_s"] = 1432.4;  // mV taken for V
  EXPECT_THAT(ErrorOf(j), HasSubstr("gyro.sensitivity_per_rad_s: |1432.4| is implausible"));
  j["raw_units"] = "counts";
  EXPECT_TRUE(CalibrationFromJson(j).ok());  // plausible in counts
}

TEST(CalibrationValidation, AccelerometerRangesDependOnUnits) {
  json j = Example();
  j["accelerometers"]["a1"]["sensitivity_per_g"] = {{-14.3, 0}, {0, -14.5}};
  EXPECT_THAT(ErrorOf(j), HasSubstr("accelerometers.a1.sensitivity_per_g: |S| entry 14.5 is "
                                    "implausible for raw_units volts"));
  json si = json::parse(R"({"raw_units":"si","gravity_mps2":9.81,
      "accelerometers":{"a1":{"sensitivity_per_g":[[1.0,0],[0,9.81]]}}})");
  EXPECT_THAT(ErrorOf(si), HasSubstr("accelerometers.a1.sensitivity_per_g: S11=1 is implausible "
                                     "for raw_units si"));
}

TEST(CalibrationValidation, GravityRange) {
  json j = Example();
  j["gravity_mps2"] = 1.0;
  EXPECT_EQ(ErrorOf(j), "gravity_mps2: 1 is outside [9.7, 9.9]");
}

TEST(CalibrationValidation, TypesAndShapesNameThePath) {
  json j = Example();
  j["accelerometers"]["a2"]["bias"] = {1.0};
  EXPECT_EQ(ErrorOf(j), "accelerometers.a2.bias: expected an array of 2 numbers");
  j = Example();
  j["gyro"]["offset"] = "2.4";
  EXPECT_EQ(ErrorOf(j), "gyro.offset: expected a number (got string)");
  j = Example();
  j["accelerometers"]["a2"]["mirrored"] = 0;
  EXPECT_EQ(ErrorOf(j), "accelerometers.a2.mirrored: expected true or false (got number)");
  j = Example();
  j["accelerometers"]["a1"]["sensitivity_per_g"][1] = {1.0, "x"};
  EXPECT_EQ(ErrorOf(j),
            "accelerometers.a1.sensitivity_per_g[1][1]: expected a number (got string)");
  j = Example();
  j["raw_units"] = "millivolts";
  EXPECT_EQ(ErrorOf(j), "raw_units: units must be one of volts, counts, si (got 'millivolts')");
}

TEST(CalibrationValidation, AccelerometerNamesBeyondA8AreRefused) {
  json j = Example();
  j["accelerometers"]["a9"] = j["accelerometers"]["a2"];
  EXPECT_EQ(ErrorOf(j), "accelerometers.a9: unknown accelerometer (a1..a8 are supported)");
  j = Example();
  j["accelerometers"]["a0"] = j["accelerometers"]["a2"];
  EXPECT_EQ(ErrorOf(j), "accelerometers.a0: unknown accelerometer (a1..a8 are supported)");
}

TEST(CalibrationValidation, AlignmentSigmaArmaFilterProvenance) {
  json j = Example();
  j["accelerometers"]["a1"]["delta_rad"] = 0.1;
  EXPECT_EQ(ErrorOf(j),
            "accelerometers.a1: a1 defines the frame (delta_rad must be 0, mirrored false)");
  j = Example();
  j["gyro"]["sigma"] = {{"offset", -1e-3}};
  EXPECT_EQ(ErrorOf(j), "gyro.sigma.offset: a standard uncertainty must be >= 0 (-0.001)");
  j = Example();
  j["gyro"]["noise_model"] = {{"arma", {{"p", 2}, {"ar", {0.5}}, {"sigma2", 1e-6}}}};
  EXPECT_EQ(ErrorOf(j), "gyro.noise_model.arma.ar: 1 coefficients for p = 2");
  j = Example();
  j["gyro"]["filter"] = {{"sg_order", 4}, {"sg_window", 300}};
  EXPECT_EQ(ErrorOf(j),
            "gyro.filter.sg_window: must be odd and larger than sg_order (300 with sg_order 4)");
  j = Example();
  j["gyro"]["provenance"]["offset"] = {{"method", "x"}, {"recording_sha256", "abc"}};
  EXPECT_EQ(ErrorOf(j), "gyro.provenance.offset.recording_sha256: expected 64 hexadecimal digits");
  j = Example();
  j["gyro"]["provenance"]["offset"] = {{"samples", 1.5}};
  EXPECT_EQ(ErrorOf(j), "gyro.provenance.offset.samples: expected an integer (got 1.5)");
}

TEST(CalibrationJson, MalformedJsonAndDeepNestingAreRefused) {
  EXPECT_THAT(ParseCalibrationJson("{\"gyro\": ").status().message(), HasSubstr("not valid JSON"));
  EXPECT_THAT(ParseCalibrationJson("[1]").status().message(), HasSubstr("must be a JSON object"));
  const std::string deep = "{\"x\":" + std::string(10000, '[') + std::string(10000, ']') + "}";
  EXPECT_THAT(ParseCalibrationJson(deep).status().message(), HasSubstr("nested deeper"));
}

TEST(CalibrationFile, WriteIsAtomicAndReadsBack) {
  testing::ScratchDir dir;
  const std::string path = dir.Path("cal.json");
  const Calibration cal = *ParseCalibrationJson(kExample);
  ASSERT_TRUE(WriteCalibrationFile(path, cal).ok());
  Result<Calibration> back = ReadCalibrationFile(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, cal);
  Calibration bad = cal;
  bad.gravity_mps2 = 0;
  EXPECT_FALSE(WriteCalibrationFile(path, bad).ok());  // refused before touching the file
  EXPECT_EQ(*ReadCalibrationFile(path), cal);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir.dir()),
                          std::filesystem::directory_iterator()),
            1);
  EXPECT_THAT(ReadCalibrationFile(dir.Path("none.json")).status().message(),
              HasSubstr("none.json"));
}

TEST(Provenance, StandaloneRoundTrip) {
  Provenance p;
  p.method = "dual-position/joint";
  p.samples = 12;
  p.spread = 0.5;
  p.details = {{"warnings", json::array({"short"})}};
  Result<Provenance> back = ProvenanceFromJson(json::parse(ProvenanceToJson(p).dump()), "x");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(*back, p);
}

}  // namespace
}  // namespace accelpos
