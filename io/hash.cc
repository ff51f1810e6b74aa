#include "io/hash.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace umbra {

std::uint64_t Fnv1a64(const void* data, std::size_t size, std::uint64_t state) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < size; ++i) {
    state ^= bytes[i];
    state *= 1099511628211ull;
  }
  return state;
}

namespace {

inline std::uint64_t Mix(std::uint64_t h, std::uint64_t word) {
  h ^= word;
  h *= 0x9E3779B97F4A7C15ull;  // odd: a bijection of h
  return h ^ (h >> 29);
}

}  // namespace

void FastHasher::Feed(const void* data, std::size_t size) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  total_ += size;
  auto block = [&](const unsigned char* p) {
    for (int l = 0; l < 4; ++l) {
      std::uint64_t w;
      std::memcpy(&w, p + 8 * l, 8);
      lane_[l] = Mix(lane_[l], w);
    }
  };
  if (pending_size_ > 0) {
    const std::size_t take = std::min(size, sizeof pending_ - pending_size_);
    std::memcpy(pending_ + pending_size_, bytes, take);
    pending_size_ += take;
    bytes += take;
    size -= take;
    if (pending_size_ < sizeof pending_) return;
    block(pending_);
    pending_size_ = 0;
  }
  for (; size >= 32; bytes += 32, size -= 32) block(bytes);
  std::memcpy(pending_, bytes, size);
  pending_size_ = size;
}

std::uint64_t FastHasher::Digest() const {
  std::uint64_t h = Mix(Mix(Mix(Mix(total_, lane_[0]), lane_[1]), lane_[2]), lane_[3]);
  for (std::size_t i = 0; i < pending_size_; ++i) h = Mix(h, pending_[i]);
  return h;
}

std::uint64_t FastHash64(const void* data, std::size_t size) {
  FastHasher hasher;
  hasher.Feed(data, size);
  return hasher.Digest();
}

std::uint64_t HashFile(const std::string& path, std::uint64_t state) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + path + "' to hash it");
  std::vector<char> buffer(1 << 20);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    state = Fnv1a64(buffer.data(), static_cast<std::size_t>(in.gcount()), state);
  }
  if (in.bad()) throw std::runtime_error("read error while hashing '" + path + "'");
  return state;
}

std::string HexDigest(std::uint64_t hash) {
  char text[17];
  std::snprintf(text, sizeof(text), "%016llx", static_cast<unsigned long long>(hash));
  return text;
}

}  // namespace umbra
