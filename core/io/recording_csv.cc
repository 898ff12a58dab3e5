// Recording CSV reader (formats.md, "Recording (CSV)"). The writer is in
// recording_csv_writer.cc, the time base in recording_time_base.cc.
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <utility>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

// Bytes asked of fread at a time; the buffer also holds one partial line of up to
// kMaxCsvLineBytes carried over from the previous block.
constexpr std::size_t kReadBlockBytes = std::size_t{1} << 20;
constexpr std::string_view kUtf8Bom = "\xEF\xBB\xBF";

// Column codes: what a header field feeds in a Sample.
constexpr int kIgnore = -1;
constexpr int kT = 0;
constexpr int kGyro = 1;
constexpr int kEncoder = 2;
constexpr int kTemp = 3;
constexpr int kAccelBase = 4;  // + 2 * index + axis

inline bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r'; }

std::string_view Trim(std::string_view s) {
  while (!s.empty() && IsSpace(s.front())) s.remove_prefix(1);
  while (!s.empty() && IsSpace(s.back())) s.remove_suffix(1);
  return s;
}

// Quotes a field for an error message, shortened so that a binary file cannot flood a log.
std::string Quote(std::string_view field) {
  constexpr std::size_t kMaxShown = 32;
  std::string shown(field.substr(0, kMaxShown));
  for (char& c : shown) {
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  }
  return "'" + shown + (field.size() > kMaxShown ? "...'" : "'");
}

int ColumnCode(std::string_view name) {
  if (name == "t") return kT;
  if (name == "gyro") return kGyro;
  if (name == "encoder") return kEncoder;
  if (name == "temp_c") return kTemp;
  if (name.size() == 3 && name[0] == 'a' && name[1] >= '1' && name[1] < '1' + kMaxAccelerometers &&
      (name[2] == 'x' || name[2] == 'y')) {
    return kAccelBase + 2 * (name[1] - '1') + (name[2] == 'y' ? 1 : 0);
  }
  return kIgnore;
}

inline double* Slot(Sample* s, int code) {
  switch (code) {
    case kT:
      return &s->t_s;
    case kGyro:
      return &s->gyro;
    case kEncoder:
      return &s->encoder_rad;
    case kTemp:
      return &s->temp_c;
    default:
      return &s->accel[(code - kAccelBase) / 2][(code - kAccelBase) % 2];
  }
}

// `# key: value` with key [a-z_]+ (formats.md).
bool ParseMetadata(std::string_view comment, std::string_view* key, std::string_view* value) {
  comment.remove_prefix(1);  // '#'
  while (!comment.empty() && IsSpace(comment.front())) comment.remove_prefix(1);
  std::size_t n = 0;
  while (n < comment.size() && ((comment[n] >= 'a' && comment[n] <= 'z') || comment[n] == '_')) {
    ++n;
  }
  if (n == 0 || n == comment.size() || comment[n] != ':') return false;
  *key = comment.substr(0, n);
  *value = Trim(comment.substr(n + 1));
  return true;
}

enum class FieldError { kNone, kNotANumber, kNotFinite, kOutOfRange };

// Parses one numeric field starting at p; *field_end is the ',' or `end` that closes it.
inline FieldError ParseNumber(const char* p, const char* end, double* value,
                              const char** field_end) {
  const char* q = p;
  while (q < end && IsSpace(*q)) ++q;
  if (q < end && *q == '+' && q + 1 < end && q[1] != '-') ++q;
  const auto [ptr, ec] = std::from_chars(q, end, *value);
  const char* r = ptr;
  while (r < end && IsSpace(*r)) ++r;
  if (ec == std::errc() && (r == end || *r == ',')) {
    *field_end = r;
    return std::isfinite(*value) ? FieldError::kNone : FieldError::kNotFinite;
  }
  const void* comma = std::memchr(p, ',', static_cast<std::size_t>(end - p));
  *field_end = comma ? static_cast<const char*>(comma) : end;
  if (ec == std::errc::result_out_of_range && (r == end || *r == ',')) {
    return FieldError::kOutOfRange;
  }
  return FieldError::kNotANumber;
}

// Splits a file or an in-memory text into lines without copying (except to carry a partial
// line across file blocks). Lines exclude '\n' and a trailing '\r'.
class LineSource {
 public:
  explicit LineSource(std::string_view text) : data_(text.data()), size_(text.size()) {}
  explicit LineSource(std::FILE* file)
      : file_(file), buffer_(kMaxCsvLineBytes + kReadBlockBytes), eof_(false) {
    data_ = buffer_.data();
  }

  std::int64_t line_number() const { return line_number_; }

  Result<bool> NextLine(std::string_view* line) {
    for (;;) {
      const char* start = data_ + pos_;
      const std::size_t avail = size_ - pos_;
      const void* nl = avail > 0 ? std::memchr(start, '\n', avail) : nullptr;
      if (nl != nullptr) {
        const std::size_t len = static_cast<std::size_t>(static_cast<const char*>(nl) - start);
        pos_ += len + 1;
        return Emit(std::string_view(start, len), line);
      }
      if (!eof_) {
        ACCELPOS_RETURN_IF_ERROR(Refill());
        continue;
      }
      if (avail == 0) return false;
      pos_ = size_;
      return Emit(std::string_view(start, avail), line);
    }
  }

 private:
  Result<bool> Emit(std::string_view text, std::string_view* line) {
    ++line_number_;
    if (text.size() > kMaxCsvLineBytes) return TooLong();
    if (!text.empty() && text.back() == '\r') text.remove_suffix(1);
    *line = text;
    return true;
  }

  Status TooLong() const {
    return InvalidArgument(
        fmt::format("line {}: longer than {} bytes", line_number_, kMaxCsvLineBytes));
  }

  Status Refill() {
    const std::size_t left = size_ - pos_;
    if (left > kMaxCsvLineBytes) {
      ++line_number_;
      return TooLong();
    }
    std::memmove(buffer_.data(), buffer_.data() + pos_, left);
    pos_ = 0;
    size_ = left;
    const std::size_t n = std::fread(buffer_.data() + size_, 1, buffer_.size() - size_, file_);
    size_ += n;
    if (n == 0) {
      if (std::ferror(file_)) return DataLoss(std::string("read error: ") + std::strerror(errno));
      eof_ = true;
    }
    return Status::Ok();
  }

  std::FILE* file_ = nullptr;
  std::vector<char> buffer_;
  const char* data_ = nullptr;
  std::size_t size_ = 0;
  std::size_t pos_ = 0;
  bool eof_ = true;
  std::int64_t line_number_ = 0;
};

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

}  // namespace

struct RecordingCsvReader::Impl {
  explicit Impl(std::string_view text) : lines(text) {}
  Impl(std::FILE* f, std::string path) : file(f), lines(f), context(std::move(path)) {}

  Status AddContext(Status s) const { return context.empty() ? s : s.WithContext(context); }
  Status ReadHeader();
  Status ParseHeaderLine(std::string_view line);
  Result<bool> Next(Sample* out);

  std::unique_ptr<std::FILE, FileCloser> file;
  LineSource lines;
  std::string context;
  RecordingHeader header;
  std::vector<int> codes;          // per header field
  std::vector<std::string> names;  // per header field
  Sample blank;
  bool have_prev_t = false;
  double prev_t_s = 0.0;
};

Status RecordingCsvReader::Impl::ReadHeader() {
  bool seen_units = false, seen_sensor_set = false;
  for (bool first = true;; first = false) {
    std::string_view line;
    ACCELPOS_ASSIGN_OR_RETURN(const bool more, lines.NextLine(&line));
    if (!more) {
      return InvalidArgument(lines.line_number() == 0
                                 ? "empty file: no header line"
                                 : fmt::format("line {}: no header line (only comments or blank "
                                               "lines)",
                                               lines.line_number()));
    }
    if (first && line.substr(0, kUtf8Bom.size()) == kUtf8Bom) line.remove_prefix(kUtf8Bom.size());
    line = Trim(line);
    if (line.empty()) continue;
    if (line.front() != '#') return ParseHeaderLine(line);
    std::string_view key, value;
    if (!ParseMetadata(line, &key, &value)) continue;
    const std::int64_t n = lines.line_number();
    if (key == "units") {
      if (seen_units) return InvalidArgument(fmt::format("line {}: duplicate 'units'", n));
      seen_units = true;
      Result<RawUnits> units = ParseRawUnits(std::string(value));
      if (!units.ok()) return units.status().WithContext(fmt::format("line {}", n));
      header.units = *units;
    } else if (key == "sensor_set") {
      if (seen_sensor_set) {
        return InvalidArgument(fmt::format("line {}: duplicate 'sensor_set'", n));
      }
      seen_sensor_set = true;
      header.sensor_set = std::string(value);
    }
    header.metadata.emplace_back(std::string(key), std::string(value));
  }
}

Status RecordingCsvReader::Impl::ParseHeaderLine(std::string_view line) {
  const std::int64_t n = lines.line_number();
  for (;;) {
    const std::size_t comma = line.find(',');
    names.emplace_back(Trim(line.substr(0, comma)));
    if (comma == std::string_view::npos) break;
    line.remove_prefix(comma + 1);
  }
  std::array<bool, kAccelBase + 2 * kMaxAccelerometers> seen{};
  for (const std::string& name : names) {
    const int code = ColumnCode(name);
    codes.push_back(code);
    if (code == kIgnore) continue;
    if (seen[code])
      return InvalidArgument(fmt::format("line {}, column '{}': duplicate column", n, name));
    seen[code] = true;
  }
  if (!seen[kT])
    return InvalidArgument(fmt::format("line {}, column 't': missing required column", n));
  ChannelSet& ch = header.channels;
  ch.gyro = seen[kGyro];
  ch.encoder = seen[kEncoder];
  ch.temp_c = seen[kTemp];
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    const bool x = seen[kAccelBase + 2 * k], y = seen[kAccelBase + 2 * k + 1];
    if (x != y) {
      const std::string have = AccelName(k) + (x ? "x" : "y");
      const std::string missing = AccelName(k) + (x ? "y" : "x");
      return InvalidArgument(
          fmt::format("line {}, column '{}': missing required column (accelerometer {} has '{}')",
                      n, missing, AccelName(k), have));
    }
    ch.accel[k] = x;
  }
  return Status::Ok();
}

Result<bool> RecordingCsvReader::Impl::Next(Sample* out) {
  std::string_view line;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool more, lines.NextLine(&line));
    if (!more) return false;
    if (!line.empty() && !IsSpace(line.front()) && line.front() != '#') break;
    const std::string_view trimmed = Trim(line);
    if (!trimmed.empty() && trimmed.front() != '#') {
      line = trimmed;
      break;
    }
  }
  *out = blank;
  const char* p = line.data();
  const char* const end = p + line.size();
  const std::size_t field_count = codes.size();
  for (std::size_t col = 0;; ++col) {
    if (col == field_count) {
      return InvalidArgument(
          fmt::format("line {}: long row (more fields than the {} of the header)",
                      lines.line_number(), field_count));
    }
    const int code = codes[col];
    const char* field_end;
    if (code == kIgnore) {
      const void* comma = std::memchr(p, ',', static_cast<std::size_t>(end - p));
      field_end = comma ? static_cast<const char*>(comma) : end;
    } else {
      const FieldError err = ParseNumber(p, end, Slot(out, code), &field_end);
      if (err != FieldError::kNone) {
        const char* reason = err == FieldError::kNotANumber  ? "not a number"
                             : err == FieldError::kNotFinite ? "NaN/Inf is not allowed"
                                                             : "number out of range";
        return InvalidArgument(fmt::format("line {}, column '{}': {} ({})", lines.line_number(),
                                           names[col], reason,
                                           Quote(Trim(std::string_view(p, field_end - p)))));
      }
    }
    if (field_end == end) {
      if (col + 1 < field_count) {
        return InvalidArgument(
            fmt::format("line {}, column '{}': short row ({} fields, header has {})",
                        lines.line_number(), names[col + 1], col + 1, field_count));
      }
      break;
    }
    p = field_end + 1;
  }
  if (have_prev_t && !(out->t_s > prev_t_s)) {
    return InvalidArgument(fmt::format("line {}, column 't': not strictly increasing ({} after {})",
                                       lines.line_number(), out->t_s, prev_t_s));
  }
  have_prev_t = true;
  prev_t_s = out->t_s;
  return true;
}

RecordingCsvReader::RecordingCsvReader(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RecordingCsvReader::RecordingCsvReader(RecordingCsvReader&&) noexcept = default;
RecordingCsvReader& RecordingCsvReader::operator=(RecordingCsvReader&&) noexcept = default;
RecordingCsvReader::~RecordingCsvReader() = default;

Result<RecordingCsvReader> RecordingCsvReader::Open(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) return NotFound("cannot open '" + path + "': " + std::strerror(errno));
  auto impl = std::make_unique<Impl>(f, path);
  Status s = impl->ReadHeader();
  if (!s.ok()) return impl->AddContext(s);
  return RecordingCsvReader(std::move(impl));
}

Result<RecordingCsvReader> RecordingCsvReader::FromText(std::string_view text) {
  auto impl = std::make_unique<Impl>(text);
  ACCELPOS_RETURN_IF_ERROR(impl->ReadHeader());
  return RecordingCsvReader(std::move(impl));
}

const RecordingHeader& RecordingCsvReader::header() const { return impl_->header; }
std::int64_t RecordingCsvReader::line_number() const { return impl_->lines.line_number(); }

Result<bool> RecordingCsvReader::Next(Sample* out) {
  Result<bool> r = impl_->Next(out);
  if (!r.ok()) return impl_->AddContext(r.status());
  return r;
}

namespace {
Result<Recording> ReadAll(Result<RecordingCsvReader> opened) {
  if (!opened.ok()) return opened.status();
  RecordingCsvReader& reader = *opened;
  Recording recording;
  recording.header = reader.header();
  Sample s;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool more, reader.Next(&s));
    if (!more) break;
    recording.samples.push_back(s);
  }
  return recording;
}
}  // namespace

Result<Recording> ReadRecordingCsv(const std::string& path) {
  return ReadAll(RecordingCsvReader::Open(path));
}

Result<Recording> ParseRecordingCsv(std::string_view text) {
  return ReadAll(RecordingCsvReader::FromText(text));
}

std::vector<std::string> CanonicalColumns(const ChannelSet& ch) {
  std::vector<std::string> cols = {"t"};
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (!ch.accel[k]) continue;
    cols.push_back(AccelName(k) + "x");
    cols.push_back(AccelName(k) + "y");
  }
  if (ch.gyro) cols.emplace_back("gyro");
  if (ch.encoder) cols.emplace_back("encoder");
  if (ch.temp_c) cols.emplace_back("temp_c");
  return cols;
}

Status RequireChannels(const ChannelSet& have, const ChannelSet& need, std::string_view job) {
  std::vector<std::string> missing;
  for (int k = 0; k < kMaxAccelerometers; ++k) {
    if (need.accel[k] && !have.accel[k]) missing.push_back(AccelName(k) + "x");
  }
  if (need.gyro && !have.gyro) missing.emplace_back("gyro");
  if (need.encoder && !have.encoder) missing.emplace_back("encoder");
  if (need.temp_c && !have.temp_c) missing.emplace_back("temp_c");
  if (missing.empty()) return Status::Ok();
  return InvalidArgument(fmt::format("recording has no column{} '{}' (needed for {})",
                                     missing.size() > 1 ? "s" : "", fmt::join(missing, "', '"),
                                     job));
}

}  // namespace accelpos
