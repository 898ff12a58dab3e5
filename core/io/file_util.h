#pragma once
// Whole-file helpers shared by the io formats: bounded reads and atomic writes (a temporary
// file next to the target, renamed when complete, so a failed write leaves nothing behind).

#include <cstddef>
#include <string>
#include <string_view>

#include "core/common/status.h"

namespace accelpos {

// Fails (naming the path) when the file is missing, unreadable or larger than max_bytes.
Result<std::string> ReadFileToString(const std::string& path, std::size_t max_bytes);

// "<path>.tmp-<random hex>": unique per call, in the target's directory (rename stays atomic).
std::string TemporaryPathFor(const std::string& path);

Status WriteFileAtomically(const std::string& path, std::string_view bytes);

}  // namespace accelpos
