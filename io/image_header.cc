#include "io/image_header.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <istream>
#include <stdexcept>
#include <streambuf>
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
std::uint16_t Le16(const unsigned char* p) { return static_cast<std::uint16_t>(p[0] | (p[1] << 8)); }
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
//
// What a header walk found (EXR, TIFF; the other formats only state a size).
struct HeaderWalk {
  std::optional<ImageHeaderSize> size;  // EXR: the first part's data window
  std::string problem;                  // non-empty: refuse the file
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

HeaderWalk WalkExr(std::istream& in, long long file_size) {
  HeaderWalk walk;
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
          walk.size = ImageHeaderSize{xmax - xmin + 1, ymax - ymin + 1};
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

// TIFF: byte order (II or MM), 42, the first IFD's offset; an IFD is a
// 16-bit entry count, then 12-byte entries (tag, type, count, the value or
// its offset), of which ImageWidth (256) and ImageLength (257) state the
// size, each as one SHORT or LONG. cv::imread decodes the first IFD, so that
// is the one walked. What libtiff would find broken is refused here, naming
// the file, instead of handing libtiff a size this walk did not check: a
// header cut short, an IFD outside the file or running past its end, an entry
// count libtiff refuses (0 or more than 4096), an IFD without either size
// entry or with one of another type or count. Every entry of either tag is
// bounded, so a duplicate cannot hide a larger size. A tiled TIFF's
// TileWidth (322) and TileLength (323), one SHORT or LONG each, must be
// positive multiples of 16 (TIFF 6.0) no larger than the image's side
// rounded up to 16 or 1024, whichever is larger (writers tile small images
// with their usual tile, libtiff's tools with 256): libtiff allocates a
// whole tile per read, so a small file stating 2^30 x 2^30 tiles over an
// 8 x 8 image would ask for an exabyte.
// BigTIFF (43, 64-bit offsets) is refused: the formats recordings list are
// classic TIFF.
constexpr long long kMaxTiffIfdEntries = 4096;  // libtiff's own sanity bound
constexpr long long kMaxTiffTileSide = 1024;     // a tile side allowed whatever the image's

HeaderWalk WalkTiff(std::istream& in, long long file_size) {
  HeaderWalk walk;
  unsigned char head[8];
  in.seekg(0);
  in.read(reinterpret_cast<char*>(head), 8);
  const long long got = in.gcount();
  in.clear();
  if (got < 4) {
    walk.problem = fmt::format("TIFF header is cut short ({} of 8 bytes)", got);
    return walk;
  }
  const bool big_endian = head[0] == 'M';
  const auto u16 = [&](const unsigned char* p) -> long long { return big_endian ? Be16(p) : Le16(p); };
  const auto u32 = [&](const unsigned char* p) -> long long {
    return big_endian ? Be32(p) : static_cast<std::uint32_t>(Le32(p));
  };
  if (u16(head + 2) == 43) {
    walk.problem = "header is BigTIFF's (magic 43), which is not supported (classic TIFF only, magic 42)";
    return walk;
  }
  if (got < 8) {
    walk.problem = fmt::format("TIFF header is cut short ({} of 8 bytes)", got);
    return walk;
  }
  const long long ifd = u32(head + 4);
  if (ifd < 8) {
    walk.problem = fmt::format("first TIFF IFD offset {} points into the 8-byte header", ifd);
    return walk;
  }
  if (ifd + 2 > file_size) {
    walk.problem = fmt::format("first TIFF IFD offset {} is outside the file ({} bytes)", ifd, file_size);
    return walk;
  }
  unsigned char count[2];
  in.seekg(ifd);
  if (!in.read(reinterpret_cast<char*>(count), 2)) {
    walk.problem = fmt::format("first TIFF IFD offset {} is outside the file ({} bytes)", ifd, file_size);
    return walk;
  }
  const long long entries = u16(count);
  if (entries == 0 || entries > kMaxTiffIfdEntries) {
    walk.problem = fmt::format("first TIFF IFD states {} entries (1 to {} allowed)", entries, kMaxTiffIfdEntries);
    return walk;
  }
  if (ifd + 2 + 12 * entries > file_size) {
    walk.problem = fmt::format("first TIFF IFD (offset {}) states {} entries of 12 bytes, more than the {} left in "
                               "the file",
                               ifd, entries, file_size - ifd - 2);
    return walk;
  }
  long long sides[2] = {-1, -1};  // ImageWidth, ImageLength
  long long tiles[2] = {-1, -1};  // TileWidth, TileLength
  const auto tag_name = [](long long tag) {
    return tag == 256 ? "ImageWidth" : tag == 257 ? "ImageLength" : tag == 322 ? "TileWidth" : "TileLength";
  };
  for (long long i = 0; i < entries; ++i) {
    unsigned char entry[12];
    if (!in.read(reinterpret_cast<char*>(entry), 12)) {
      walk.problem = fmt::format("first TIFF IFD (offset {}) is cut short", ifd);
      return walk;
    }
    const long long tag = u16(entry);
    if (tag != 256 && tag != 257 && tag != 322 && tag != 323) continue;
    const long long type = u16(entry + 2), values = u32(entry + 4);
    if ((type != 3 && type != 4) || values != 1) {  // SHORT, LONG; inline, first in the 4-byte field
      walk.problem = fmt::format("TIFF {} (tag {}) is of type {} with {} values, not one SHORT (3) or LONG (4)",
                                 tag_name(tag), tag, type, values);
      return walk;
    }
    long long& side = tag < 300 ? sides[tag - 256] : tiles[tag - 322];
    side = std::max(side, type == 3 ? u16(entry + 8) : u32(entry + 8));
  }
  for (const long long tag : {256, 257})
    if (sides[tag - 256] < 0) {
      walk.problem =
          fmt::format("first TIFF IFD has no {} (tag {})", tag == 256 ? "ImageWidth" : "ImageLength", tag);
      return walk;
    }
  for (const long long tag : {322, 323}) {
    const long long tile = tiles[tag - 322], side = sides[tag - 322];
    if (tile < 0) continue;  // (not tiled)
    const long long most = std::max(kMaxTiffTileSide, (side + 15) / 16 * 16);
    if (tile < 16 || tile % 16 != 0 || tile > most) {
      walk.problem = fmt::format("TIFF {} (tag {}) is {}: a tile side must be a positive multiple of 16, at most "
                                 "{} for an image {} of {}",
                                 tag_name(tag), tag, tile, most, tag == 322 ? "width" : "length", side);
      return walk;
    }
  }
  walk.size = ImageHeaderSize{sides[0], sides[1]};
  return walk;
}

bool IsExr(const unsigned char* m) { return m[0] == 0x76 && m[1] == 0x2F && m[2] == 0x31 && m[3] == 0x01; }
// Classic TIFF (42) and BigTIFF (43), either byte order.
bool IsTiff(const unsigned char* m) {
  return (m[0] == 'I' && m[1] == 'I' && (m[2] == 42 || m[2] == 43) && m[3] == 0) ||
         (m[0] == 'M' && m[1] == 'M' && m[2] == 0 && (m[3] == 42 || m[3] == 43));
}

// The walk of a file's header, by its magic.
HeaderWalk WalkHeaderFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return {};
  const long long file_size = static_cast<long long>(in.tellg());
  in.seekg(0);
  std::array<unsigned char, 26> head{};
  in.read(reinterpret_cast<char*>(head.data()), head.size());
  const auto got = static_cast<std::size_t>(in.gcount());
  in.clear();
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (got >= 24 && std::memcmp(head.data(), kPng, 8) == 0 && std::memcmp(head.data() + 12, "IHDR", 4) == 0)
    return {ImageHeaderSize{Be32(head.data() + 16), Be32(head.data() + 20)}, {}};
  if (got >= 3 && head[0] == 0xFF && head[1] == 0xD8) return {Jpeg(in), {}};
  if (got >= 3 && head[0] == 'P' && head[1] >= '1' && head[1] <= '6') return {Pnm(in), {}};
  if (got >= 26 && head[0] == 'B' && head[1] == 'M') {
    const long long height = Le32(head.data() + 22);
    return {ImageHeaderSize{Le32(head.data() + 18), height < 0 ? -height : height}, {}};
  }
  if (got >= 4 && IsExr(head.data())) return WalkExr(in, file_size);
  if (got >= 4 && IsTiff(head.data())) return WalkTiff(in, file_size);
  return {};
}

// A read-only, seekable std::istream buffer over bytes held elsewhere (no
// copy), so that the in-memory EXR gets the same walk as a file.
class ViewStreambuf : public std::streambuf {
 public:
  ViewStreambuf(const char* data, std::size_t size) {
    char* begin = const_cast<char*>(data);  // the get area is char*; nothing writes through it
    setg(begin, begin, begin + size);
  }

 protected:
  pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode which) override {
    const off_type base = dir == std::ios_base::beg   ? 0
                          : dir == std::ios_base::cur ? gptr() - eback()
                                                      : egptr() - eback();
    return seekpos(pos_type(base + off), which);
  }
  pos_type seekpos(pos_type pos, std::ios_base::openmode which) override {
    const off_type at = pos;
    if (!(which & std::ios_base::in) || at < 0 || at > egptr() - eback()) return pos_type(off_type(-1));
    setg(eback(), eback() + at, egptr());
    return pos;
  }
};

// Refuses what the walk found against `max_side`, naming `name`.
void Refuse(const std::string& name, const std::string& what, const HeaderWalk& walk, long long max_side) {
  if (max_side <= 0) max_side = limits::kMaxImageSidePx;
  if (walk.size && (walk.size->width > max_side || walk.size->height > max_side))
    throw std::runtime_error(fmt::format("'{}': the {} is {} x {} px, beyond the {} x {} px allowed", name, what,
                                         walk.size->width, walk.size->height, max_side, max_side));
  if (!walk.problem.empty()) throw std::runtime_error(fmt::format("'{}': the {}'s {}", name, what, walk.problem));
}

}  // namespace

std::optional<ImageHeaderSize> ReadImageHeaderSize(const std::string& path) { return WalkHeaderFile(path).size; }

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
  if (got >= 4 && IsExr(m)) return true;                                       // OpenEXR
  // TIFF (recordings may be .tif); BigTIFF too, so that WalkTiff refuses it by name.
  if (got >= 4 && IsTiff(m)) return true;
  return false;
}

}  // namespace

void CheckImageHeaderSize(const std::string& path, const std::string& what, long long max_side) {
  if (!SupportedImageFormat(path))
    throw std::runtime_error(fmt::format("'{}': the {} is not a PNG, JPEG, PNM (P1-P6), BMP, TIFF or OpenEXR file",
                                         path, what));
  Refuse(path, what, WalkHeaderFile(path), max_side);
}

void CheckExrHeaderInMemory(const char* data, std::size_t size, const std::string& name_for_messages,
                            const std::string& what, long long max_side) {
  // Not EXR by its magic: OpenEXR refuses it before reading any attribute.
  if (data == nullptr || size < 8 || !IsExr(reinterpret_cast<const unsigned char*>(data))) return;
  ViewStreambuf buffer(data, size);
  std::istream in(&buffer);
  Refuse(name_for_messages, what, WalkExr(in, static_cast<long long>(size)), max_side);
}

}  // namespace umbra
