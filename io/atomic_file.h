// Whole-file writes that never leave a half-written file behind: the bytes
// go to PATH.tmp, which is renamed over PATH only once fully written and
// closed; on any failure PATH.tmp is removed and the old PATH (if any) stays.
#pragma once

#include <cstddef>
#include <string>

namespace umbra {

// Throws std::runtime_error naming `path` and the cause (e.g. disk full).
void WriteFileAtomically(const std::string& path, const void* data, std::size_t size);

}  // namespace umbra
