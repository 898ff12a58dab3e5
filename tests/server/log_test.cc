// server/log.h: the two formats of a structured event, level filtering, and gRPC's own log
// lines routed into the same logger.
#include "server/log.h"

#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <sstream>
#include <string>

#include <grpc/support/log.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

namespace accelpos::server {
namespace {

// 2026-12-14T04:36:51.123Z.
std::chrono::system_clock::time_point At() {
  return std::chrono::system_clock::time_point(std::chrono::milliseconds(1797223011123));
}

TEST(LogFormat, JsonIsOneObjectWithTimeLevelMessageThenTheFieldsInOrder) {
  const std::string line =
      FormatLogEvent(LogFormat::kJson, spdlog::level::info, "accelpos-server", "session opened",
                     {{"session", "s-1"}, {"sensor_set", "arm \"left\""}, {"seq", 42}}, At());
  EXPECT_EQ(line,
            R"({"ts":"2026-12-14T04:36:51.123Z","level":"info","logger":"accelpos-server",)"
            R"("msg":"session opened","session":"s-1","sensor_set":"arm \"left\"","seq":42})");
}

TEST(LogFormat, JsonFieldsCannotReplaceTheFixedKeys) {
  const auto event =
      nlohmann::json::parse(FormatLogEvent(LogFormat::kJson, spdlog::level::err, "x", "m",
                                           {{"msg", "forged"}, {"level", "info"}}, At()));
  EXPECT_EQ(event.at("msg"), "m");
  EXPECT_EQ(event.at("level"), "error");
}

TEST(LogFormat, JsonReplacesInvalidUtf8InsteadOfThrowing) {
  const std::string line = FormatLogEvent(LogFormat::kJson, spdlog::level::info, "x", "m",
                                          {{"what", std::string("bad \xff byte")}}, At());
  EXPECT_TRUE(nlohmann::json::accept(line)) << line;
}

TEST(LogFormat, TextIsTheMessageThenKeyValuePairsQuotingWhereNeeded) {
  EXPECT_EQ(FormatLogEvent(LogFormat::kText, spdlog::level::info, "x", "session opened",
                           {{"session", "s-1"},
                            {"sensor_set", "arm left"},
                            {"file", ""},
                            {"seq", 42},
                            {"resumed", true}},
                           At()),
            R"(session opened session=s-1 sensor_set="arm left" file="" seq=42 resumed=true)");
  EXPECT_EQ(FormatLogEvent(LogFormat::kText, spdlog::level::info, "x", "ready", nullptr, At()),
            "ready");
}

TEST(LogFormat, ParsesFormatsAndLevelsAndNamesABadValue) {
  EXPECT_EQ(*ParseLogFormat("json"), LogFormat::kJson);
  EXPECT_EQ(*ParseLogFormat("text"), LogFormat::kText);
  EXPECT_EQ(ParseLogFormat("xml").status().message(), "'xml' is not text or json");
  EXPECT_EQ(*ParseLogLevel("warn"), spdlog::level::warn);
  EXPECT_EQ(*ParseLogLevel("off"), spdlog::level::off);
  EXPECT_FALSE(ParseLogLevel("loud").ok());
}

class ConfiguredLogging : public ::testing::Test {
 protected:
  void TearDown() override {
    // Back to text on stderr for the other tests of this program.
    ConfigureLogging(LogFormat::kText, spdlog::level::info);
  }
  std::ostringstream out_;
};

TEST_F(ConfiguredLogging, JsonLinesBelowTheLevelAreDropped) {
  ConfigureLogging(LogFormat::kJson, spdlog::level::warn,
                   std::make_shared<spdlog::sinks::ostream_sink_mt>(out_));
  LogInfo("not shown", {{"session", "s-1"}});
  LogError("checkpoint failed", {{"session", "s-1"}, {"seq", 7}});
  std::istringstream lines(out_.str());
  std::string line;
  ASSERT_TRUE(std::getline(lines, line));
  const auto event = nlohmann::json::parse(line);
  EXPECT_EQ(event.at("msg"), "checkpoint failed");
  EXPECT_EQ(event.at("level"), "error");
  EXPECT_EQ(event.at("seq"), 7);
  EXPECT_FALSE(std::getline(lines, line)) << "one line expected, then: " << line;
}

TEST_F(ConfiguredLogging, GrpcLogLinesBecomeEventsOfTheSameLogger) {
  ConfigureLogging(LogFormat::kJson, spdlog::level::info,
                   std::make_shared<spdlog::sinks::ostream_sink_mt>(out_));
  // What grpc_init does: reads GRPC_VERBOSITY (default ERROR); before it gpr_log prints nothing.
  gpr_log_verbosity_init();
  gpr_log(GPR_ERROR, "handshake failed: %s", "bad certificate");
  const auto event = nlohmann::json::parse(out_.str());
  EXPECT_EQ(event.at("msg"), "handshake failed: bad certificate");
  EXPECT_EQ(event.at("level"), "error");
  EXPECT_EQ(event.at("source"), "grpc");
  EXPECT_TRUE(event.at("line").is_number());
}

}  // namespace
}  // namespace accelpos::server
