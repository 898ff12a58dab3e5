#include "core/signal/psd.h"

#include <cmath>
#include <random>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/core/signal/signal_reference_testing.h"

namespace accelpos::signal {
namespace {

using testing::MaxRelativeError;
using testing::SignalReference;
using testing::ToVector;

// Welch vs SciPy: same windows and scaling; the only difference is the FFT (ours radix-2 or
// Bluestein vs pocketfft), O(log n · eps) per bin, squared into the PSD. 1e-10 relative to the
// largest PSD value.
constexpr double kWelchRelTol = 1e-10;
// The periodic-error targets of the brief: frequency within 0.05 Hz, amplitude within 20 %.
constexpr double kPeakFrequencyTolHz = 0.05;
constexpr double kPeakAmplitudeRelTol = 0.20;
// Frequencies are k·fs/n in both: LinSpaced vs numpy's rfftfreq differ by an ulp at most.
constexpr double kFreqRelTol = 1e-15;
// Closed-form window sums: rounding of 1024 terms.
constexpr double kEnbwAbsTolHz = 1e-12;
// Mean of 511 bins × 127 averaged segments of white noise: relative scatter ~1/sqrt(511·127·
// 0.9) ≈ 0.4 %, so 2 % is five sigma.
constexpr double kWhiteDensityRelTol = 0.02;
// Median floor over 60 bins of a 21-segment Welch average: scatter ~1/sqrt(21) per bin,
// ~0.2/sqrt(60·...) for the median, plus the median-vs-mean bias of a χ² (~1 %); 20 %.
constexpr double kFloorRelTol = 0.2;

WelchOptions OptionsFromJson(const nlohmann::json& c) {
  WelchOptions o;
  o.sample_rate_hz = c["fs_hz"];
  o.nperseg = c["nperseg"];
  o.noverlap = c["noverlap"];
  o.window = c["window"] == "hann" ? WelchWindow::kHann : WelchWindow::kBoxcar;
  o.detrend = c["detrend"] == "constant" ? WelchDetrend::kConstant : WelchDetrend::kNone;
  o.scaling = c["scaling"] == "density" ? PsdScaling::kDensity : PsdScaling::kSpectrum;
  return o;
}

TEST(Welch, MatchesScipy) {
  const auto& ref = SignalReference()["welch"];
  const Eigen::VectorXd x = ToVector(ref["input"]);
  for (const auto& c : ref["cases"]) {
    const auto got = Welch(x, OptionsFromJson(c));
    ASSERT_TRUE(got.ok()) << got.status().ToString();
    const Eigen::VectorXd want = ToVector(c["psd"]);
    ASSERT_EQ(got->psd.size(), want.size()) << c["nperseg"];
    EXPECT_LT(MaxRelativeError(got->psd, want), kWelchRelTol) << "nperseg " << c["nperseg"];
    EXPECT_LT(MaxRelativeError(got->freq_hz, ToVector(c["freq_hz"])), kFreqRelTol);
    const int n = c["nperseg"];
    EXPECT_EQ(got->summary.bluestein, (n & (n - 1)) != 0);
  }
}

TEST(Welch, WhiteNoiseDensityIsTwoSigmaSquaredOverFs) {
  // One-sided density of white noise of variance s² sampled at fs is 2·s²/fs.
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal(0.0, 0.5);
  Eigen::VectorXd x(1 << 16);
  for (auto& v : x) v = normal(rng);
  WelchOptions o;
  o.sample_rate_hz = 1000.0;
  o.nperseg = 1024;
  const auto got = Welch(x, o);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->summary.num_segments, 127);
  EXPECT_NEAR(got->summary.enbw_hz, 1.5 * 1000.0 / 1024, kEnbwAbsTolHz);  // Hann: 1.5 bins
  const double mean_psd = got->psd.segment(1, got->psd.size() - 2).mean();
  // 511 bins × 127 segments averaged: the mean scatters by well under 1 %.
  EXPECT_NEAR(mean_psd, 2.0 * 0.25 / 1000.0, kWhiteDensityRelTol * 2.0 * 0.25 / 1000.0);
}

TEST(FindPeriodicComponents, FindsTheGyroPeriodicErrorInWhiteNoise) {
  // scenarios.md: gyro white noise 0.04 °/s/√Hz (one-sided) at 1 kHz and a 2.5 Hz error of
  // amplitude 0.05 °/s. Off-bin frequency on purpose (bin spacing 1000/16384 = 0.061 Hz).
  const double fs = 1000.0, asd = 0.04, f0 = 2.53, amp = 0.05;
  const int n = 180000;  // 3 minutes
  std::mt19937_64 rng(20261213);
  std::normal_distribution<double> normal(0.0, asd * std::sqrt(fs / 2.0));
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x(i) = amp * std::sin(2.0 * M_PI * f0 * i / fs + 0.4) + normal(rng);
  WelchOptions wo;
  wo.sample_rate_hz = fs;
  wo.nperseg = 16384;
  const auto psd = Welch(x, wo);
  ASSERT_TRUE(psd.ok());
  PeakFinderOptions po;
  po.min_frequency_hz = 0.5;
  po.max_frequency_hz = 100.0;
  const auto peaks = FindPeriodicComponents(*psd, po);
  ASSERT_TRUE(peaks.ok()) << peaks.status().ToString();
  ASSERT_EQ(peaks->components.size(), 1u) << peaks->message;
  const PeriodicComponent& c = peaks->components.front();
  EXPECT_NEAR(c.frequency_hz, f0, kPeakFrequencyTolHz);
  EXPECT_NEAR(c.amplitude, amp, kPeakAmplitudeRelTol * amp);
  // The floor is the white-noise density asd² (one-sided), within the Welch scatter.
  EXPECT_NEAR(c.floor_psd, asd * asd, kFloorRelTol * asd * asd);
  EXPECT_GT(c.prominence, po.min_prominence);
}

TEST(FindPeriodicComponents, PureNoiseGivesNoComponent) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd x(100000);
  for (auto& v : x) v = normal(rng);
  WelchOptions wo;
  wo.sample_rate_hz = 1000.0;
  wo.nperseg = 4096;
  const auto psd = Welch(x, wo);
  ASSERT_TRUE(psd.ok());
  const auto peaks = FindPeriodicComponents(*psd, PeakFinderOptions{});
  ASSERT_TRUE(peaks.ok());
  EXPECT_TRUE(peaks->components.empty()) << peaks->message;
  EXPECT_GT(peaks->candidates, 100);
}

TEST(WelchOptions, ValidateNamesTheField) {
  using ::testing::HasSubstr;
  WelchOptions o;
  o.nperseg = 1;
  EXPECT_THAT(o.Validate().message(), HasSubstr("nperseg"));
  o.nperseg = 256;
  o.noverlap = 256;
  EXPECT_THAT(o.Validate().message(), HasSubstr("noverlap"));
  o.noverlap = -1;
  o.sample_rate_hz = 0.0;
  EXPECT_THAT(o.Validate().message(), HasSubstr("sample_rate_hz"));
  o.sample_rate_hz = 1.0;
  const Eigen::VectorXd short_x = Eigen::VectorXd::Zero(100);
  EXPECT_THAT(Welch(short_x, o).status().message(), HasSubstr("nperseg"));
  PeakFinderOptions p;
  p.min_prominence = 1.0;
  EXPECT_THAT(p.Validate().message(), HasSubstr("min_prominence"));
  p = PeakFinderOptions{};
  p.floor_half_width_bins = 2;
  EXPECT_THAT(p.Validate().message(), HasSubstr("floor_half_width_bins"));
  p = PeakFinderOptions{};
  p.max_frequency_hz = 0.0;
  EXPECT_THAT(p.Validate().message(), HasSubstr("max_frequency_hz"));
}

}  // namespace
}  // namespace accelpos::signal
