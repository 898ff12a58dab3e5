// The fuzzers' seed corpora are valid inputs and satisfy the fuzzers' round-trip property, so
// that the property is also checked in every ordinary test run.
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "core/io/calibration_json.h"
#include "core/io/recording_csv.h"

namespace accelpos {
namespace {

std::vector<std::pair<std::string, std::string>> CorpusFiles(const std::string& fuzzer) {
  std::vector<std::pair<std::string, std::string>> files;
  const std::filesystem::path dir =
      std::filesystem::path(ACCELPOS_SOURCE_DIR) / "tests/fuzz/corpus" / fuzzer;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    files.emplace_back(entry.path().filename().string(), ss.str());
  }
  return files;
}

TEST(FuzzCorpus, RecordingSeedsParseAndRoundTrip) {
  const auto files = CorpusFiles("recording_csv_fuzz");
  ASSERT_FALSE(files.empty());
  for (const auto& [name, text] : files) {
    Result<Recording> first = ParseRecordingCsv(text);
    ASSERT_TRUE(first.ok()) << name << ": " << first.status().ToString();
    Result<Recording> second = ParseRecordingCsv(RecordingToCsv(*first));
    ASSERT_TRUE(second.ok()) << name;
    std::string why;
    EXPECT_TRUE(RecordingsEquivalent(*first, *second, &why)) << name << ": " << why;
  }
}

TEST(FuzzCorpus, CalibrationSeedsParseAndRoundTrip) {
  const auto files = CorpusFiles("calibration_json_fuzz");
  ASSERT_FALSE(files.empty());
  for (const auto& [name, text] : files) {
    Result<Calibration> first = ParseCalibrationJson(text);
    ASSERT_TRUE(first.ok()) << name << ": " << first.status().ToString();
    Result<Calibration> second = ParseCalibrationJson(CalibrationToJson(*first));
    ASSERT_TRUE(second.ok()) << name;
    EXPECT_EQ(*first, *second) << name;
  }
}

}  // namespace
}  // namespace accelpos
