#include "io/bounded_read.h"

#include <filesystem>
#include <fstream>

#include <spdlog/fmt/fmt.h>

namespace umbra {
namespace {

std::string Size(std::int64_t bytes) {
  if (bytes >= (std::int64_t{1} << 20)) return fmt::format("{:.1f} MiB", bytes / 1048576.0);
  return fmt::format("{} bytes", bytes);
}

}  // namespace

void CheckRegularFileSize(const std::string& path, std::int64_t max_bytes, const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (ec || !fs::exists(status)) return;
  if (!fs::is_regular_file(status))
    throw FileLimitError(path, fmt::format("not a regular file (a {} must be one)", what));
  const auto size = static_cast<std::int64_t>(fs::file_size(path, ec));
  if (!ec && size > max_bytes)
    throw FileLimitError(path, fmt::format("{}, more than the {} allowed for a {}", Size(size), Size(max_bytes), what));
}

std::string ReadBoundedFile(const std::string& path, std::int64_t max_bytes, const std::string& what) {
  CheckRegularFileSize(path, max_bytes, what);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + path + "'");
  // In chunks, not sized by the limit: most files are a few KiB.
  std::string text;
  char chunk[1 << 16];
  while (in && static_cast<std::int64_t>(text.size()) <= max_bytes) {
    in.read(chunk, sizeof(chunk));
    text.append(chunk, static_cast<std::size_t>(in.gcount()));
  }
  if (in.bad()) throw std::runtime_error("read error in '" + path + "'");
  if (static_cast<std::int64_t>(text.size()) > max_bytes)
    throw FileLimitError(path,
                         fmt::format("grew beyond the {} allowed for a {} while being read", Size(max_bytes), what));
  return text;
}

}  // namespace umbra
