#include "core/common/status.h"

#include <gtest/gtest.h>

#include <memory>
#include <string>

namespace accelpos {
namespace {

Result<int> ParsePositive(int v) {
  if (v <= 0) return InvalidArgument("value must be positive, got " + std::to_string(v));
  return v;
}

Result<int> DoubleIt(int v) {
  ACCELPOS_ASSIGN_OR_RETURN(int parsed, ParsePositive(v));
  return 2 * parsed;
}

Status CheckBoth(int a, int b) {
  ACCELPOS_RETURN_IF_ERROR(ParsePositive(a).status());
  ACCELPOS_RETURN_IF_ERROR(ParsePositive(b).status());
  return Status::Ok();
}

TEST(Status, DefaultIsOk) {
  Status s;
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.ToString(), "OK");
}

TEST(Status, ToStringNamesCodeAndMessage) {
  Status s = InvalidArgument("line 3, column 'gyro': not a number");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.ToString(), "INVALID_ARGUMENT: line 3, column 'gyro': not a number");
  EXPECT_EQ(s.WithContext("reading rec.csv").message(),
            "reading rec.csv: line 3, column 'gyro': not a number");
  EXPECT_EQ(s.WithContext("x").code(), StatusCode::kInvalidArgument);
}

TEST(Result, PropagatesErrorsThroughMacros) {
  EXPECT_EQ(DoubleIt(4).value(), 8);
  Result<int> bad = DoubleIt(-1);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.status().message(), "value must be positive, got -1");
  EXPECT_TRUE(CheckBoth(1, 2).ok());
  EXPECT_EQ(CheckBoth(1, 0).message(), "value must be positive, got 0");
}

TEST(Result, HoldsMoveOnlyTypes) {
  Result<std::unique_ptr<int>> r(std::make_unique<int>(7));
  ASSERT_TRUE(r.ok());
  std::unique_ptr<int> p = std::move(r).value();
  EXPECT_EQ(*p, 7);
  EXPECT_TRUE(r.status().ok());
}

}  // namespace
}  // namespace accelpos
