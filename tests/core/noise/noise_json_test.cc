#include "core/noise/noise_json.h"

#include <gtest/gtest.h>

#include "tests/core/noise/noise_testing.h"

namespace accelpos::noise {
namespace {

TEST(NoiseJson, AllanAndCoefficientsCarryUnitsInTheirNames) {
  const auto w = testing::WhiteNoise(20000, 0.01, 4);
  AllanOptions o;
  o.tau0_s = 0.001;
  auto allan = ComputeAllan(w, o);
  ASSERT_TRUE(allan.ok());
  const nlohmann::json j = AllanToJson(*allan);
  ASSERT_EQ(j.size(), allan->points.size());
  EXPECT_DOUBLE_EQ(j[0].at("tau_s").get<double>(), 0.001);
  EXPECT_GT(j[0].at("error").get<double>(), 0.0);
  auto fit = FitIeeeSlopeLines(*allan, {});
  ASSERT_TRUE(fit.ok());
  const nlohmann::json c = IeeeCoefficientsToJson(*fit);
  ASSERT_TRUE(c.contains("angle_random_walk_n_rad_per_sqrt_s"));
  EXPECT_FALSE(c.contains("rate_ramp_r_rad_s2"));  // absent term: no key
  EXPECT_EQ(c.at("method"), "slope_lines");
}

TEST(NoiseJson, ArmaHasTheFormatsMdFields) {
  ArmaModel m;
  m.p = 1;
  m.q = 0;
  m.ar = {0.5};
  m.sigma2 = 1.0;
  auto fit = FitArma(testing::SimulateArma(m, 2000, 3), 1, 0, {});
  ASSERT_TRUE(fit.ok());
  const nlohmann::json j = ArmaFitToJson(*fit);
  for (const char* key : {"p", "q", "ar", "ma", "sigma2", "aic"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j.at("ar").size(), 1u);
}

}  // namespace
}  // namespace accelpos::noise
