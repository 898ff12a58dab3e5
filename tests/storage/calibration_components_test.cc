#include "storage/calibration_components.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/storage/storage_testing.h"

namespace accelpos::storage {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::vector<std::string> Names(const std::vector<ComponentValue>& components) {
  std::vector<std::string> names;
  for (const auto& c : components) names.push_back(c.component);
  return names;
}

Calibration BaseOf(const Calibration& c) {
  Calibration base;
  base.sensor_set = c.sensor_set;
  base.raw_units = c.raw_units;
  base.gravity_mps2 = c.gravity_mps2;
  return base;
}

TEST(CalibrationComponents, SplitNamesEveryComponentOfFormatsMd) {
  const auto parts = SplitIntoComponents(testing::ExampleCalibration("rig"));
  // a1's alignment is the identity and carries nothing: it is left out.
  EXPECT_THAT(Names(parts),
              ElementsAre("gyro.offset", "gyro.sensitivity", "gyro.noise_model", "gyro.filter",
                          "accel.a1.bias", "accel.a1.sensitivity", "accel.a2.bias",
                          "accel.a2.sensitivity", "accel.a2.alignment"));
  for (const auto& p : parts) EXPECT_TRUE(IsKnownComponent(p.component)) << p.component;
}

TEST(CalibrationComponents, SplitUsesFormatsMdFieldNames) {
  const auto parts = SplitIntoComponents(testing::ExampleCalibration("rig"));
  EXPECT_EQ(parts[0].value.at("offset").get<double>(), 2.40733);
  // sigma has the value's shape (formats.md), as the calibration file nests it.
  EXPECT_EQ(parts[0].sigma.at("offset").get<double>(), 0.0004);
  EXPECT_EQ(parts[4].sigma.at("bias")[1].get<double>(), 0.0004);
  EXPECT_EQ(parts[8].sigma.at("delta_rad").get<double>(), 0.0007);
  EXPECT_EQ(parts[1].value.at("sensitivity_per_rad_s").get<double>(), 1.4324);
  EXPECT_EQ(parts[2].value.at("arma").at("ar").size(), 2u);
  EXPECT_EQ(parts[3].value.at("sg_window").get<int>(), 201);
  EXPECT_EQ(parts[4].value.at("bias")[1].get<double>(), 1.3477);
  EXPECT_EQ(parts[5].value.at("sensitivity_per_g")[0][1].get<double>(), -0.000160);
  EXPECT_EQ(parts[8].value.at("delta_rad").get<double>(), 0.0132);
  EXPECT_FALSE(parts[8].value.at("mirrored").get<bool>());
}

TEST(CalibrationComponents, MergeOfSplitRoundTripsExactly) {
  const Calibration original = testing::ExampleCalibration("rig");
  // Through JSON text, as storage keeps it: doubles must survive bit for bit.
  std::vector<ComponentValue> parts = SplitIntoComponents(original);
  for (auto& p : parts) {
    p.value = nlohmann::json::parse(p.value.dump());
    p.sigma = nlohmann::json::parse(p.sigma.dump());
  }
  const auto merged = MergeComponents(BaseOf(original), parts);
  ASSERT_TRUE(merged.ok()) << merged.status().ToString();
  EXPECT_EQ(*merged, original);
}

TEST(CalibrationComponents, MergeKeepsDefaultsForMissingParts) {
  const auto merged = MergeComponents(
      Calibration{}, {{"accel.a3.bias", {{"bias", {0.1, 0.2}}}, nullptr, std::nullopt}});
  ASSERT_TRUE(merged.ok()) << merged.status().ToString();
  ASSERT_TRUE(merged->accelerometers[2].has_value());
  EXPECT_EQ(merged->accelerometers[2]->bias, Vec2(0.1, 0.2));
  EXPECT_EQ(merged->accelerometers[2]->sensitivity_per_g, Mat2::Identity());
  EXPECT_FALSE(merged->gyro.has_value());
}

TEST(CalibrationComponents, BadValuesNameComponentAndField) {
  const auto missing = ValidateComponent({"gyro.offset", {{"ofset", 1.0}}, nullptr, std::nullopt});
  EXPECT_EQ(missing.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(missing.message(), HasSubstr("gyro.offset: field 'offset' is missing"));

  const auto singular = ValidateComponent(
      {"accel.a1.sensitivity", {{"sensitivity_per_g", {{1, 1}, {1, 1}}}}, nullptr, std::nullopt});
  EXPECT_THAT(singular.message(), HasSubstr("sensitivity_per_g' must not be singular"));

  const auto bad_sigma = ValidateComponent(
      {"accel.a2.bias", {{"bias", {1.0, 2.0}}}, nlohmann::json("x"), std::nullopt});
  EXPECT_THAT(bad_sigma.message(), HasSubstr("'sigma.bias' must be an array of 2 numbers"));
  const auto bad_scalar_sigma =
      ValidateComponent({"gyro.offset", {{"offset", 2.4}}, {{"offset", "x"}}, std::nullopt});
  EXPECT_THAT(bad_scalar_sigma.message(),
              HasSubstr("gyro.offset: field 'sigma.offset' must be a number"));

  const auto unknown = ValidateComponent({"accel.a9.bias", {{"bias", {1, 2}}}, nullptr, {}});
  EXPECT_THAT(unknown.message(), HasSubstr("unknown calibration component 'accel.a9.bias'"));
  EXPECT_FALSE(IsKnownComponent("gyro.offsets"));
  EXPECT_FALSE(IsKnownComponent("accel.a0.bias"));
  EXPECT_TRUE(IsKnownComponent("accel.a8.alignment"));
}

TEST(CalibrationComponents, SigmaOfEarlierBuildsIsReadAsTheFieldsSigma) {
  // Rows stored before the sigma shape was unified hold the bare field.
  const auto merged = MergeComponents(
      Calibration{}, {{"gyro.offset", {{"offset", 2.4}}, nlohmann::json(3e-4), std::nullopt},
                      {"accel.a1.bias", {{"bias", {1.3, 1.4}}}, {1e-4, 2e-4}, std::nullopt}});
  ASSERT_TRUE(merged.ok()) << merged.status().ToString();
  EXPECT_EQ(merged->gyro->offset_sigma, 3e-4);
  EXPECT_EQ(merged->accelerometers[0]->bias_sigma, Vec2(1e-4, 2e-4));
}

TEST(CalibrationComponents, ProvenanceRoundTrips) {
  const Provenance p = testing::ExampleProvenance("dual-position");
  const auto back = ProvenanceFromJson(nlohmann::json::parse(ProvenanceToJson(p).dump()));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, p);
  EXPECT_FALSE(ProvenanceFromJson({{"samples", "many"}}).ok());
}

}  // namespace
}  // namespace accelpos::storage
