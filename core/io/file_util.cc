#include "core/io/file_util.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>
#include <random>

#include <fmt/format.h>

namespace accelpos {
namespace {
struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
}  // namespace

Result<std::string> ReadFileToString(const std::string& path, std::size_t max_bytes) {
  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.c_str(), "rb"));
  if (!file) return NotFound("cannot open '" + path + "': " + std::strerror(errno));
  std::string out;
  char block[1 << 16];
  for (;;) {
    const std::size_t n = std::fread(block, 1, sizeof(block), file.get());
    out.append(block, n);
    if (out.size() > max_bytes) {
      return InvalidArgument(fmt::format("'{}': larger than {} bytes", path, max_bytes));
    }
    if (n < sizeof(block)) break;
  }
  if (std::ferror(file.get())) return DataLoss("error reading '" + path + "'");
  return out;
}

std::string TemporaryPathFor(const std::string& path) {
  std::random_device rd;
  return fmt::format("{}.tmp-{:08x}{:08x}", path, rd(), rd());
}

Status WriteFileAtomically(const std::string& path, std::string_view bytes) {
  const std::string temp = TemporaryPathFor(path);
  std::FILE* f = std::fopen(temp.c_str(), "wbx");
  if (f == nullptr) return Internal("cannot create '" + temp + "': " + std::strerror(errno));
  const bool written =
      std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size() && std::fflush(f) == 0;
  const std::string why = std::strerror(errno);
  if (std::fclose(f) != 0 || !written) {
    std::remove(temp.c_str());
    return Internal("writing '" + temp + "': " + why);
  }
  if (std::rename(temp.c_str(), path.c_str()) != 0) {
    const std::string rename_why = std::strerror(errno);
    std::remove(temp.c_str());
    return Internal("renaming to '" + path + "': " + rename_why);
  }
  return Status::Ok();
}

}  // namespace accelpos
