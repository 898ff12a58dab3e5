// Recording CSV writer (formats.md, "Recording (CSV)"): shortest round-trip numbers, temporary
// file renamed at Close().
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <utility>

#include <fmt/format.h>

#include "core/io/file_util.h"
#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

// Rows are formatted into memory and handed to fwrite in blocks of about this size.
constexpr std::size_t kFlushBytes = std::size_t{1} << 20;

bool IsMetadataKey(std::string_view key) {
  if (key.empty()) return false;
  for (char c : key) {
    if (!((c >= 'a' && c <= 'z') || c == '_')) return false;
  }
  return true;
}

// A metadata value must survive the reader's trimming and line splitting unchanged.
bool IsMetadataValue(std::string_view value) {
  auto space = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  if (value.find('\n') != std::string_view::npos) return false;
  return value.empty() || (!space(value.front()) && !space(value.back()));
}

Status ValidateHeader(const RecordingHeader& header) {
  if (!IsMetadataValue(header.sensor_set)) {
    return InvalidArgument("sensor_set: must be one line without leading or trailing blanks");
  }
  for (const auto& [key, value] : header.metadata) {
    if (!IsMetadataKey(key)) return InvalidArgument("metadata key '" + key + "': must be [a-z_]+");
    if (!IsMetadataValue(value)) {
      return InvalidArgument("metadata '" + key +
                             "': value must be one line without leading or trailing blanks");
    }
  }
  return Status::Ok();
}

void AppendHeader(const RecordingHeader& header, std::string* out) {
  out->append("# accelpos-recording v1\n# units: ");
  out->append(RawUnitsName(header.units));
  out->push_back('\n');
  if (!header.sensor_set.empty()) out->append("# sensor_set: " + header.sensor_set + "\n");
  for (const auto& [key, value] : header.metadata) {
    if (key == "units" || key == "sensor_set") continue;
    out->append("# " + key + ": " + value + "\n");
  }
  const std::vector<std::string> cols = CanonicalColumns(header.channels);
  for (std::size_t i = 0; i < cols.size(); ++i) {
    if (i > 0) out->push_back(',');
    out->append(cols[i]);
  }
  out->push_back('\n');
}

inline void AppendNumber(double v, std::string* out) {
  char buf[32];  // the shortest form of a double has at most 24 characters
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, ptr);
}

// Present channels in canonical order, calling f(value, column-name-for-errors).
template <typename F>
void ForEachPresent(const ChannelSet& ch, const Sample& s, F&& f) {
  static constexpr const char* kAxisNames[kMaxAccelerometers][2] = {
      {"a1x", "a1y"}, {"a2x", "a2y"}, {"a3x", "a3y"}, {"a4x", "a4y"},
      {"a5x", "a5y"}, {"a6x", "a6y"}, {"a7x", "a7y"}, {"a8x", "a8y"}};
  f(s.t_s, "t");
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    f(s.accel[k].x(), kAxisNames[k][0]);
    f(s.accel[k].y(), kAxisNames[k][1]);
  }
  if (ch.gyro) f(s.gyro, "gyro");
  if (ch.encoder) f(s.encoder_rad, "encoder");
  if (ch.temp_c) f(s.temp_c, "temp_c");
}

void AppendRow(const ChannelSet& ch, const Sample& s, std::string* out) {
  bool first = true;
  ForEachPresent(ch, s, [&](double v, const char*) {
    if (!first) out->push_back(',');
    first = false;
    AppendNumber(v, out);
  });
  out->push_back('\n');
}

}  // namespace

Result<RecordingCsvWriter> RecordingCsvWriter::Open(const std::string& path,
                                                    const RecordingHeader& header) {
  ACCELPOS_RETURN_IF_ERROR(ValidateHeader(header));
  RecordingCsvWriter w;
  w.path_ = path;
  w.temp_path_ = TemporaryPathFor(path);
  w.channels_ = header.channels;
  w.file_ = std::fopen(w.temp_path_.c_str(), "wbx");
  if (w.file_ == nullptr) {
    return Internal("cannot create '" + w.temp_path_ + "': " + std::strerror(errno));
  }
  w.buffer_.reserve(kFlushBytes + 4096);
  AppendHeader(header, &w.buffer_);
  return w;
}

RecordingCsvWriter::RecordingCsvWriter(RecordingCsvWriter&& other) noexcept
    : file_(std::exchange(other.file_, nullptr)),
      path_(std::move(other.path_)),
      temp_path_(std::move(other.temp_path_)),
      channels_(other.channels_),
      buffer_(std::move(other.buffer_)),
      rows_(other.rows_),
      last_t_s_(other.last_t_s_) {}

RecordingCsvWriter& RecordingCsvWriter::operator=(RecordingCsvWriter&& other) noexcept {
  if (this != &other) {
    Abandon();
    file_ = std::exchange(other.file_, nullptr);
    path_ = std::move(other.path_);
    temp_path_ = std::move(other.temp_path_);
    channels_ = other.channels_;
    buffer_ = std::move(other.buffer_);
    rows_ = other.rows_;
    last_t_s_ = other.last_t_s_;
  }
  return *this;
}

RecordingCsvWriter::~RecordingCsvWriter() { Abandon(); }

void RecordingCsvWriter::Abandon() {
  if (file_ == nullptr) return;
  std::fclose(file_);
  file_ = nullptr;
  std::remove(temp_path_.c_str());
}

Status RecordingCsvWriter::Write(const Sample& sample) {
  if (file_ == nullptr) return FailedPrecondition("writer is closed");
  const char* bad = nullptr;
  ForEachPresent(channels_, sample, [&](double v, const char* name) {
    if (bad == nullptr && !std::isfinite(v)) bad = name;
  });
  if (bad != nullptr) {
    return InvalidArgument(fmt::format("sample {}, column '{}': not finite", rows_, bad));
  }
  if (rows_ > 0 && !(sample.t_s > last_t_s_)) {
    return InvalidArgument(
        fmt::format("sample {}, column 't': not strictly increasing ({} after {})", rows_,
                    sample.t_s, last_t_s_));
  }
  AppendRow(channels_, sample, &buffer_);
  last_t_s_ = sample.t_s;
  ++rows_;
  if (buffer_.size() >= kFlushBytes) return Flush();
  return Status::Ok();
}

Status RecordingCsvWriter::Flush() {
  if (!buffer_.empty() && std::fwrite(buffer_.data(), 1, buffer_.size(), file_) != buffer_.size()) {
    const std::string why = std::strerror(errno);
    Abandon();
    return Internal("writing '" + temp_path_ + "': " + why);
  }
  buffer_.clear();
  return Status::Ok();
}

Status RecordingCsvWriter::Close() {
  if (file_ == nullptr) return FailedPrecondition("writer is closed");
  ACCELPOS_RETURN_IF_ERROR(Flush());
  std::FILE* f = std::exchange(file_, nullptr);
  if (std::fflush(f) != 0 || std::ferror(f) != 0) {
    const std::string why = std::strerror(errno);
    std::fclose(f);
    std::remove(temp_path_.c_str());
    return Internal("writing '" + temp_path_ + "': " + why);
  }
  if (std::fclose(f) != 0) {
    std::remove(temp_path_.c_str());
    return Internal("closing '" + temp_path_ + "': " + std::strerror(errno));
  }
  if (std::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    std::remove(temp_path_.c_str());
    return Internal("renaming to '" + path_ + "': " + why);
  }
  return Status::Ok();
}

Status WriteRecordingCsv(const std::string& path, const Recording& recording) {
  ACCELPOS_ASSIGN_OR_RETURN(RecordingCsvWriter writer,
                            RecordingCsvWriter::Open(path, recording.header));
  for (const Sample& s : recording.samples) ACCELPOS_RETURN_IF_ERROR(writer.Write(s));
  return writer.Close();
}

std::string RecordingToCsv(const Recording& recording) {
  std::string out;
  AppendHeader(recording.header, &out);
  for (const Sample& s : recording.samples) AppendRow(recording.header.channels, s, &out);
  return out;
}

bool RecordingsEquivalent(const Recording& a, const Recording& b, std::string* why) {
  auto differ = [why](std::string text) {
    if (why != nullptr) *why = std::move(text);
    return false;
  };
  const RecordingHeader &ha = a.header, &hb = b.header;
  if (ha.units != hb.units) return differ("units differ");
  if (ha.sensor_set != hb.sensor_set) return differ("sensor_set differs");
  if (!(ha.channels == hb.channels)) return differ("channels differ");
  auto others = [](const RecordingHeader& h) {
    std::vector<std::pair<std::string, std::string>> kept;
    for (const auto& kv : h.metadata) {
      if (kv.first != "units" && kv.first != "sensor_set") kept.push_back(kv);
    }
    return kept;
  };
  if (others(ha) != others(hb)) return differ("metadata differs");
  if (a.samples.size() != b.samples.size()) {
    return differ(fmt::format("{} vs {} samples", a.samples.size(), b.samples.size()));
  }
  for (std::size_t i = 0; i < a.samples.size(); ++i) {
    std::vector<std::pair<double, const char*>> va, vb;
    ForEachPresent(ha.channels, a.samples[i],
                   [&](double v, const char* n) { va.emplace_back(v, n); });
    ForEachPresent(ha.channels, b.samples[i],
                   [&](double v, const char*) { vb.emplace_back(v, nullptr); });
    for (std::size_t j = 0; j < va.size(); ++j) {
      if (std::bit_cast<std::uint64_t>(va[j].first) != std::bit_cast<std::uint64_t>(vb[j].first)) {
        return differ(fmt::format("sample {}, column '{}': {} vs {}", i, va[j].second, va[j].first,
                                  vb[j].first));
      }
    }
  }
  return true;
}

}  // namespace accelpos
