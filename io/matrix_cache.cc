#include "io/matrix_cache.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <vector>

#include <spdlog/fmt/fmt.h>

#include "io/atomic_file.h"
#include "io/hash.h"
#include "io/huge_pages.h"

namespace umbra {
namespace {

constexpr char kMagic[8] = {'U', 'M', 'B', 'R', 'A', 'M', 'X', 'C'};
constexpr std::uint32_t kVersion = 2;  // 1: float32 entries
constexpr std::size_t kHeaderBytes = 8 + 4 + 8 + 8 + 8;

}  // namespace

bool ReadMatrixCache(const std::string& path, std::uint64_t key, Eigen::Index rows, Eigen::Index cols,
                     Bf16Matrix* m, std::string* why) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *why = "no cache file '" + path + "'";
    return false;
  }
  char header[kHeaderBytes];
  in.read(header, sizeof header);
  std::uint32_t version = 0;
  std::uint64_t stored_key = 0;
  std::int64_t r = 0, c = 0;
  std::memcpy(&version, header + 8, 4);
  std::memcpy(&stored_key, header + 12, 8);
  std::memcpy(&r, header + 20, 8);
  std::memcpy(&c, header + 28, 8);
  if (!in || std::memcmp(header, kMagic, 8) != 0 || version != kVersion) {
    *why = "'" + path + "' is not a cache file of this version";
    return false;
  }
  if (stored_key != key || r != rows || c != cols) {
    *why = fmt::format("'{}' holds another model, lambdas or smoothing (key {:016x}, {} x {})", path, stored_key, r, c);
    return false;
  }
  Bf16Matrix read = Bf16Matrix::Uninitialised(rows, cols);
  const std::size_t bytes = read.bytes();
  AdviseHugePages(read.data(), bytes);
  // Read, hashed and checked for finiteness 1 MB at a time, while each piece
  // is in the cache (one pass over memory instead of three).
  FastHasher hasher;
  bool finite = true;
  char* out = reinterpret_cast<char*>(read.data());
  for (std::size_t done = 0; done < bytes && in;) {
    const std::size_t k = std::min<std::size_t>(1 << 20, bytes - done);  // a whole number of entries
    in.read(out + done, static_cast<std::streamsize>(k));
    if (!in) break;
    hasher.Feed(out + done, k);
    const std::uint16_t* entries = read.data() + done / sizeof(std::uint16_t);
    for (std::size_t i = 0; i < k / sizeof(std::uint16_t); ++i) finite &= (entries[i] & 0x7F80u) != 0x7F80u;
    done += k;
  }
  std::uint64_t stored = 0;
  in.read(reinterpret_cast<char*>(&stored), 8);
  if (!in || in.peek() != std::char_traits<char>::eof()) {
    *why = "'" + path + "' is truncated or padded";
    return false;
  }
  std::uint64_t sum = FastHash64(header, sizeof header);
  sum ^= hasher.Digest() * 0xC2B2AE3D27D4EB4Full;
  if (sum != stored || !finite) {
    *why = "'" + path + "' is corrupt (checksum mismatch" + std::string(finite ? ")" : ", or a non-finite entry)");
    return false;
  }
  *m = std::move(read);
  return true;
}

void WriteMatrixCache(const std::string& path, std::uint64_t key, const Bf16Matrix& m) {
  std::vector<char> file(kHeaderBytes);
  std::memcpy(file.data(), kMagic, 8);
  const std::int64_t r = m.rows(), c = m.cols();
  std::memcpy(file.data() + 8, &kVersion, 4);
  std::memcpy(file.data() + 12, &key, 8);
  std::memcpy(file.data() + 20, &r, 8);
  std::memcpy(file.data() + 28, &c, 8);
  const std::size_t bytes = m.bytes();
  std::uint64_t sum = FastHash64(file.data(), kHeaderBytes);
  sum ^= FastHash64(m.data(), bytes) * 0xC2B2AE3D27D4EB4Full;
  file.resize(kHeaderBytes + bytes + 8);
  std::memcpy(file.data() + kHeaderBytes, m.data(), bytes);
  std::memcpy(file.data() + kHeaderBytes + bytes, &sum, 8);
  WriteFileAtomically(path, file.data(), file.size());
}

}  // namespace umbra
