#pragma once
// The one error type of accelpos (style.md, "Errors and outcomes"): bad input or
// configuration comes back as a Status / Result<T> whose message names the field, line or
// sample. The codes mirror gRPC's so the server maps them one to one; core never throws
// across its API and never calls exit().

#include <cassert>
#include <optional>
#include <string>
#include <utility>

namespace accelpos {

enum class StatusCode {
  kOk = 0,
  kCancelled = 1,
  kUnknown = 2,
  kInvalidArgument = 3,
  kDeadlineExceeded = 4,
  kNotFound = 5,
  kAlreadyExists = 6,
  kPermissionDenied = 7,
  kResourceExhausted = 8,
  kFailedPrecondition = 9,
  kAborted = 10,
  kOutOfRange = 11,
  kUnimplemented = 12,
  kInternal = 13,
  kUnavailable = 14,
  kDataLoss = 15,
  kUnauthenticated = 16,
};

const char* StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return {}; }
  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  // "INVALID_ARGUMENT: line 12, column 'gyro': not a number".
  std::string ToString() const;
  // Prefixes context ("reading rec.csv: ") while keeping the code.
  Status WithContext(const std::string& context) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status InvalidArgument(std::string m) {
  return {StatusCode::kInvalidArgument, std::move(m)};
}
inline Status FailedPrecondition(std::string m) {
  return {StatusCode::kFailedPrecondition, std::move(m)};
}
inline Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status OutOfRange(std::string m) { return {StatusCode::kOutOfRange, std::move(m)}; }
inline Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }
inline Status Unavailable(std::string m) { return {StatusCode::kUnavailable, std::move(m)}; }
inline Status DataLoss(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }
inline Status ResourceExhausted(std::string m) {
  return {StatusCode::kResourceExhausted, std::move(m)};
}
inline Status AlreadyExists(std::string m) { return {StatusCode::kAlreadyExists, std::move(m)}; }

// A value or the Status that explains why there is none (absl::StatusOr-like; core cannot
// depend on abseil). Access to value() on an error is a programming error (asserts).
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)) {}         // NOLINT(google-explicit-constructor)
  Result(Status status) : status_(std::move(status)) {  // NOLINT(google-explicit-constructor)
    assert(!status_.ok() && "Result constructed from an OK status");
  }

  bool ok() const { return value_.has_value(); }
  // OK when a value is held. (std::optional + Status rather than std::variant: GCC 12 emits
  // false -Wmaybe-uninitialized warnings for variants holding std::string.)
  const Status& status() const { return status_; }
  T& value() & {
    assert(ok());
    return *value_;
  }
  const T& value() const& {
    assert(ok());
    return *value_;
  }
  T&& value() && {
    assert(ok());
    return std::move(*value_);
  }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::optional<T> value_;
  Status status_;
};

}  // namespace accelpos

// Early-return helpers for functions returning Status or Result<T>.
#define ACCELPOS_RETURN_IF_ERROR(expr)                   \
  do {                                                   \
    ::accelpos::Status _accelpos_status = (expr);        \
    if (!_accelpos_status.ok()) return _accelpos_status; \
  } while (0)

#define ACCELPOS_CONCAT_INNER(a, b) a##b
#define ACCELPOS_CONCAT(a, b) ACCELPOS_CONCAT_INNER(a, b)
#define ACCELPOS_ASSIGN_OR_RETURN(lhs, expr) \
  ACCELPOS_ASSIGN_OR_RETURN_IMPL(ACCELPOS_CONCAT(_accelpos_result_, __LINE__), lhs, expr)
// NOLINTBEGIN(bugprone-macro-parentheses): tmp and lhs are declarations, not expressions.
#define ACCELPOS_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                   \
  if (!tmp.ok()) return tmp.status();                  \
  lhs = std::move(tmp).value()
// NOLINTEND(bugprone-macro-parentheses)
