// FNV-1a 64-bit hashing of bytes and files (the scene hash, the model file
// checksum of format 1) and a faster hash for large payloads. Any single
// changed byte changes either hash (each step is a bijection of the state),
// which is what corruption detection needs.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace umbra {

// The standard FNV-1a 64 offset basis (the model file checksum of format 1).
inline constexpr std::uint64_t kFnvOffset = 14695981039346656037ull;
// A mistyped basis (one digit short) that earlier builds used for every hash.
// Scene hashes keep it, so that models built before stay up to date; model
// files whose checksum was made with it still load (with a warning).
inline constexpr std::uint64_t kLegacyFnvOffset = 1469598103934665603ull;

std::uint64_t Fnv1a64(const void* data, std::size_t size, std::uint64_t state = kFnvOffset);
// Four interleaved 64-bit multiply-xor lanes over 8-byte words, then the
// tail bytes: several bytes per cycle where FNV-1a does one per multiply
// (the model file checksum from format 2, caches). Any single changed byte
// changes it (every step is a bijection of its lane).
std::uint64_t FastHash64(const void* data, std::size_t size);
// FastHash64 of bytes fed in pieces of any size (a file read field by field):
// Digest() equals FastHash64 of their concatenation.
class FastHasher {
 public:
  void Feed(const void* data, std::size_t size);
  std::uint64_t Digest() const;

 private:
  std::uint64_t lane_[4] = {0x243F6A8885A308D3ull, 0x13198A2E03707344ull, 0xA4093822299F31D0ull, 0x082EFA98EC4E6C89ull};
  unsigned char pending_[32] = {};
  std::size_t pending_size_ = 0, total_ = 0;
};
// Hash of a whole file's bytes, continuing from `state`. Throws
// std::runtime_error naming the file if it cannot be read.
std::uint64_t HashFile(const std::string& path, std::uint64_t state = kFnvOffset);
// 16 lowercase hex digits.
std::string HexDigest(std::uint64_t hash);

}  // namespace umbra
