#include "core/signal/butterworth.h"

#include <cmath>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/core/signal/signal_reference_testing.h"

namespace accelpos::signal {
namespace {

using testing::MaxRelativeError;
using testing::SignalReference;
using testing::ToVector;

// Section coefficients vs SciPy: the same sequence of operations (prototype, prewarp, zpk
// transforms, bilinear, zpk2sos 'nearest' pairing) in double precision; differences come from
// libm's tan/exp/sqrt vs numpy's, a few ulps amplified by the products forming b and a
// (measured <= 4e-13). a is compared absolutely (|a| <= 2), b relative to the largest b of
// the design (a narrow low-pass has b ~ 1e-9 while a ~ 1).
constexpr double kSosRelTol = 1e-10;
constexpr double kGainRelTol = 1e-10;
// Filtered outputs of well-conditioned designs: 300 samples through <= 5 sections, errors of
// the coefficients propagate linearly (measured <= 4e-13). 1e-9 relative to the largest output.
constexpr double kFilterRelTol = 1e-9;
// The 2–3 Hz band-stop at 1 kHz has poles within ~1e-2 of the unit circle, so a coefficient
// perturbation is amplified by up to ~1/(1−|p|)² ≈ 1e4 in the output; 1e-8 relative keeps
// that margin over the 1e-12 coefficient agreement.
constexpr double kNarrowBandFilterRelTol = 1e-8;
// |H| at the corner is 1/sqrt(2) by construction (prewarping puts it exactly there).
constexpr double kCornerGainTol = 1e-9;
// At the geometric centre of the (unwarped) band edges the gain is 1 (pass) or 0 (stop) only
// approximately: prewarping moves the digital centre by (Δf)²/fs-order amounts, ~1e-4 here.
constexpr double kBandCentreGainTol = 1e-3;
// A constant through the steady-state cascade: rounding of sosfilt_zi·x0 and the sections.
constexpr double kSteadyStateAbsTol = 1e-12;

FilterBand ParseBand(const std::string& s) {
  if (s == "lowpass") return FilterBand::kLowPass;
  if (s == "highpass") return FilterBand::kHighPass;
  if (s == "bandpass") return FilterBand::kBandPass;
  return FilterBand::kBandStop;
}

ButterworthOptions OptionsFromJson(const nlohmann::json& c) {
  ButterworthOptions o;
  o.band = ParseBand(c["btype"]);
  o.order = c["order"];
  o.sample_rate_hz = c["fs_hz"];
  if (c["wn_hz"].is_array()) {
    o.cutoff_hz = c["wn_hz"][0];
    o.cutoff_high_hz = c["wn_hz"][1];
  } else {
    o.cutoff_hz = c["wn_hz"];
  }
  return o;
}

Eigen::MatrixXd SosMatrix(const std::vector<SecondOrderSection>& s) {
  Eigen::MatrixXd m(s.size(), 6);
  for (size_t i = 0; i < s.size(); ++i)
    m.row(i) << s[i].b0, s[i].b1, s[i].b2, 1.0, s[i].a1, s[i].a2;
  return m;
}

Eigen::MatrixXd SosMatrix(const nlohmann::json& rows) {
  Eigen::MatrixXd m(rows.size(), 6);
  for (size_t i = 0; i < rows.size(); ++i) {
    for (int j = 0; j < 6; ++j) m(i, j) = rows[i][j].get<double>();
  }
  return m;
}

std::vector<SecondOrderSection> SectionsFromJson(const nlohmann::json& rows) {
  std::vector<SecondOrderSection> s(rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    s[i] = {rows[i][0], rows[i][1], rows[i][2], rows[i][4], rows[i][5]};
  }
  return s;
}

TEST(Butterworth, SectionsMatchScipyForAllBandsAndOrders) {
  const auto& designs = SignalReference()["butter"]["designs"];
  ASSERT_EQ(designs.size(), 24u);  // 4 bands × orders 1..6
  for (const auto& c : designs) {
    const auto got = DesignButterworth(OptionsFromJson(c));
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    const Eigen::MatrixXd want = SosMatrix(c["sos"]);
    const Eigen::MatrixXd have = SosMatrix(got->sections);
    ASSERT_EQ(have.rows(), want.rows()) << c["btype"] << " " << c["order"];
    // Same pairing and order as zpk2sos: compared section by section.
    const double a_err = (have.rightCols(3) - want.rightCols(3)).cwiseAbs().maxCoeff();
    const double b_scale = want.leftCols(3).cwiseAbs().maxCoeff();
    const double b_err = (have.leftCols(3) - want.leftCols(3)).cwiseAbs().maxCoeff() / b_scale;
    EXPECT_LT(a_err, kSosRelTol) << c["btype"] << " order " << c["order"];
    EXPECT_LT(b_err, kGainRelTol) << c["btype"] << " order " << c["order"];
    EXPECT_TRUE(got->summary.stable) << got->summary.message;
  }
}

TEST(Butterworth, GainIsMinus3dBAtTheCorners) {
  for (const FilterBand band : {FilterBand::kLowPass, FilterBand::kHighPass, FilterBand::kBandPass,
                                FilterBand::kBandStop}) {
    for (int order = 1; order <= 8; ++order) {
      ButterworthOptions o;
      o.band = band;
      o.order = order;
      o.cutoff_hz = 2.0;
      o.cutoff_high_hz = 3.0;
      o.sample_rate_hz = 1000.0;
      const auto d = DesignButterworth(o);
      ASSERT_TRUE(d.ok());
      const double corner = 1.0 / std::sqrt(2.0);
      EXPECT_NEAR(std::abs(SosResponse(d->sections, 2.0, 1000.0)), corner, kCornerGainTol)
          << FilterBandName(band) << " " << order;
      if (band == FilterBand::kBandPass || band == FilterBand::kBandStop) {
        EXPECT_NEAR(std::abs(SosResponse(d->sections, 3.0, 1000.0)), corner, kCornerGainTol);
        const double centre = std::sqrt(2.0 * 3.0);  // geometric centre (≈ after prewarp)
        const double want = band == FilterBand::kBandPass ? 1.0 : 0.0;
        EXPECT_NEAR(std::abs(SosResponse(d->sections, centre, 1000.0)), want, kBandCentreGainTol);
      }
    }
  }
}

TEST(Butterworth, SosfiltZiAndOutputsMatchScipy) {
  const auto& ref = SignalReference()["butter"];
  const Eigen::VectorXd x = ToVector(ref["input"]);
  for (const auto& c : ref["filters"]) {
    const auto sections = SectionsFromJson(c["sos"]);
    const bool narrow = c["btype"] == "bandstop" && c["wn_hz"][0] == 2.0;
    const double tol = narrow ? kNarrowBandFilterRelTol : kFilterRelTol;
    const auto zi = SosFiltZi(sections);
    for (size_t s = 0; s < zi.size(); ++s) {
      for (int j = 0; j < 2; ++j) {
        EXPECT_NEAR(zi[s][j], c["zi"][s][j].get<double>(), kFilterRelTol) << "zi " << s;
      }
    }
    const auto y = SosFilt(sections, x);
    ASSERT_TRUE(y.ok());
    EXPECT_LT(MaxRelativeError(*y, ToVector(c["sosfilt"])), tol) << c["btype"] << " " << c["order"];
    const auto yy = SosFiltFilt(sections, x);
    ASSERT_TRUE(yy.ok()) << yy.status().ToString();
    EXPECT_LT(MaxRelativeError(*yy, ToVector(c["sosfiltfilt"])), tol)
        << c["btype"] << " " << c["order"] << " (sosfiltfilt)";
    // Our own design of the same filter gives the same output.
    const auto d = DesignButterworth(OptionsFromJson(c));
    ASSERT_TRUE(d.ok());
    const auto y_own = SosFiltFilt(d->sections, x);
    ASSERT_TRUE(y_own.ok());
    EXPECT_LT(MaxRelativeError(*y_own, ToVector(c["sosfiltfilt"])), tol);
  }
}

TEST(SosFilter, SteadyStateStartHasNoTransient) {
  ButterworthOptions o;
  o.band = FilterBand::kLowPass;
  o.order = 4;
  o.cutoff_hz = 5.0;
  const auto d = DesignButterworth(o);
  ASSERT_TRUE(d.ok());
  auto f = SosFilter::Create(d->sections);
  ASSERT_TRUE(f.ok());
  f->ResetToSteadyState(2.5);
  for (int i = 0; i < 100; ++i) EXPECT_NEAR(f->Process(2.5), 2.5, kSteadyStateAbsTol);
}

TEST(SosFiltFilt, DefaultPadlenFollowsScipy) {
  ButterworthOptions o;
  o.order = 3;  // one first-order section (b2 = a2 = 0): ntaps = 2·2 + 1 − 1 = 4
  o.cutoff_hz = 50.0;
  auto d = DesignButterworth(o);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(DefaultSosFiltFiltPadlen(d->sections), 12);
  o.band = FilterBand::kBandStop;
  o.cutoff_hz = 2.0;
  o.cutoff_high_hz = 3.0;
  d = DesignButterworth(o);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(DefaultSosFiltFiltPadlen(d->sections), 21);  // 3 sections, no zero b2/a2
  const Eigen::VectorXd x = Eigen::VectorXd::Ones(21);
  const auto too_short = SosFiltFilt(d->sections, x);
  EXPECT_THAT(too_short.status().message(), ::testing::HasSubstr("padlen"));
}

TEST(ButterworthOptions, ValidateNamesTheField) {
  using ::testing::HasSubstr;
  ButterworthOptions o;
  o.order = 0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("order"));
  o.order = 4;
  o.cutoff_hz = 600.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("cutoff_hz"));
  o.cutoff_hz = 10.0;
  o.sample_rate_hz = -1.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("sample_rate_hz"));
  o.sample_rate_hz = 1000.0;
  o.band = FilterBand::kBandStop;
  o.cutoff_high_hz = 5.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("cutoff_high_hz"));
  o.cutoff_high_hz = 20.0;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_FALSE(SosFilter::Create({}).ok());
}

}  // namespace
}  // namespace accelpos::signal
