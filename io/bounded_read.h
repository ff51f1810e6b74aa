// Whole-file reads with a stated maximum, checked before reading: a device
// (/dev/zero), a FIFO or a huge file given as a configuration never hangs or
// fills memory. Limits are in estimator/limits.h. Thread-safe (no state).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

namespace umbra {

// What is wrong with a file refused before reading ("'PATH': not a regular
// file", "...: 17 MiB, more than the 16 MiB allowed for a scene file").
// what() = "'PATH': DETAIL"; detail() without the path.
class FileLimitError : public std::runtime_error {
 public:
  FileLimitError(const std::string& path, const std::string& detail)
      : std::runtime_error("'" + path + "': " + detail), detail_(detail) {}
  const std::string& detail() const { return detail_; }

 private:
  std::string detail_;
};

// Throws FileLimitError unless `path` is a regular file (after symlinks) of
// at most `max_bytes`. `what` names the kind of file in messages. A missing
// file is not checked here (callers say "no such ...").
void CheckRegularFileSize(const std::string& path, std::int64_t max_bytes, const std::string& what);

// The file's bytes, after CheckRegularFileSize; reads at most max_bytes + 1
// so that a file growing meanwhile is refused too. Throws FileLimitError, or
// std::runtime_error naming the file if it cannot be opened or read.
std::string ReadBoundedFile(const std::string& path, std::int64_t max_bytes, const std::string& what);

}  // namespace umbra
