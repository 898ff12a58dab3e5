#include <bit>
#include <cstring>
#include <filesystem>
#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/io/recording_csv.h"
#include "tests/core/io/io_testing.h"

namespace accelpos {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

TEST(RecordingCsvWriter, WritesCommentBlockAndCanonicalHeader) {
  Recording rec;
  rec.header.units = RawUnits::kCounts;
  rec.header.sensor_set = "rig-7";
  rec.header.metadata = {{"sensor_set", "rig-7"}, {"operator", "ana"}, {"units", "counts"}};
  rec.header.channels.temp_c = rec.header.channels.gyro = true;
  rec.header.channels.accel[2] = rec.header.channels.accel[0] = true;
  Sample s;
  s.t_s = 0.25;
  s.gyro = 512;
  s.temp_c = 21.5;
  s.accel[0] = Vec2(1, 2);
  s.accel[2] = Vec2(-3, 0.1);
  rec.samples.push_back(s);
  EXPECT_EQ(RecordingToCsv(rec),
            "# accelpos-recording v1\n# units: counts\n# sensor_set: rig-7\n# operator: ana\n"
            "t,a1x,a1y,a3x,a3y,gyro,temp_c\n0.25,1,2,-3,0.1,512,21.5\n");
}

TEST(RecordingCsvWriter, RandomBitPatternsRoundTripBitIdentical) {
  std::mt19937_64 rng(42);
  Recording rec;
  rec.header.units = RawUnits::kSi;
  rec.header.channels.gyro = rec.header.channels.encoder = rec.header.channels.temp_c = true;
  for (int k = 0; k < kMaxAccelerometers; ++k) rec.header.channels.accel[k] = true;
  auto random_finite = [&rng] {
    for (;;) {
      const double d = std::bit_cast<double>(rng());  // every exponent, subnormals, -0
      if (std::isfinite(d)) return d;
    }
  };
  double t = -1e6;
  for (int i = 0; i < 5000; ++i) {
    Sample s;
    t = std::nextafter(t, 1e300) + std::abs(random_finite()) * 1e-300;  // strictly increasing
    s.t_s = t;
    s.gyro = random_finite();
    s.encoder_rad = i == 0 ? -0.0 : random_finite();
    s.temp_c = random_finite();
    for (auto& a : s.accel) a = Vec2(random_finite(), random_finite());
    rec.samples.push_back(s);
  }
  Result<Recording> back = ParseRecordingCsv(RecordingToCsv(rec));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  std::string why;
  EXPECT_TRUE(RecordingsEquivalent(rec, *back, &why)) << why;
  EXPECT_TRUE(std::signbit(back->samples[0].encoder_rad));  // -0 stays -0
}

TEST(RecordingCsvWriter, RealisticRecordingRoundTripsThroughAFile) {
  const Recording rec = testing::MakeRealisticRecording(3000);
  testing::ScratchDir dir;
  const std::string path = dir.Path("rec.csv");
  ASSERT_TRUE(WriteRecordingCsv(path, rec).ok());
  Result<Recording> back = ReadRecordingCsv(path);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  std::string why;
  EXPECT_TRUE(RecordingsEquivalent(rec, *back, &why)) << why;
  // Writing what was read gives the same bytes.
  EXPECT_EQ(RecordingToCsv(*back), RecordingToCsv(rec));
}

TEST(RecordingCsvWriter, RefusesBadSamplesAndLeavesNoFile) {
  testing::ScratchDir dir;
  const std::string path = dir.Path("rec.csv");
  RecordingHeader header;
  header.channels.gyro = true;
  {
    Result<RecordingCsvWriter> w = RecordingCsvWriter::Open(path, header);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
    Sample s;
    s.t_s = 0;
    s.gyro = 1;
    ASSERT_TRUE(w->Write(s).ok());
    s.gyro = Sample::kAbsent;
    s.t_s = 1;
    EXPECT_EQ(w->Write(s).message(), "sample 1, column 'gyro': not finite");
    s.gyro = 2;
    s.t_s = 0;
    EXPECT_EQ(w->Write(s).message(), "sample 1, column 't': not strictly increasing (0 after 0)");
    // Not closed: the destructor removes the temporary file.
  }
  EXPECT_TRUE(std::filesystem::is_empty(dir.dir()));
  EXPECT_FALSE(std::filesystem::exists(path));
}

TEST(RecordingCsvWriter, NothingAppearsUnderTheFinalNameBeforeClose) {
  testing::ScratchDir dir;
  const std::string path = dir.Path("rec.csv");
  RecordingHeader header;
  Result<RecordingCsvWriter> w = RecordingCsvWriter::Open(path, header);
  ASSERT_TRUE(w.ok());
  Sample s;
  ASSERT_TRUE(w->Write(s).ok());
  EXPECT_FALSE(std::filesystem::exists(path));
  ASSERT_TRUE(w->Close().ok());
  EXPECT_TRUE(std::filesystem::exists(path));
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir.dir()),
                          std::filesystem::directory_iterator()),
            1);
  EXPECT_FALSE(w->Close().ok());  // closing twice is refused
}

TEST(RecordingCsvWriter, RefusesMetadataThatWouldNotReadBack) {
  testing::ScratchDir dir;
  RecordingHeader header;
  header.metadata = {{"Bad-Key", "x"}};
  EXPECT_THAT(RecordingCsvWriter::Open(dir.Path("a.csv"), header).status().message(),
              StartsWith("metadata key 'Bad-Key'"));
  header.metadata = {{"note", "two\nlines"}};
  EXPECT_THAT(RecordingCsvWriter::Open(dir.Path("a.csv"), header).status().message(),
              HasSubstr("one line"));
  header.metadata.clear();
  header.sensor_set = " padded";
  EXPECT_THAT(RecordingCsvWriter::Open(dir.Path("a.csv"), header).status().message(),
              StartsWith("sensor_set"));
  EXPECT_TRUE(std::filesystem::is_empty(dir.dir()));
}

TEST(RecordingCsvWriter, UnwritableDirectoryIsAnError) {
  RecordingHeader header;
  Result<RecordingCsvWriter> w = RecordingCsvWriter::Open("/nonexistent/dir/rec.csv", header);
  ASSERT_FALSE(w.ok());
  EXPECT_THAT(w.status().message(), HasSubstr("/nonexistent/dir/rec.csv"));
}

}  // namespace
}  // namespace accelpos
