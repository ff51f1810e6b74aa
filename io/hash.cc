#include "io/hash.h"

#include <cstdio>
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
