#pragma once
// Recording CSV, `accelpos-recording v1` (formats.md, "Recording (CSV)").
//
// Reading: `# key: value` comments (key `[a-z_]+`) before the header are metadata (`units`,
// `sensor_set`, others kept in RecordingHeader::metadata); other comments, comments after the
// header and blank lines are skipped; CRLF is accepted. The first non-comment line is the
// header; columns are found by name in any order; unknown columns are ignored. Every error
// names the line, the column and the reason ("line 12, column 'gyro': not a number ('x')").
// One parser serves files (streamed through a 1 MiB buffer: constant memory) and bytes in
// memory (tests, fuzzing, uploads).
//
// Writing: `# accelpos-recording v1`, `# units`, `# sensor_set` (when set), the other
// metadata, then the header in canonical order t,a1x,a1y,...,a8x,a8y,gyro,encoder,temp_c
// (present channels only). Numbers use the shortest round-trip form (std::to_chars), so a
// written file reads back bit-identical. Files are written to a temporary name and renamed
// at Close(): a failed write leaves nothing half-written.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/recording.h"
#include "core/common/status.h"

namespace accelpos {

// A step of `t` larger than this many median steps is a gap (formats.md).
inline constexpr double kGapStepFactor = 3.0;

// Lines (comment, header or row) longer than this are refused: it bounds the reader's memory.
inline constexpr std::size_t kMaxCsvLineBytes = std::size_t{1} << 20;

class RecordingCsvReader {
 public:
  // Reads the metadata comments and the header of a file. Errors are prefixed with the path.
  static Result<RecordingCsvReader> Open(const std::string& path);
  // The same over bytes in memory; `text` must outlive the reader.
  static Result<RecordingCsvReader> FromText(std::string_view text);

  RecordingCsvReader(RecordingCsvReader&&) noexcept;
  RecordingCsvReader& operator=(RecordingCsvReader&&) noexcept;
  ~RecordingCsvReader();

  const RecordingHeader& header() const;
  // Reads the next row into *out (absent channels NaN). Returns false at the end of the data.
  // After an error the reader must not be used further.
  Result<bool> Next(Sample* out);
  // 1-based number of the last line read (comments and blank lines count).
  std::int64_t line_number() const;

 private:
  struct Impl;
  explicit RecordingCsvReader(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Whole recordings. Nothing is returned unless the entire input is valid.
Result<Recording> ReadRecordingCsv(const std::string& path);
Result<Recording> ParseRecordingCsv(std::string_view text);

// Refuses a job whose recording lacks channels it needs, naming them:
// "recording has no column 'a2x' (needed for positioning)". An accelerometer is named by its
// x column (a header with only one of a pair is refused by the reader already).
Status RequireChannels(const ChannelSet& have, const ChannelSet& need, std::string_view job);

// Column names of a channel set in canonical order ("t" first).
std::vector<std::string> CanonicalColumns(const ChannelSet& channels);

// True when a and b carry the same units, sensor_set, channels, the same other metadata (keys
// other than units/sensor_set, in order) and bit-identical values in every present channel.
// On a difference, *why (if given) says the first one found.
bool RecordingsEquivalent(const Recording& a, const Recording& b, std::string* why = nullptr);

// ---- Time base (formats.md: rate from the median step; steps > 3x median are gaps) ----

struct Gap {
  std::size_t index = 0;  // first sample after the gap: the gap is samples[index-1] -> [index]
  double t_before_s = 0.0;
  double t_after_s = 0.0;
  double dt_s = 0.0;
};

struct TimeBaseInfo {
  double median_dt_s = 0.0;
  double rate_hz = 0.0;
  std::vector<Gap> gaps;
};

// Needs at least two samples with strictly increasing t.
Result<TimeBaseInfo> AnalyzeTimeBase(const std::vector<Sample>& samples);

// Sample index range [begin, end).
struct SampleRange {
  std::size_t begin = 0, end = 0;
  std::size_t size() const { return end - begin; }
  bool operator==(const SampleRange&) const = default;
};
// The gap-free stretches of a recording of `samples` samples (formats.md: no integration or
// differentiation across a gap), in order; one stretch when there is no gap.
std::vector<SampleRange> GapFreeStretches(const TimeBaseInfo& time_base, std::size_t samples);
// The longest gap-free part of `range` (the first of equal ones); `range` itself without a gap.
SampleRange LongestGapFreePart(const TimeBaseInfo& time_base, SampleRange range);
// "sample 1234 (t 12.340 -> 15.000 s)" for messages.
std::string DescribeGap(const Gap& gap);
inline Result<TimeBaseInfo> AnalyzeTimeBase(const Recording& recording) {
  return AnalyzeTimeBase(recording.samples);
}

// Streaming variant for readers that never hold the whole recording: the median is taken over
// the first `warmup_steps` steps (memory bounded by that), then every step is checked on
// arrival. Equal to AnalyzeTimeBase when the recording has at most warmup_steps + 1 samples.
class StreamingTimeBase {
 public:
  explicit StreamingTimeBase(std::size_t warmup_steps = 1024);
  void Add(double t_s);
  // Settles the median from the steps seen so far when the warm-up was not completed.
  void Finish();
  bool ready() const { return median_ready_; }
  std::size_t sample_count() const { return count_; }
  const TimeBaseInfo& info() const { return info_; }

 private:
  void SettleMedian();
  void Check(std::size_t index, double t_before_s, double t_after_s);

  std::size_t warmup_steps_;
  std::vector<double> warmup_t_;  // the first warmup_steps + 1 times
  bool median_ready_ = false;
  std::size_t count_ = 0;
  double last_t_s_ = 0.0;
  TimeBaseInfo info_;
};

// ---- Writing ----

class RecordingCsvWriter {
 public:
  // Creates a temporary file next to `path` and writes the comment block and the header.
  static Result<RecordingCsvWriter> Open(const std::string& path, const RecordingHeader& header);

  RecordingCsvWriter(RecordingCsvWriter&& other) noexcept;
  RecordingCsvWriter& operator=(RecordingCsvWriter&& other) noexcept;
  ~RecordingCsvWriter();  // without a successful Close(): removes the temporary file

  // Refuses non-finite values in present channels and t that does not increase.
  Status Write(const Sample& sample);
  // Flushes and renames the temporary file to the final path.
  Status Close();

 private:
  RecordingCsvWriter() = default;
  Status Flush();
  void Abandon();

  std::FILE* file_ = nullptr;
  std::string path_;
  std::string temp_path_;
  ChannelSet channels_;
  std::string buffer_;
  std::size_t rows_ = 0;
  double last_t_s_ = 0.0;
};

Status WriteRecordingCsv(const std::string& path, const Recording& recording);
// The file's bytes. Expects a valid recording (as read or as accepted by the writer): values
// the reader refuses (NaN in a present channel, t not increasing) are written as they are.
std::string RecordingToCsv(const Recording& recording);

}  // namespace accelpos
