#include <gtest/gtest.h>

#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

// Exact: the times below are sums of the same binary steps; the rate is 1/median.
constexpr double kRateRelTol = 1e-12;

std::vector<Sample> SamplesAt(const std::vector<double>& t) {
  std::vector<Sample> out(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) out[i].t_s = t[i];
  return out;
}

// 1 kHz with jitter, a dropped sample (2 dt, accepted), a 2.9 dt step (accepted) and two
// real gaps.
std::vector<double> JitteryTimes(int n, std::vector<std::size_t>* gap_indices) {
  std::vector<double> t = {0.0};
  for (int i = 1; i < n; ++i) {
    double dt = 0.001 + ((i % 3) - 1) * 1e-6;
    if (i == 50) dt = 0.002;
    if (i == 60) dt = 0.0029;  // just under 3x: jitter, accepted
    if (i == 100 || i == n - 5) {
      dt = 0.25;
      gap_indices->push_back(static_cast<std::size_t>(i));
    }
    t.push_back(t.back() + dt);
  }
  return t;
}

TEST(TimeBase, MedianRateAndGapsWithPositions) {
  std::vector<std::size_t> gaps;
  const std::vector<double> t = JitteryTimes(2000, &gaps);
  Result<TimeBaseInfo> info = AnalyzeTimeBase(SamplesAt(t));
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_NEAR(info->median_dt_s, 0.001, 1.5e-6);  // within the +-1 us jitter
  EXPECT_NEAR(info->rate_hz * info->median_dt_s, 1.0, kRateRelTol);
  ASSERT_EQ(info->gaps.size(), gaps.size());
  for (std::size_t g = 0; g < gaps.size(); ++g) {
    EXPECT_EQ(info->gaps[g].index, gaps[g]);
    EXPECT_EQ(info->gaps[g].t_before_s, t[gaps[g] - 1]);
    EXPECT_EQ(info->gaps[g].t_after_s, t[gaps[g]]);
  }
}

TEST(TimeBase, GapFreeStretchesAndTheLongestPartOfARange) {
  std::vector<std::size_t> gaps;
  const std::vector<double> t = JitteryTimes(2000, &gaps);  // gaps before samples 100, 1995
  auto info = AnalyzeTimeBase(SamplesAt(t));
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(GapFreeStretches(*info, t.size()),
            (std::vector<SampleRange>{{0, 100}, {100, 1995}, {1995, 2000}}));
  EXPECT_EQ(LongestGapFreePart(*info, {0, 2000}), (SampleRange{100, 1995}));
  EXPECT_EQ(LongestGapFreePart(*info, {20, 160}), (SampleRange{20, 100}));   // 80 > 60
  EXPECT_EQ(LongestGapFreePart(*info, {60, 200}), (SampleRange{100, 200}));  // 100 > 40
  EXPECT_EQ(LongestGapFreePart(*info, {10, 90}), (SampleRange{10, 90}));
  // A range starting at a gap's first sample does not contain that gap.
  EXPECT_EQ(LongestGapFreePart(*info, {100, 1000}), (SampleRange{100, 1000}));
  EXPECT_NE(DescribeGap(info->gaps[0]).find("sample 100"), std::string::npos);
  const TimeBaseInfo none;
  EXPECT_EQ(GapFreeStretches(none, 7), (std::vector<SampleRange>{{0, 7}}));
  EXPECT_TRUE(GapFreeStretches(none, 0).empty());
}

TEST(TimeBase, EvenCountMedianIsTheMiddlePairMean) {
  Result<TimeBaseInfo> info = AnalyzeTimeBase(SamplesAt({0, 1, 3, 6, 10}));  // steps 1,2,3,4
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->median_dt_s, 2.5);
  EXPECT_TRUE(info->gaps.empty());  // 4 <= 3 * 2.5
}

TEST(TimeBase, TooFewSamplesOrUnorderedAreRefused) {
  EXPECT_FALSE(AnalyzeTimeBase(SamplesAt({0})).ok());
  EXPECT_EQ(AnalyzeTimeBase(SamplesAt({0, 1, 1})).status().message(),
            "sample 2: t not strictly increasing");
}

TEST(StreamingTimeBase, MatchesBatchAfterWarmUpIncludingGapsInsideIt) {
  std::vector<std::size_t> gaps;
  const std::vector<double> t = JitteryTimes(5000, &gaps);
  StreamingTimeBase streaming(/*warmup_steps=*/500);  // the gap at 100 falls in the warm-up
  for (double ti : t) streaming.Add(ti);
  streaming.Finish();
  ASSERT_TRUE(streaming.ready());
  EXPECT_EQ(streaming.sample_count(), t.size());
  Result<TimeBaseInfo> batch = AnalyzeTimeBase(SamplesAt(t));
  ASSERT_TRUE(batch.ok());
  ASSERT_EQ(streaming.info().gaps.size(), batch->gaps.size());
  for (std::size_t g = 0; g < gaps.size(); ++g) {
    EXPECT_EQ(streaming.info().gaps[g].index, batch->gaps[g].index);
  }
  EXPECT_NEAR(streaming.info().median_dt_s, batch->median_dt_s, 1.5e-6);  // jitter bound
}

TEST(StreamingTimeBase, ShortStreamEqualsBatchAfterFinish) {
  const std::vector<double> t = {0, 0.001, 0.002, 0.01, 0.011};
  StreamingTimeBase streaming(1024);
  for (double ti : t) streaming.Add(ti);
  EXPECT_FALSE(streaming.ready());
  streaming.Finish();
  ASSERT_TRUE(streaming.ready());
  Result<TimeBaseInfo> batch = AnalyzeTimeBase(SamplesAt(t));
  ASSERT_TRUE(batch.ok());
  EXPECT_EQ(streaming.info().median_dt_s, batch->median_dt_s);
  ASSERT_EQ(streaming.info().gaps.size(), 1u);
  EXPECT_EQ(streaming.info().gaps[0].index, 3u);
}

}  // namespace
}  // namespace accelpos
