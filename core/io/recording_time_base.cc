// Time base of a recording (formats.md: the rate is the median step of t; a step larger than
// kGapStepFactor medians is a gap).
#include <algorithm>

#include <fmt/format.h>

#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

// Median of the steps of t[0..n); modifies nothing (copies the steps).
double MedianStep(const std::vector<double>& t) {
  std::vector<double> steps(t.size() - 1);
  for (std::size_t i = 1; i < t.size(); ++i) steps[i - 1] = t[i] - t[i - 1];
  const std::size_t mid = steps.size() / 2;
  std::nth_element(steps.begin(), steps.begin() + mid, steps.end());
  const double upper = steps[mid];
  if (steps.size() % 2 == 1) return upper;
  const double lower = *std::max_element(steps.begin(), steps.begin() + mid);
  return 0.5 * (lower + upper);
}

}  // namespace

Result<TimeBaseInfo> AnalyzeTimeBase(const std::vector<Sample>& samples) {
  if (samples.size() < 2) {
    return FailedPrecondition(
        fmt::format("time base needs at least 2 samples (recording has {})", samples.size()));
  }
  std::vector<double> t(samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    t[i] = samples[i].t_s;
    if (i > 0 && !(t[i] > t[i - 1])) {
      return InvalidArgument(fmt::format("sample {}: t not strictly increasing", i));
    }
  }
  TimeBaseInfo info;
  info.median_dt_s = MedianStep(t);
  info.rate_hz = 1.0 / info.median_dt_s;
  for (std::size_t i = 1; i < t.size(); ++i) {
    const double dt = t[i] - t[i - 1];
    if (dt > kGapStepFactor * info.median_dt_s) info.gaps.push_back({i, t[i - 1], t[i], dt});
  }
  return info;
}

std::vector<SampleRange> GapFreeStretches(const TimeBaseInfo& time_base, std::size_t samples) {
  std::vector<SampleRange> out;
  std::size_t begin = 0;
  for (const Gap& g : time_base.gaps) {
    if (g.index <= begin || g.index >= samples) continue;
    out.push_back({begin, g.index});
    begin = g.index;
  }
  if (begin < samples) out.push_back({begin, samples});
  return out;
}

SampleRange LongestGapFreePart(const TimeBaseInfo& time_base, SampleRange range) {
  SampleRange best{range.begin, range.begin};
  std::size_t begin = range.begin;
  auto consider = [&](std::size_t end) {
    if (end - begin > best.size()) best = {begin, end};
  };
  for (const Gap& g : time_base.gaps) {
    if (g.index <= begin || g.index >= range.end) continue;
    consider(g.index);
    begin = g.index;
  }
  consider(range.end);
  return best;
}

std::string DescribeGap(const Gap& gap) {
  return fmt::format("sample {} (t {:.6g} -> {:.6g} s)", gap.index, gap.t_before_s, gap.t_after_s);
}

StreamingTimeBase::StreamingTimeBase(std::size_t warmup_steps)
    : warmup_steps_(std::max<std::size_t>(warmup_steps, 1)) {
  warmup_t_.reserve(warmup_steps_ + 1);
}

void StreamingTimeBase::Add(double t_s) {
  if (median_ready_) {
    Check(count_, last_t_s_, t_s);
  } else {
    warmup_t_.push_back(t_s);
    if (warmup_t_.size() == warmup_steps_ + 1) SettleMedian();
  }
  last_t_s_ = t_s;
  ++count_;
}

void StreamingTimeBase::Finish() {
  if (!median_ready_ && warmup_t_.size() >= 2) SettleMedian();
}

void StreamingTimeBase::SettleMedian() {
  info_.median_dt_s = MedianStep(warmup_t_);
  info_.rate_hz = 1.0 / info_.median_dt_s;
  median_ready_ = true;
  for (std::size_t i = 1; i < warmup_t_.size(); ++i) Check(i, warmup_t_[i - 1], warmup_t_[i]);
  warmup_t_.clear();
  warmup_t_.shrink_to_fit();
}

void StreamingTimeBase::Check(std::size_t index, double t_before_s, double t_after_s) {
  const double dt = t_after_s - t_before_s;
  if (dt > kGapStepFactor * info_.median_dt_s) {
    info_.gaps.push_back({index, t_before_s, t_after_s, dt});
  }
}

}  // namespace accelpos
