#include "core/io/result_json.h"

#include <gtest/gtest.h>

namespace accelpos {
namespace {

using nlohmann::json;

PositioningResult TwoAccelResult() {
  PositioningResult r;
  r.method = "ekf";
  r.converged = true;
  r.converged_after_s = 41.7;
  r.l_in_a1 = Vec2(0.4360, -0.0591);
  r.r_in_a1 = Vec2(0.2180, 0.6225);
  r.DeriveFromLR();
  r.sigma.distance_a1_a2_m = 0.0011;
  r.sigma.distance_joint_a1_m = 0.0014;
  r.sigma.distance_joint_a2_m = 0.0016;
  r.delta_rad = 0.0132;
  return r;
}

std::vector<std::string> Keys(const nlohmann::ordered_json& j) {
  std::vector<std::string> keys;
  for (auto it = j.begin(); it != j.end(); ++it) keys.push_back(it.key());
  return keys;
}

TEST(ResultJson, TwoAccelerometerFormInFormatsMdOrder) {
  PositioningResult r = TwoAccelResult();
  r.extra = {{"iterations", 12}};
  const nlohmann::ordered_json j = PositioningResultToJson(r);
  EXPECT_EQ(Keys(j),
            (std::vector<std::string>{"method", "converged", "converged_after_s", "l", "r",
                                      "joint_in_a1", "distance_a1_a2_m", "distance_joint_a1_m",
                                      "distance_joint_a2_m", "sigma", "delta_rad", "iterations"}));
  EXPECT_EQ(Keys(j["sigma"]), (std::vector<std::string>{"distance_a1_a2_m", "distance_joint_a1_m",
                                                        "distance_joint_a2_m"}));
  EXPECT_EQ(j["l"][1], -0.0591);
}

TEST(ResultJson, OneAccelerometerFormHasJointAndDistanceOnly) {
  PositioningResult r;
  r.method = "norm";
  r.converged = false;
  r.has_a2 = false;
  r.joint_in_a1 = Vec2(0.0, -0.652);
  r.distance_joint_a1_m = 0.652;
  r.sigma.distance_joint_a1_m = 0.002;
  const nlohmann::ordered_json j = PositioningResultToJson(r);
  EXPECT_EQ(Keys(j), (std::vector<std::string>{"method", "converged", "joint_in_a1",
                                               "distance_joint_a1_m", "sigma"}));
  Result<PositioningResult> back = ParsePositioningResultJson(j.dump());
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, r);
}

TEST(ResultJson, ThreeAccelerometerFormRoundTrips) {
  PositioningResult r = TwoAccelResult();
  r.method = "batch-ls";
  r.accelerometers = {{"a2", r.l_in_a1, r.distance_joint_a2_m, 0.0132, false},
                      {"a3", Vec2(-0.1, 0.3), 0.95, -0.5, true}};
  r.extra = {{"cost", 1.5e-3}, {"segments", json::array({1, 2})}};
  const std::string line = PositioningResultToJsonLine(r);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  Result<PositioningResult> back = ParsePositioningResultJson(line);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, r);
  EXPECT_LT(line.find("\"accelerometers\""), line.find("\"cost\""));
}

TEST(ResultJson, ExtraMembersNeverOverrideDocumentedKeys) {
  PositioningResult r = TwoAccelResult();
  r.extra = {{"method", "forged"}, {"note", "kept"}};
  const nlohmann::ordered_json j = PositioningResultToJson(r);
  EXPECT_EQ(j["method"], "ekf");
  EXPECT_EQ(j["note"], "kept");
}

TEST(ResultJson, FormatsMdExampleParses) {
  Result<PositioningResult> r = ParsePositioningResultJson(R"(
    { "method": "ekf", "converged": true, "converged_after_s": 41.7,
      "l": [0.4360, -0.0591], "r": [0.2180, 0.6225], "joint_in_a1": [0.0000, -0.6520],
      "distance_a1_a2_m": 0.440, "distance_joint_a1_m": 0.652, "distance_joint_a2_m": 0.736,
      "sigma": { "distance_a1_a2_m": 0.0011, "distance_joint_a1_m": 0.0014,
                 "distance_joint_a2_m": 0.0016 },
      "delta_rad": 0.0132 })");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_TRUE(r->has_a2);
  EXPECT_EQ(r->distance_joint_a2_m, 0.736);
  EXPECT_EQ(*r->sigma.distance_joint_a2_m, 0.0016);
  EXPECT_TRUE(r->extra.empty());
}

TEST(ResultJson, MalformedResultsNameTheField) {
  EXPECT_EQ(ParsePositioningResultJson(R"({"converged": true})").status().message(),
            "method: expected a string");
  EXPECT_EQ(ParsePositioningResultJson(
                R"({"method":"ekf","converged":true,"joint_in_a1":[0],"distance_joint_a1_m":1})")
                .status()
                .message(),
            "joint_in_a1: expected [x, y]");
}

}  // namespace
}  // namespace accelpos
