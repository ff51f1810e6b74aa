#include "io/image_header.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <istream>
#include <stdexcept>
#include <string>
#include <utility>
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

// OpenEXR: magic, version, then per part a header of attributes (name\0
// type\0 int32 size, value) up to an empty name; a multi-part file (version
// flag bit 12) ends its list of headers with an empty header.
//
// The walk consumes each value the way OpenEXR 3.1's Header::readFrom does,
// which is not always `size` bytes: every known type reads its own layout
// (a box2i 16 bytes, a chlist up to its empty channel name, a preview
// 8 + 4 w h bytes) and only string, vectors, the ID manifest and unknown
// types read `size`. Following `size` instead would put the walk out of step
// with the library on a hostile file, and then the checks below would be
// made on other bytes than OpenEXR reads. Those checks: OpenEXR allocates
// (a string also zeroes) what a value states before reading it, so a
// 500-byte file claiming a 2 GB attribute cost 2 GB and seconds (the frame
// fuzz target found it): a value stating more than the rest of the file is
// refused here. A header cut short is left to OpenEXR, which reports it.
struct ExrWalk {
  std::optional<ImageHeaderSize> data_window;  // of the first part
  std::string problem;                         // non-empty: refuse the file
};

long long FixedExrValueSize(const std::string& type) {
  static const std::pair<const char*, int> kSizes[] = {
      {"box2i", 16},   {"box2f", 16}, {"chromaticities", 32}, {"compression", 1}, {"deepImageState", 1},
      {"double", 8},   {"envmap", 1}, {"float", 4},           {"int", 4},         {"keycode", 28},
      {"lineOrder", 1}, {"m33d", 72}, {"m33f", 36},           {"m44d", 128},      {"m44f", 64},
      {"rational", 8}, {"tiledesc", 9}, {"timecode", 8},      {"v2d", 16},        {"v2f", 8},
      {"v2i", 8},      {"v3d", 24},   {"v3f", 12},            {"v3i", 12}};
  for (const auto& [name, size] : kSizes)
    if (type == name) return size;
  return -1;  // read by its stated size (string, stringvector, floatvector, idmanifest, unknown types)
}

// A name as OpenEXR reads it: at most 255 characters and a NUL.
bool ReadExrName(std::istream& in, std::string* name) {
  name->clear();
  for (int c; (c = in.get()) != EOF;) {
    if (c == 0) return true;
    if (name->size() == 255) return false;
    name->push_back(static_cast<char>(c));
  }
  return false;
}

ExrWalk WalkExr(std::istream& in, long long file_size) {
  ExrWalk walk;
  unsigned char head[8];
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(head), 8)) return walk;
  const bool multipart = (head[5] & 0x10) != 0;  // version flags: bit 12 of the little-endian int32
  const auto left = [&] { return file_size - static_cast<long long>(in.tellg()); };
  const auto too_long = [&](const std::string& name, const std::string& type, long long bytes) {
    walk.problem = fmt::format("header attribute '{}' ({}) states {} bytes, more than the {} left in the file", name,
                               type, bytes, left());
  };
  for (int part = 0; part < 100000; ++part) {
    int attributes = 0;
    for (;; ++attributes) {
      std::string name, type;
      if (!ReadExrName(in, &name)) return walk;
      if (name.empty()) break;  // end of this header
      if (!ReadExrName(in, &type)) return walk;
      unsigned char bytes[8];
      if (!in.read(reinterpret_cast<char*>(bytes), 4)) return walk;
      const long long size = Le32(bytes);
      if (size < 0) return walk;  // OpenEXR refuses it
      const long long fixed = FixedExrValueSize(type);
      if (fixed >= 0) {
        if (fixed > left()) return walk;  // cut short
        if (part == 0 && name == "dataWindow" && type == "box2i") {
          unsigned char box[16];
          in.read(reinterpret_cast<char*>(box), 16);
          const long long xmin = Le32(box), ymin = Le32(box + 4), xmax = Le32(box + 8), ymax = Le32(box + 12);
          walk.data_window = ImageHeaderSize{xmax - xmin + 1, ymax - ymin + 1};
        } else {
          in.seekg(fixed, std::ios::cur);
        }
      } else if (type == "chlist") {
        for (std::string channel;;) {  // name, then type, pLinear, 3 reserved, xSampling, ySampling
          if (!ReadExrName(in, &channel)) return walk;
          if (channel.empty()) break;
          if (16 > left()) return walk;
          in.seekg(16, std::ios::cur);
        }
      } else if (type == "preview") {
        if (!in.read(reinterpret_cast<char*>(bytes), 8)) return walk;
        // Width and height (read as unsigned here: a negative one would be a huge allocation), then 4
        // bytes a pixel, allocated before they are read. w h < 2^64; compared without forming 4 w h.
        const unsigned long long width = static_cast<std::uint32_t>(Le32(bytes));
        const unsigned long long height = static_cast<std::uint32_t>(Le32(bytes + 4));
        const unsigned long long room = static_cast<unsigned long long>(std::max(0LL, left())) / 4;
        if (width != 0 && height > room / width) {
          walk.problem = fmt::format("header attribute '{}' (preview) states {} x {} pixels, more than the {} bytes "
                                     "left in the file",
                                     name, width, height, left());
          return walk;
        }
        in.seekg(static_cast<long long>(4 * width * height), std::ios::cur);
      } else {
        if (size > left()) {
          too_long(name, type, size);
          return walk;
        }
        in.seekg(size, std::ios::cur);
      }
      if (!in) return walk;
    }
    if (!multipart || attributes == 0) return walk;  // single part, or the empty header that ends the list
  }
  return walk;
}

ExrWalk WalkExrFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return {};
  const long long file_size = static_cast<long long>(in.tellg());
  return WalkExr(in, file_size);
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
  if (got >= 4 && head[0] == 0x76 && head[1] == 0x2F && head[2] == 0x31 && head[3] == 0x01)
    return WalkExrFile(path).data_window;
  return std::nullopt;
}

namespace {

// The formats the project reads, by their magic. cv::imread picks its decoder
// from the content, and OpenCV also decodes DICOM, WebP, JPEG 2000, Radiance
// HDR, Sun raster, PFM, PAM...: some allocate what the file states before
// reading it (GDCM's DICOM reader, a 161-byte file with an element of 2 GB:
// the frame fuzz target's out-of-memory), and none is checked above.
bool SupportedImageFormat(const std::string& path) {
  unsigned char m[8] = {};
  std::ifstream in(path, std::ios::binary);
  in.read(reinterpret_cast<char*>(m), 8);
  const std::streamsize got = in.gcount();
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (got >= 8 && std::memcmp(m, kPng, 8) == 0) return true;
  if (got >= 2 && m[0] == 0xFF && m[1] == 0xD8) return true;                    // JPEG
  if (got >= 2 && m[0] == 'P' && m[1] >= '1' && m[1] <= '6') return true;     // PNM
  if (got >= 2 && m[0] == 'B' && m[1] == 'M') return true;                     // BMP
  if (got >= 4 && m[0] == 0x76 && m[1] == 0x2F && m[2] == 0x31 && m[3] == 0x01) return true;  // OpenEXR
  // TIFF (recordings may be .tif): no header check here; OpenCV's and libtiff's own limits apply.
  if (got >= 4 && ((m[0] == 'I' && m[1] == 'I' && m[2] == 42 && m[3] == 0) ||
                   (m[0] == 'M' && m[1] == 'M' && m[2] == 0 && m[3] == 42)))
    return true;
  return false;
}

}  // namespace

void CheckImageHeaderSize(const std::string& path, const std::string& what, long long max_side) {
  if (max_side <= 0) max_side = limits::kMaxImageSidePx;
  if (!SupportedImageFormat(path))
    throw std::runtime_error(fmt::format("'{}': the {} is not a PNG, JPEG, PNM (P1-P6), BMP, TIFF or OpenEXR file",
                                         path, what));
  const std::optional<ImageHeaderSize> size = ReadImageHeaderSize(path);
  if (size && (size->width > max_side || size->height > max_side))
    throw std::runtime_error(fmt::format("'{}': the {} is {} x {} px, beyond the {} x {} px allowed", path, what,
                                         size->width, size->height, max_side, max_side));
  static const unsigned char kExr[4] = {0x76, 0x2F, 0x31, 0x01};
  unsigned char magic[4] = {};
  std::ifstream(path, std::ios::binary).read(reinterpret_cast<char*>(magic), 4);
  if (std::memcmp(magic, kExr, 4) == 0) {
    const ExrWalk walk = WalkExrFile(path);
    if (!walk.problem.empty()) throw std::runtime_error(fmt::format("'{}': the {}'s {}", path, what, walk.problem));
  }
}

}  // namespace umbra
