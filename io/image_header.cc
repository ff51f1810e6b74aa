#include "io/image_header.h"

#include <array>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <vector>

#include <spdlog/fmt/fmt.h>

#include "estimator/limits.h"

namespace umbra {
namespace {

std::uint32_t Be32(const unsigned char* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}
std::uint16_t Be16(const unsigned char* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }
std::int32_t Le32(const unsigned char* p) {
  return static_cast<std::int32_t>(std::uint32_t{p[0]} | (std::uint32_t{p[1]} << 8) | (std::uint32_t{p[2]} << 16) |
                                   (std::uint32_t{p[3]} << 24));
}

// JPEG: walk the marker segments to the first start-of-frame (SOF0-15 but
// DHT C4, JPG C8 and DAC CC), whose payload is precision, height, width.
std::optional<ImageHeaderSize> Jpeg(std::ifstream& in) {
  in.seekg(2);
  for (int segments = 0; segments < 1000 && in; ++segments) {
    int byte = in.get();
    if (byte != 0xFF) return std::nullopt;
    while (byte == 0xFF) byte = in.get();  // fill bytes
    if (byte == EOF) return std::nullopt;
    const int marker = byte;
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;  // no length
    unsigned char len[2];
    if (!in.read(reinterpret_cast<char*>(len), 2)) return std::nullopt;
    const int length = Be16(len);
    if (length < 2) return std::nullopt;
    if (marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC) {
      unsigned char sof[5];
      if (!in.read(reinterpret_cast<char*>(sof), 5)) return std::nullopt;
      return ImageHeaderSize{Be16(sof + 3), Be16(sof + 1)};
    }
    in.seekg(length - 2, std::ios::cur);
  }
  return std::nullopt;
}

// PNM: magic, then width and height as decimal tokens with # comments.
std::optional<ImageHeaderSize> Pnm(std::ifstream& in) {
  in.seekg(2);
  long long values[2] = {0, 0};
  for (long long& v : values) {
    int c = in.get();
    while (c != EOF && (std::isspace(c) || c == '#')) {
      if (c == '#')
        while (c != EOF && c != '\n') c = in.get();
      c = in.get();
    }
    if (c == EOF || !std::isdigit(c)) return std::nullopt;
    for (int digits = 0; c != EOF && std::isdigit(c) && digits < 12; ++digits, c = in.get()) v = v * 10 + (c - '0');
  }
  return ImageHeaderSize{values[0], values[1]};
}

// OpenEXR: magic, version, then attributes (name\0 type\0 int32 size, value)
// up to an empty name; dataWindow is box2i (xmin ymin xmax ymax).
std::optional<ImageHeaderSize> Exr(std::ifstream& in) {
  in.seekg(8);
  for (int attributes = 0; attributes < 1000 && in; ++attributes) {
    std::string name, type;
    std::getline(in, name, '\0');
    if (!in || name.empty()) return std::nullopt;
    std::getline(in, type, '\0');
    unsigned char size_bytes[4];
    if (!in.read(reinterpret_cast<char*>(size_bytes), 4)) return std::nullopt;
    const std::int32_t size = Le32(size_bytes);
    if (size < 0) return std::nullopt;
    if (name == "dataWindow" && type == "box2i" && size == 16) {
      unsigned char box[16];
      if (!in.read(reinterpret_cast<char*>(box), 16)) return std::nullopt;
      const long long xmin = Le32(box), ymin = Le32(box + 4), xmax = Le32(box + 8), ymax = Le32(box + 12);
      return ImageHeaderSize{xmax - xmin + 1, ymax - ymin + 1};
    }
    in.seekg(size, std::ios::cur);
  }
  return std::nullopt;
}

}  // namespace

std::optional<ImageHeaderSize> ReadImageHeaderSize(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::array<unsigned char, 26> head{};
  in.read(reinterpret_cast<char*>(head.data()), head.size());
  const auto got = static_cast<std::size_t>(in.gcount());
  in.clear();
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (got >= 24 && std::memcmp(head.data(), kPng, 8) == 0 && std::memcmp(head.data() + 12, "IHDR", 4) == 0)
    return ImageHeaderSize{Be32(head.data() + 16), Be32(head.data() + 20)};
  if (got >= 3 && head[0] == 0xFF && head[1] == 0xD8) return Jpeg(in);
  if (got >= 3 && head[0] == 'P' && head[1] >= '1' && head[1] <= '6') return Pnm(in);
  if (got >= 26 && head[0] == 'B' && head[1] == 'M') {
    const long long height = Le32(head.data() + 22);
    return ImageHeaderSize{Le32(head.data() + 18), height < 0 ? -height : height};
  }
  if (got >= 4 && head[0] == 0x76 && head[1] == 0x2F && head[2] == 0x31 && head[3] == 0x01) return Exr(in);
  return std::nullopt;
}

namespace {

// OpenEXR 3.1 allocates (and zeroes) the size an attribute states before it
// reads the value: a 500-byte file whose string attribute claims 2 GB costs
// 2 GB and seconds before the read fails (the frame fuzz target found it). No
// attribute of a well-formed file is longer than the rest of the file, so
// every header (all parts of a multi-part file) is walked and checked first.
// A header cut short is left to OpenEXR, which reports it.
void CheckExrAttributeSizes(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return;
  const long long file_size = static_cast<long long>(in.tellg());
  unsigned char head[8];
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(head), 8)) return;
  if (!(head[0] == 0x76 && head[1] == 0x2F && head[2] == 0x31 && head[3] == 0x01)) return;
  const bool multipart = (head[5] & 0x10) != 0;  // version flags: bit 12 of the little-endian int32
  for (int part = 0; part < 10000; ++part) {
    int attributes = 0;
    for (;; ++attributes) {
      std::string name, type;
      std::getline(in, name, '\0');
      if (!in) return;
      if (name.empty()) break;  // end of this header
      std::getline(in, type, '\0');
      unsigned char size_bytes[4];
      if (!in.read(reinterpret_cast<char*>(size_bytes), 4)) return;
      const long long size = Le32(size_bytes);
      const long long left = file_size - static_cast<long long>(in.tellg());
      if (size < 0 || size > left)
        throw std::runtime_error(fmt::format("'{}': the {}'s header attribute '{}' ({}) states {} bytes, more than "
                                             "the {} left in the file",
                                             path, what, name, type, size, left));
      in.seekg(size, std::ios::cur);
    }
    if (!multipart || attributes == 0) return;  // single part, or the empty header that ends the list
  }
}

}  // namespace

void CheckImageHeaderSize(const std::string& path, const std::string& what, long long max_side) {
  if (max_side <= 0) max_side = limits::kMaxImageSidePx;
  const std::optional<ImageHeaderSize> size = ReadImageHeaderSize(path);
  if (size && (size->width > max_side || size->height > max_side))
    throw std::runtime_error(fmt::format("'{}': the {} is {} x {} px, beyond the {} x {} px allowed", path, what,
                                         size->width, size->height, max_side, max_side));
  CheckExrAttributeSizes(path, what);
}

}  // namespace umbra
