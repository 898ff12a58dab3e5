#pragma once
// A small binary archive for the session checkpoints (positioning issue: "its full state can
// be serialised and restored ... in a versioned binary form"). Doubles are written as their
// IEEE-754 bit patterns (little-endian), so a restored state is bit-identical. The reader
// never reads past the end: a short or corrupt blob is a DataLoss status naming the field.
//
// Layout: "APCK" magic, u32 format version, then the fields in the order the Save() methods
// write them; every section starts with a u32 tag so that a mismatch is caught at once. The
// session pipeline stores it compressed (zstd; session_pipeline.cc, "APCS").

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/common/status.h"

namespace accelpos {

class ArchiveWriter {
 public:
  void U32(std::uint32_t v) { Raw(&v, sizeof v); }
  void I64(std::int64_t v) { Raw(&v, sizeof v); }
  void F64(double v) { Raw(&v, sizeof v); }
  void Bool(bool v) { U32(v ? 1u : 0u); }
  void Tag(std::uint32_t tag) { U32(tag); }
  template <typename Derived>
  void Matrix(const Eigen::MatrixBase<Derived>& m) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) {
      for (Eigen::Index i = 0; i < m.rows(); ++i) F64(m(i, j));
    }
  }
  void Doubles(const double* v, size_t n) {
    I64(static_cast<std::int64_t>(n));
    Raw(v, n * sizeof(double));
  }
  void Doubles(const std::vector<double>& v) { Doubles(v.data(), v.size()); }
  // Floats as their IEEE-754 bit patterns (for state kept in float: a restore is bit-identical).
  void Floats(const float* v, size_t n) {
    I64(static_cast<std::int64_t>(n));
    Raw(v, n * sizeof(float));
  }
  // A length-prefixed byte string (e.g. a CBOR document).
  void Bytes(const std::string& v) {
    I64(static_cast<std::int64_t>(v.size()));
    Raw(v.data(), v.size());
  }
  const std::string& bytes() const { return bytes_; }
  std::string Release() { return std::move(bytes_); }

 private:
  void Raw(const void* p, size_t n) {
    // The project targets little-endian hosts (x86-64, arm64); checkpoints are not meant to
    // travel between architectures.
    bytes_.append(static_cast<const char*>(p), n);
  }
  std::string bytes_;
};

class ArchiveReader {
 public:
  explicit ArchiveReader(const std::string& bytes) : bytes_(bytes) {}
  Status U32(std::uint32_t* v, const char* field) { return Raw(v, sizeof *v, field); }
  Status I64(std::int64_t* v, const char* field) { return Raw(v, sizeof *v, field); }
  Status F64(double* v, const char* field) { return Raw(v, sizeof *v, field); }
  Status Bool(bool* v, const char* field) {
    std::uint32_t u = 0;
    ACCELPOS_RETURN_IF_ERROR(U32(&u, field));
    if (u > 1) return DataLoss(std::string("checkpoint: bad boolean in ") + field);
    *v = u == 1;
    return Status::Ok();
  }
  Status Tag(std::uint32_t expected, const char* section) {
    std::uint32_t t = 0;
    ACCELPOS_RETURN_IF_ERROR(U32(&t, section));
    if (t != expected) {
      return DataLoss(std::string("checkpoint: section ") + section + " not found");
    }
    return Status::Ok();
  }
  template <typename Derived>
  Status Matrix(Eigen::MatrixBase<Derived>* m, const char* field) {
    for (Eigen::Index j = 0; j < m->cols(); ++j) {
      for (Eigen::Index i = 0; i < m->rows(); ++i) {
        ACCELPOS_RETURN_IF_ERROR(F64(&m->derived().coeffRef(i, j), field));
      }
    }
    return Status::Ok();
  }
  // Reads exactly `n` doubles (the count written must match: the sizes come from the config).
  Status Doubles(double* v, size_t n, const char* field) {
    std::int64_t count = 0;
    ACCELPOS_RETURN_IF_ERROR(I64(&count, field));
    if (count != static_cast<std::int64_t>(n)) {
      return DataLoss(std::string("checkpoint: ") + field + " has " + std::to_string(count) +
                      " values, the configuration needs " + std::to_string(n));
    }
    return Raw(v, n * sizeof(double), field);
  }
  // Reads exactly `n` floats, as Doubles(double*, n, field).
  Status Floats(float* v, size_t n, const char* field) {
    std::int64_t count = 0;
    ACCELPOS_RETURN_IF_ERROR(I64(&count, field));
    if (count != static_cast<std::int64_t>(n)) {
      return DataLoss(std::string("checkpoint: ") + field + " has " + std::to_string(count) +
                      " values, " + std::to_string(n) + " expected");
    }
    return Raw(v, n * sizeof(float), field);
  }
  Status Doubles(std::vector<double>* v, size_t max_n, const char* field) {
    std::int64_t count = 0;
    ACCELPOS_RETURN_IF_ERROR(I64(&count, field));
    if (count < 0 || static_cast<std::uint64_t>(count) > max_n) {
      return DataLoss(std::string("checkpoint: ") + field + " has a bad length");
    }
    v->resize(static_cast<size_t>(count));
    return Raw(v->data(), v->size() * sizeof(double), field);
  }
  Status Bytes(std::string* v, size_t max_n, const char* field) {
    std::int64_t count = 0;
    ACCELPOS_RETURN_IF_ERROR(I64(&count, field));
    if (count < 0 || static_cast<std::uint64_t>(count) > max_n) {
      return DataLoss(std::string("checkpoint: ") + field + " has a bad length");
    }
    v->resize(static_cast<size_t>(count));
    return Raw(v->data(), v->size(), field);
  }
  bool AtEnd() const { return pos_ == bytes_.size(); }

 private:
  Status Raw(void* p, size_t n, const char* field) {
    if (bytes_.size() - pos_ < n) {
      return DataLoss(std::string("checkpoint: truncated at ") + field);
    }
    if (n > 0) std::memcpy(p, bytes_.data() + pos_, n);
    pos_ += n;
    return Status::Ok();
  }
  const std::string& bytes_;
  size_t pos_ = 0;
};

}  // namespace accelpos
