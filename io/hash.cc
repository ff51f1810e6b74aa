#include "io/hash.h"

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

std::uint64_t FastHash64(const void* data, std::size_t size) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  std::uint64_t lane[4] = {0x243F6A8885A308D3ull, 0x13198A2E03707344ull, 0xA4093822299F31D0ull, 0x082EFA98EC4E6C89ull};
  std::size_t i = 0;
  for (; i + 32 <= size; i += 32)
    for (int l = 0; l < 4; ++l) {
      std::uint64_t w;
      std::memcpy(&w, bytes + i + 8 * l, 8);
      lane[l] = Mix(lane[l], w);
    }
  std::uint64_t h = Mix(Mix(Mix(Mix(size, lane[0]), lane[1]), lane[2]), lane[3]);
  for (; i < size; ++i) h = Mix(h, bytes[i]);
  return h;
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
