// Stanford PLY in (ASCII, binary little and big endian) and binary little-endian PLY out.
#include "io/mesh_io.h"

#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string_view>
#include <unordered_map>

#include <Eigen/Geometry>

#include "io/atomic_file.h"
#include "io/mesh_io_internal.h"

namespace umbra {

using mesh_io_internal::Fail;
using mesh_io_internal::FailAt;
using mesh_io_internal::IsSpace;
using mesh_io_internal::Lower;
using mesh_io_internal::ParseDouble;
using mesh_io_internal::ParseInt;
using mesh_io_internal::Quoted;
using mesh_io_internal::ReadWholeFile;
using mesh_io_internal::SplitWhitespace;
namespace fs = std::filesystem;

namespace {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };
enum class PlyFormat { kAscii, kBinaryLittleEndian, kBinaryBigEndian };

bool ParsePlyType(std::string_view name, PlyType* type) {
  static const std::pair<std::string_view, PlyType> kNames[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [n, t] : kNames)
    if (n == name) {
      *type = t;
      return true;
    }
  return false;
}

size_t PlyTypeSize(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 1;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;  // the item type for lists
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

// Sequential reader of a PLY body in any of the three formats. Every read is
// bounds-checked; errors name the element instance being read.
class PlyBody {
 public:
  PlyBody(const std::string& path, std::string_view data, PlyFormat format, int first_line)
      : path_(path), data_(data), format_(format), line_(first_line) {}

  void SetContext(const std::string& element, std::uint64_t index, std::uint64_t count) {
    element_ = &element;
    index_ = index;
    count_ = count;
  }

  double Read(PlyType type) {
    if (format_ == PlyFormat::kAscii) return ReadAscii();
    const size_t size = PlyTypeSize(type);
    if (data_.size() - pos_ < size)
      Fail(path_, "file is truncated: the data ends inside " + *element_ + " " + std::to_string(index_) +
                      " (the header declares " + std::to_string(count_) + ")");
    unsigned char bytes[8];
    std::memcpy(bytes, data_.data() + pos_, size);
    pos_ += size;
    const bool file_is_little = format_ == PlyFormat::kBinaryLittleEndian;
    if (file_is_little != (std::endian::native == std::endian::little)) std::reverse(bytes, bytes + size);
    switch (type) {
      case PlyType::kInt8:
        return static_cast<double>(static_cast<std::int8_t>(bytes[0]));
      case PlyType::kUint8:
        return static_cast<double>(bytes[0]);
      case PlyType::kInt16:
        return Load<std::int16_t>(bytes);
      case PlyType::kUint16:
        return Load<std::uint16_t>(bytes);
      case PlyType::kInt32:
        return Load<std::int32_t>(bytes);
      case PlyType::kUint32:
        return Load<std::uint32_t>(bytes);
      case PlyType::kFloat32:
        return Load<float>(bytes);
      case PlyType::kFloat64:
        return Load<double>(bytes);
    }
    return 0;
  }

  // A list length or vertex index: a non-negative integer that fits in an int.
  long long ReadIndex(PlyType type, const char* what) {
    const double value = Read(type);
    if (!(value >= 0) || value != std::floor(value) || value > std::numeric_limits<int>::max())
      FailHere("bad " + std::string(what) + " " + Number(value) + " in " + *element_ + " " +
               std::to_string(index_));
    return static_cast<long long>(value);
  }

  bool is_ascii() const { return format_ == PlyFormat::kAscii; }
  int line() const { return line_; }
  size_t remaining() const { return data_.size() - pos_; }

  [[noreturn]] void FailHere(const std::string& what) const {
    if (is_ascii()) FailAt(path_, line_, what);
    Fail(path_, what);
  }

 private:
  template <typename T>
  static double Load(const unsigned char* bytes) {
    T value;
    std::memcpy(&value, bytes, sizeof(T));
    return static_cast<double>(value);
  }

  static std::string Number(double value) {
    char text[64];
    std::snprintf(text, sizeof(text), "%.17g", value);
    return text;
  }

  double ReadAscii() {
    while (pos_ < data_.size() && (IsSpace(data_[pos_]) || data_[pos_] == '\n')) {
      if (data_[pos_] == '\n') ++line_;
      ++pos_;
    }
    if (pos_ >= data_.size())
      FailAt(path_, line_,
             "unexpected end of file inside " + *element_ + " " + std::to_string(index_) +
                 " (the header declares " + std::to_string(count_) + ")");
    const size_t start = pos_;
    while (pos_ < data_.size() && !IsSpace(data_[pos_]) && data_[pos_] != '\n') ++pos_;
    const std::string_view token = data_.substr(start, pos_ - start);
    double value = 0;
    if (!ParseDouble(token, &value))
      FailAt(path_, line_,
             "expected a number in " + *element_ + " " + std::to_string(index_) + ", got " + Quoted(token));
    return value;
  }

  const std::string& path_;
  std::string_view data_;
  PlyFormat format_;
  size_t pos_ = 0;
  int line_;
  const std::string* element_ = nullptr;
  std::uint64_t index_ = 0, count_ = 0;
};

}  // namespace

MeshData ReadPly(const std::string& path) {
  // Long: the header grammar and the body read it describes, kept in file order.
  const std::string data = ReadWholeFile(path);
  // Header: text lines up to and including "end_header".
  size_t pos = 0;
  int line = 0;
  auto next_line = [&](std::string_view* out) {
    if (pos >= data.size()) return false;
    size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    *out = std::string_view(data).substr(pos, end - pos);
    if (!out->empty() && out->back() == '\r') out->remove_suffix(1);
    pos = std::min(end + 1, data.size());
    ++line;
    return true;
  };
  std::string_view text;
  if (!next_line(&text) || text != "ply") Fail(path, "not a PLY file (the first line is not 'ply')");
  bool have_format = false;
  PlyFormat format = PlyFormat::kAscii;
  std::vector<PlyElement> elements;
  bool ended = false;
  while (next_line(&text)) {
    const std::vector<std::string_view> tokens = SplitWhitespace(text);
    if (tokens.empty()) continue;
    const std::string_view keyword = tokens[0];
    if (keyword == "end_header") {
      ended = true;
      break;
    } else if (keyword == "comment" || keyword == "obj_info") {
      continue;
    } else if (keyword == "format") {
      if (tokens.size() < 2) FailAt(path, line, "'format' needs a value");
      if (tokens[1] == "ascii") {
        format = PlyFormat::kAscii;
      } else if (tokens[1] == "binary_little_endian") {
        format = PlyFormat::kBinaryLittleEndian;
      } else if (tokens[1] == "binary_big_endian") {
        format = PlyFormat::kBinaryBigEndian;
      } else {
        FailAt(path, line, "unknown PLY format " + Quoted(tokens[1]));
      }
      have_format = true;
    } else if (keyword == "element") {
      long long count = 0;
      if (tokens.size() != 3 || !ParseInt(tokens[2], &count) || count < 0)
        FailAt(path, line, "expected 'element NAME COUNT'");
      for (const PlyElement& e : elements)
        if (e.name == tokens[1]) FailAt(path, line, "element " + Quoted(tokens[1]) + " is declared twice");
      elements.push_back({std::string(tokens[1]), static_cast<std::uint64_t>(count), {}});
    } else if (keyword == "property") {
      if (elements.empty()) FailAt(path, line, "property before any element");
      PlyProperty p;
      if (tokens.size() >= 2 && tokens[1] == "list") {
        if (tokens.size() != 5 || !ParsePlyType(tokens[2], &p.count_type) ||
            !ParsePlyType(tokens[3], &p.type))
          FailAt(path, line, "expected 'property list COUNT_TYPE ITEM_TYPE NAME'");
        p.is_list = true;
        p.name = tokens[4];
      } else {
        if (tokens.size() != 3 || !ParsePlyType(tokens[1], &p.type))
          FailAt(path, line,
                 "expected 'property TYPE NAME' with a PLY type (char, uchar, short, ushort, "
                 "int, uint, float, double or int8 ... float64)");
        p.name = tokens[2];
      }
      elements.back().properties.push_back(p);
    } else {
      FailAt(path, line, "unknown header line " + Quoted(text));
    }
  }
  if (!ended) Fail(path, "the header has no 'end_header' line");
  if (!have_format) Fail(path, "the header has no 'format' line");

  const PlyElement* vertex_element = nullptr;
  for (const PlyElement& e : elements)
    if (e.name == "vertex") vertex_element = &e;
  if (!vertex_element) Fail(path, "no 'vertex' element");
  int xyz[3] = {-1, -1, -1};
  int uv[2] = {-1, -1};
  {
    const char* kUvNames[][2] = {
        {"s", "t"}, {"u", "v"}, {"texture_u", "texture_v"}, {"texture_s", "texture_t"}};
    const std::vector<PlyProperty>& props = vertex_element->properties;
    for (int k = 0; k < static_cast<int>(props.size()); ++k) {
      if (props[k].is_list) continue;
      for (int a = 0; a < 3; ++a)
        if (props[k].name == std::string(1, static_cast<char>('x' + a))) xyz[a] = k;
    }
    for (int a = 0; a < 3; ++a)
      if (xyz[a] < 0)
        Fail(path,
             std::string("the vertex element has no scalar property '") + static_cast<char>('x' + a) + "'");
    for (const auto& names : kUvNames) {
      int found[2] = {-1, -1};
      for (int k = 0; k < static_cast<int>(props.size()); ++k)
        for (int a = 0; a < 2; ++a)
          if (!props[k].is_list && props[k].name == names[a]) found[a] = k;
      if (found[0] >= 0 && found[1] >= 0) {
        uv[0] = found[0];
        uv[1] = found[1];
        break;
      }
    }
  }
  const std::uint64_t vertex_count = vertex_element->count;
  if (vertex_count > static_cast<std::uint64_t>(std::numeric_limits<int>::max()))
    Fail(path, "too many vertices (" + std::to_string(vertex_count) + ")");

  PlyBody body(path, std::string_view(data).substr(pos), format, line + 1);
  // Never reserve more than the data could hold (a corrupt count must not exhaust memory).
  auto capped = [&](std::uint64_t count) {
    return static_cast<size_t>(std::min<std::uint64_t>(count, body.remaining() + 1));
  };
  MeshData mesh;
  bool have_faces = false;
  std::vector<double> values;
  std::vector<long long> polygon;
  for (const PlyElement& element : elements) {
    const bool is_vertex = &element == vertex_element;
    const bool is_face = element.name == "face";
    int indices_property = -1;
    if (is_face) {
      for (int k = 0; k < static_cast<int>(element.properties.size()); ++k)
        if (element.properties[k].is_list &&
            (element.properties[k].name == "vertex_indices" || element.properties[k].name == "vertex_index"))
          indices_property = k;
      if (indices_property < 0) Fail(path, "the face element has no 'vertex_indices' list property");
      have_faces = true;
      mesh.triangles.reserve(capped(element.count));
    }
    if (is_vertex) {
      mesh.positions.reserve(capped(element.count));
      if (uv[0] >= 0) mesh.uvs.reserve(capped(element.count));
    }
    values.assign(element.properties.size(), 0.0);
    // An element without properties holds no bytes, whatever its count: looping over a count of 3e12
    // reading nothing was a hang (the ply fuzz target's timeout).
    if (element.properties.empty()) continue;
    for (std::uint64_t i = 0; i < element.count; ++i) {
      body.SetContext(element.name, i, element.count);
      for (int k = 0; k < static_cast<int>(element.properties.size()); ++k) {
        const PlyProperty& p = element.properties[k];
        if (!p.is_list) {
          values[k] = body.Read(p.type);
          continue;
        }
        const long long n = body.ReadIndex(p.count_type, "list length");
        if (k != indices_property) {
          for (long long j = 0; j < n; ++j) body.Read(p.type);
          continue;
        }
        const int face_line = body.line();
        polygon.clear();
        for (long long j = 0; j < n; ++j) {
          const double value = body.Read(p.type);
          if (!(value >= 0 && value < static_cast<double>(vertex_count)) || value != std::floor(value)) {
            char text[64];
            std::snprintf(text, sizeof(text), "%.17g", value);
            body.FailHere("face " + std::to_string(i) + " references vertex " + text + " but there are " +
                          std::to_string(vertex_count) + " vertices");
          }
          polygon.push_back(static_cast<long long>(value));
        }
        if (n < 3) {
          const std::string what =
              "face " + std::to_string(i) + " has " + std::to_string(n) + " vertices (at least 3 needed)";
          if (body.is_ascii()) FailAt(path, face_line, what);
          Fail(path, what);
        }
        for (long long j = 1; j + 1 < n; ++j)
          mesh.triangles.emplace_back(static_cast<int>(polygon[0]), static_cast<int>(polygon[j]),
                                      static_cast<int>(polygon[j + 1]));
      }
      if (is_vertex) {
        const Eigen::Vector3d p(values[xyz[0]], values[xyz[1]], values[xyz[2]]);
        if (!p.allFinite()) body.FailHere("vertex " + std::to_string(i) + " has a non-finite coordinate");
        mesh.positions.push_back(p.cast<float>());
        if (uv[0] >= 0)
          mesh.uvs.emplace_back(static_cast<float>(values[uv[0]]), static_cast<float>(values[uv[1]]));
      }
    }
  }
  if (!have_faces || mesh.triangles.empty()) Fail(path, "no faces (a triangle mesh is needed)");
  return mesh;
}

namespace {

void AppendLittleEndian(std::string* out, const void* value, size_t size) {
  unsigned char bytes[8];
  std::memcpy(bytes, value, size);
  if (std::endian::native == std::endian::big) std::reverse(bytes, bytes + size);
  out->append(reinterpret_cast<const char*>(bytes), size);
}



}  // namespace

void WritePlyBinary(const std::string& path, const MeshData& mesh) {
  const bool has_uvs = !mesh.uvs.empty();
  if (has_uvs && mesh.uvs.size() != mesh.positions.size())
    Fail(path, "cannot write: " + std::to_string(mesh.uvs.size()) + " uvs for " +
                   std::to_string(mesh.positions.size()) + " vertices");
  for (size_t i = 0; i < mesh.triangles.size(); ++i)
    if (mesh.triangles[i].minCoeff() < 0 ||
        mesh.triangles[i].maxCoeff() >= static_cast<int>(mesh.positions.size()))
      Fail(path, "cannot write: triangle " + std::to_string(i) + " has an index out of range");
  std::string bytes = "ply\nformat binary_little_endian 1.0\ncomment written by umbra\nelement vertex " +
                      std::to_string(mesh.positions.size()) +
                      "\nproperty float x\nproperty float y\nproperty float z\n";
  if (has_uvs) bytes += "property float s\nproperty float t\n";
  bytes += "element face " + std::to_string(mesh.triangles.size()) +
           "\nproperty list uchar int vertex_indices\nend_header\n";
  bytes.reserve(bytes.size() + mesh.positions.size() * (has_uvs ? 20 : 12) + mesh.triangles.size() * 13);
  for (size_t i = 0; i < mesh.positions.size(); ++i) {
    for (int a = 0; a < 3; ++a) AppendLittleEndian(&bytes, &mesh.positions[i][a], 4);
    if (has_uvs)
      for (int a = 0; a < 2; ++a) AppendLittleEndian(&bytes, &mesh.uvs[i][a], 4);
  }
  for (const Eigen::Vector3i& t : mesh.triangles) {
    bytes.push_back(3);
    for (int a = 0; a < 3; ++a) {
      const std::int32_t index = t[a];
      AppendLittleEndian(&bytes, &index, 4);
    }
  }
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

}  // namespace umbra
