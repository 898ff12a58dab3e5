#include "core/io/recording_csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/core/io/io_testing.h"

namespace accelpos {
namespace {

using ::testing::HasSubstr;

// The formats.md example (first row verbatim).
constexpr const char* kExample =
    "# accelpos-recording v1\n"
    "# units: volts\n"
    "# sensor_set: pendulum-1\n"
    "t,a1x,a1y,a2x,a2y,gyro,encoder\n"
    "0.000,1.35804,1.20233,1.35779,1.21011,2.40733,0.0000\n"
    "0.001,1.35805,1.20234,1.35778,1.21012,2.40734,0.0001\n";

std::string ErrorOf(std::string_view text) {
  Result<Recording> r = ParseRecordingCsv(text);
  EXPECT_FALSE(r.ok()) << "parsed but should not: " << text;
  return r.ok() ? "" : r.status().message();
}

TEST(RecordingCsv, ExampleParsesWithMetadataAndChannels) {
  Result<Recording> r = ParseRecordingCsv(kExample);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->header.units, RawUnits::kVolts);
  EXPECT_EQ(r->header.sensor_set, "pendulum-1");
  ASSERT_EQ(r->header.metadata.size(), 2u);
  EXPECT_EQ(r->header.metadata[0], (std::pair<std::string, std::string>("units", "volts")));
  const ChannelSet& ch = r->header.channels;
  EXPECT_TRUE(ch.gyro && ch.encoder && ch.accel[0] && ch.accel[1]);
  EXPECT_FALSE(ch.temp_c || ch.accel[2]);
  ASSERT_EQ(r->samples.size(), 2u);
  const Sample& s = r->samples[0];
  EXPECT_EQ(s.t_s, 0.0);
  EXPECT_EQ(s.accel[0].x(), 1.35804);
  EXPECT_EQ(s.accel[0].y(), 1.20233);
  EXPECT_EQ(s.accel[1].x(), 1.35779);
  EXPECT_EQ(s.accel[1].y(), 1.21011);
  EXPECT_EQ(s.gyro, 2.40733);
  EXPECT_EQ(s.encoder_rad, 0.0);
  EXPECT_TRUE(std::isnan(s.temp_c));
  EXPECT_TRUE(std::isnan(s.accel[2].x()));
}

TEST(RecordingCsv, ColumnsInAnyOrderUnknownIgnored) {
  Result<Recording> r = ParseRecordingCsv(
      "gyro,extra,a1y,t,a1x,comment\n"
      "2.5,hello,1.25,0.5,1.5,x y z\n");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->samples.size(), 1u);
  EXPECT_EQ(r->samples[0].t_s, 0.5);
  EXPECT_EQ(r->samples[0].gyro, 2.5);
  EXPECT_EQ(r->samples[0].accel[0], Vec2(1.5, 1.25));
  EXPECT_EQ(r->header.units, RawUnits::kVolts);  // the default
}

TEST(RecordingCsv, CrlfBlankLinesAndLaterCommentsAreAccepted) {
  Result<Recording> r = ParseRecordingCsv(
      "\xEF\xBB\xBF# units: counts\r\n\r\nt,a1x,a1y\r\n0,1,2\r\n\r\n   \r\n# a note\r\n1,3,4");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->header.units, RawUnits::kCounts);
  ASSERT_EQ(r->samples.size(), 2u);
  EXPECT_EQ(r->samples[1].accel[0], Vec2(3, 4));
}

TEST(RecordingCsv, MetadataKeysKeptOtherCommentsIgnored) {
  Result<Recording> r = ParseRecordingCsv(
      "# accelpos-recording v1\n#units:si\n# Operator: not metadata (upper case)\n"
      "# rig_id:  bench 3  \n# free text without a colon\nt\n0\n");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->header.units, RawUnits::kSi);
  EXPECT_TRUE(r->header.sensor_set.empty());
  ASSERT_EQ(r->header.metadata.size(), 2u);
  EXPECT_EQ(r->header.metadata[1], (std::pair<std::string, std::string>("rig_id", "bench 3")));
}

TEST(RecordingCsv, AccelerometerSpansA1OnlyAndA1ToA3) {
  Result<Recording> one = ParseRecordingCsv("t,a1x,a1y,gyro\n0,1,2,3\n");
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(one->header.channels.AccelCount(), 1);
  Result<Recording> three =
      ParseRecordingCsv("t,a3x,a3y,a1x,a1y,a2x,a2y,temp_c\n0,5,6,1,2,3,4,21.5\n");
  ASSERT_TRUE(three.ok()) << three.status().ToString();
  EXPECT_EQ(three->header.channels.AccelSpan(), 3);
  EXPECT_EQ(three->samples[0].accel[2], Vec2(5, 6));
  EXPECT_EQ(three->samples[0].accel[1], Vec2(3, 4));
  EXPECT_EQ(three->samples[0].temp_c, 21.5);
}

TEST(RecordingCsv, NumbersWithBlanksAndPlusSignsParse) {
  Result<Recording> r = ParseRecordingCsv("t , a1x ,a1y\n 0 , +1.5e-3 ,-2E2 \n");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->samples[0].accel[0], Vec2(1.5e-3, -200));
}

TEST(RecordingCsvErrors, MissingTColumn) {
  EXPECT_EQ(ErrorOf("# units: volts\na1x,a1y\n1,2\n"),
            "line 2, column 't': missing required column");
}

TEST(RecordingCsvErrors, AccelerometerWithoutItsPairNamesTheMissingColumn) {
  EXPECT_EQ(ErrorOf("t,a2x,gyro\n0,1,2\n"),
            "line 1, column 'a2y': missing required column (accelerometer a2 has 'a2x')");
  EXPECT_EQ(ErrorOf("t,a1y\n0,1\n"),
            "line 1, column 'a1x': missing required column (accelerometer a1 has 'a1y')");
}

TEST(RecordingCsvErrors, NotANumber) {
  EXPECT_EQ(ErrorOf("t,a1x,a1y\n0,1,2\n0.001,1.0x,2\n"),
            "line 3, column 'a1x': not a number ('1.0x')");
  EXPECT_EQ(ErrorOf("t,gyro\n0,\n"), "line 2, column 'gyro': not a number ('')");
  EXPECT_EQ(ErrorOf("t,gyro\n0,0x10\n"), "line 2, column 'gyro': not a number ('0x10')");
  EXPECT_EQ(ErrorOf("t,gyro\n0,1e400\n"), "line 2, column 'gyro': number out of range ('1e400')");
}

TEST(RecordingCsvErrors, NanAndInfAreRefused) {
  EXPECT_EQ(ErrorOf("t,gyro\n0,nan\n"), "line 2, column 'gyro': NaN/Inf is not allowed ('nan')");
  EXPECT_EQ(ErrorOf("t,a1x,a1y\n0,1,-inf\n"),
            "line 2, column 'a1y': NaN/Inf is not allowed ('-inf')");
  EXPECT_EQ(ErrorOf("t\nInfinity\n"), "line 2, column 't': NaN/Inf is not allowed ('Infinity')");
}

TEST(RecordingCsvErrors, TimeNotStrictlyIncreasing) {
  EXPECT_EQ(ErrorOf("t,gyro\n0,1\n0.001,1\n\n0.001,1\n"),
            "line 5, column 't': not strictly increasing (0.001 after 0.001)");
  EXPECT_EQ(ErrorOf("t\n1\n0.5\n"), "line 3, column 't': not strictly increasing (0.5 after 1)");
}

TEST(RecordingCsvErrors, ShortAndLongRows) {
  EXPECT_EQ(ErrorOf("t,a1x,a1y,gyro\n0,1,2,3\n0.001,1,2\n"),
            "line 3, column 'gyro': short row (3 fields, header has 4)");
  EXPECT_EQ(ErrorOf("t,gyro\n0,1,2\n"), "line 2: long row (more fields than the 2 of the header)");
}

TEST(RecordingCsvErrors, EmptyFileAndNoHeader) {
  EXPECT_EQ(ErrorOf(""), "empty file: no header line");
  EXPECT_EQ(ErrorOf("# units: volts\n\n# only comments\n"),
            "line 3: no header line (only comments or blank lines)");
}

TEST(RecordingCsvErrors, DuplicateColumnAndMetadata) {
  EXPECT_EQ(ErrorOf("t,gyro,a1x,a1y,gyro\n"), "line 1, column 'gyro': duplicate column");
  EXPECT_EQ(ErrorOf("# units: volts\n# units: si\nt\n"), "line 2: duplicate 'units'");
}

TEST(RecordingCsvErrors, BadUnitsNamesTheLine) {
  EXPECT_EQ(ErrorOf("# accelpos-recording v1\n# units: SI\nt\n0\n"),
            "line 2: units must be one of volts, counts, si (got 'SI')");
}

TEST(RecordingCsvErrors, OverlongLineIsRefusedInMemoryAndFromAFile) {
  const std::string text = "t,gyro\n0," + std::string(kMaxCsvLineBytes, '1') + "\n";
  EXPECT_EQ(ErrorOf(text), "line 2: longer than 1048576 bytes");
  testing::ScratchDir dir;
  testing::WriteTextFile(dir.Path("long.csv"), text);
  Result<Recording> r = ReadRecordingCsv(dir.Path("long.csv"));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().message(), dir.Path("long.csv") + ": line 2: longer than 1048576 bytes");
}

TEST(RecordingCsvReader, CountsFileWithA1OnlyStreamsFromText) {
  Result<RecordingCsvReader> reader =
      RecordingCsvReader::FromText("# units: counts\nt,a1x,a1y\n0,512,-3\n0.002,511,-2\n");
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(reader->header().units, RawUnits::kCounts);
  EXPECT_EQ(reader->header().channels.AccelCount(), 1);
  EXPECT_FALSE(reader->header().channels.gyro);
  Sample s;
  ASSERT_TRUE(*reader->Next(&s));
  ASSERT_TRUE(*reader->Next(&s));
  EXPECT_EQ(s.accel[0], Vec2(511, -2));
  EXPECT_TRUE(std::isnan(s.gyro));
  EXPECT_FALSE(*reader->Next(&s));
  EXPECT_EQ(reader->line_number(), 4);
}

TEST(RecordingCsvReader, StreamsAFileAndPrefixesErrorsWithThePath) {
  testing::ScratchDir dir;
  const std::string path = dir.Path("rec.csv");
  testing::WriteTextFile(path, std::string(kExample) + "0.002,1,2,3,4,5,6\n0.002,1,2,3,4,5,6\n");
  Result<RecordingCsvReader> reader = RecordingCsvReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  EXPECT_EQ(reader->header().sensor_set, "pendulum-1");
  Sample s;
  for (int i = 0; i < 3; ++i) {
    Result<bool> more = reader->Next(&s);
    ASSERT_TRUE(more.ok() && *more) << i;
  }
  EXPECT_EQ(s.t_s, 0.002);
  Result<bool> bad = reader->Next(&s);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().message(),
            path + ": line 8, column 't': not strictly increasing (0.002 after 0.002)");
  // Whole-file read refuses the same file: nothing half-imported.
  Result<Recording> whole = ReadRecordingCsv(path);
  EXPECT_FALSE(whole.ok());
  EXPECT_THAT(whole.status().message(), HasSubstr("line 8"));
}

TEST(RecordingCsvReader, LinesSpanningReadBlocksAreReassembled) {
  // More than one 1 MiB read block so that rows straddle block boundaries.
  const Recording rec = testing::MakeRealisticRecording(40000);
  testing::ScratchDir dir;
  ASSERT_TRUE(WriteRecordingCsv(dir.Path("big.csv"), rec).ok());
  Result<Recording> back = ReadRecordingCsv(dir.Path("big.csv"));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  std::string why;
  EXPECT_TRUE(RecordingsEquivalent(rec, *back, &why)) << why;
}

TEST(RecordingCsvReader, MissingFileIsNotFound) {
  Result<RecordingCsvReader> r = RecordingCsvReader::Open("/nonexistent/dir/rec.csv");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr("/nonexistent/dir/rec.csv"));
}

TEST(RequireChannels, NamesTheMissingColumnsAndTheJob) {
  ChannelSet have;
  have.gyro = true;
  have.accel[0] = true;
  ChannelSet need = have;
  EXPECT_TRUE(RequireChannels(have, need, "positioning").ok());
  need.accel[1] = true;
  EXPECT_EQ(RequireChannels(have, need, "positioning").message(),
            "recording has no column 'a2x' (needed for positioning)");
  need.encoder = true;
  EXPECT_EQ(RequireChannels(have, need, "gyro-sensitivity").message(),
            "recording has no columns 'a2x', 'encoder' (needed for gyro-sensitivity)");
}

}  // namespace
}  // namespace accelpos
