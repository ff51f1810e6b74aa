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

namespace umbra {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void Fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

[[noreturn]] void FailAt(const std::string& path, int line, const std::string& what) {
  throw std::runtime_error(path + ":" + std::to_string(line) + ": " + what);
}

std::string ReadWholeFile(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) Fail(path, "no such file");
  if (fs::is_directory(path, ec)) Fail(path, "is a directory, not a mesh file");
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, std::string("cannot open: ") + std::strerror(errno));
  std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) Fail(path, "read error");
  return data;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Quoted(std::string_view s) {
  constexpr size_t kMax = 40;
  if (s.size() > kMax) return "'" + std::string(s.substr(0, kMax)) + "...'";
  return "'" + std::string(s) + "'";
}

// Locale-independent number parsing of a whole token ("+" prefix allowed).
bool ParseDouble(std::string_view s, double* out) {
  if (!s.empty() && s[0] == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && end == s.data() + s.size();
}

bool ParseInt(std::string_view s, long long* out) {
  if (!s.empty() && s[0] == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && end == s.data() + s.size();
}

bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

std::vector<std::string_view> SplitWhitespace(std::string_view line) {
  std::vector<std::string_view> tokens;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && IsSpace(line[i])) ++i;
    const size_t start = i;
    while (i < line.size() && !IsSpace(line[i])) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
  return tokens;
}

// ---------------------------------------------------------------- OBJ

struct ObjCorner {
  int v = -1;   // 0-based position index
  int vt = -1;  // 0-based texture coordinate index, -1 = none
};

struct ObjTriangle {
  ObjCorner corners[3];
  int line = 0;
};

// Resolves an OBJ index (1-based, or negative = relative to the `count` seen so far).
int ResolveObjIndex(const std::string& path, int line, std::string_view token, std::string_view what,
                    size_t count) {
  long long index = 0;
  if (!ParseInt(token, &index)) FailAt(path, line, "bad " + std::string(what) + " index " + Quoted(token));
  if (index == 0) FailAt(path, line, std::string(what) + " index 0 is invalid (OBJ indices start at 1)");
  if (index < 0) {
    const long long resolved = static_cast<long long>(count) + index;
    if (resolved < 0)
      FailAt(path, line,
             "relative " + std::string(what) + " index " + std::to_string(index) +
                 " reaches before the first one (" + std::to_string(count) + " so far)");
    return static_cast<int>(resolved);
  }
  if (index > std::numeric_limits<int>::max())
    FailAt(path, line, std::string(what) + " index " + std::to_string(index) + " is too large");
  return static_cast<int>(index - 1);
}

}  // namespace

MeshData ReadObj(const std::string& path) {
  const std::string text = ReadWholeFile(path);
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector2f> vt;
  std::vector<ObjTriangle> triangles;
  bool any_vt = false;

  size_t pos = 0;
  int line_number = 0;
  std::string logical;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    std::string_view physical(text.data() + pos, end - pos);
    pos = end + 1;
    ++line_number;
    const int line = line_number;
    // A trailing backslash continues the statement on the next line.
    logical.assign(physical);
    while (!logical.empty() && (logical.back() == '\r' || logical.back() == ' ')) logical.pop_back();
    while (!logical.empty() && logical.back() == '\\' && pos < text.size()) {
      logical.pop_back();
      size_t next_end = text.find('\n', pos);
      if (next_end == std::string::npos) next_end = text.size();
      logical.push_back(' ');
      logical.append(text, pos, next_end - pos);
      pos = next_end + 1;
      ++line_number;
      while (!logical.empty() && (logical.back() == '\r' || logical.back() == ' ')) logical.pop_back();
    }
    std::string_view statement(logical);
    if (const size_t hash = statement.find('#'); hash != std::string_view::npos)
      statement = statement.substr(0, hash);
    const std::vector<std::string_view> tokens = SplitWhitespace(statement);
    if (tokens.empty()) continue;
    const std::string_view keyword = tokens[0];
    if (keyword == "v") {
      if (tokens.size() < 4) FailAt(path, line, "'v' needs 3 coordinates");
      double xyz[3];
      for (int k = 0; k < 3; ++k)
        if (!ParseDouble(tokens[1 + k], &xyz[k]) || !std::isfinite(xyz[k]))
          FailAt(path, line, "bad vertex coordinate " + Quoted(tokens[1 + k]));
      v.emplace_back(static_cast<float>(xyz[0]), static_cast<float>(xyz[1]), static_cast<float>(xyz[2]));
    } else if (keyword == "vt") {
      if (tokens.size() < 2) FailAt(path, line, "'vt' needs at least 1 coordinate");
      double uv[2] = {0, 0};
      for (size_t k = 0; k < 2 && k + 1 < tokens.size(); ++k)
        if (!ParseDouble(tokens[1 + k], &uv[k]) || !std::isfinite(uv[k]))
          FailAt(path, line, "bad texture coordinate " + Quoted(tokens[1 + k]));
      vt.emplace_back(static_cast<float>(uv[0]), static_cast<float>(uv[1]));
    } else if (keyword == "f") {
      if (tokens.size() < 4)
        FailAt(path, line, "face has " + std::to_string(tokens.size() - 1) + " vertices (at least 3 needed)");
      std::vector<ObjCorner> corners;
      corners.reserve(tokens.size() - 1);
      for (size_t k = 1; k < tokens.size(); ++k) {
        const std::string_view corner = tokens[k];
        const size_t slash1 = corner.find('/');
        ObjCorner c;
        c.v = ResolveObjIndex(path, line, corner.substr(0, slash1), "vertex", v.size());
        if (slash1 != std::string_view::npos) {
          const std::string_view rest = corner.substr(slash1 + 1);
          const std::string_view vt_token = rest.substr(0, rest.find('/'));
          if (!vt_token.empty()) {
            c.vt = ResolveObjIndex(path, line, vt_token, "texture coordinate", vt.size());
            any_vt = true;
          }
        }
        corners.push_back(c);
      }
      for (size_t k = 1; k + 1 < corners.size(); ++k) {
        ObjTriangle t;
        t.corners[0] = corners[0];
        t.corners[1] = corners[k];
        t.corners[2] = corners[k + 1];
        t.line = line;
        triangles.push_back(t);
      }
    }
    // Everything else (vn, o, g, s, usemtl, mtllib, l, p, ...) does not concern a Lambertian mesh.
  }

  // Positive indices may name vertices declared later in the file, so check them at the end.
  for (const ObjTriangle& t : triangles)
    for (const ObjCorner& c : t.corners) {
      if (c.v >= static_cast<int>(v.size()))
        FailAt(path, t.line,
               "face references vertex " + std::to_string(c.v + 1) + " but there are " +
                   std::to_string(v.size()) + " vertices");
      if (c.vt >= static_cast<int>(vt.size()))
        FailAt(path, t.line,
               "face references texture coordinate " + std::to_string(c.vt + 1) + " but there are " +
                   std::to_string(vt.size()));
    }
  if (triangles.empty()) Fail(path, "no faces (a triangle mesh is needed)");

  MeshData mesh;
  mesh.triangles.reserve(triangles.size());
  if (!any_vt) {
    mesh.positions = std::move(v);
    for (const ObjTriangle& t : triangles)
      mesh.triangles.emplace_back(t.corners[0].v, t.corners[1].v, t.corners[2].v);
    return mesh;
  }
  // Per-vertex uvs: one output vertex per distinct (position, texture coordinate) pair.
  std::unordered_map<std::uint64_t, int> vertex_of;
  auto vertex = [&](const ObjCorner& c) {
    const std::uint64_t key = (static_cast<std::uint64_t>(c.v) << 32) | static_cast<std::uint32_t>(c.vt + 1);
    const auto [it, inserted] = vertex_of.try_emplace(key, static_cast<int>(mesh.positions.size()));
    if (inserted) {
      mesh.positions.push_back(v[c.v]);
      mesh.uvs.push_back(c.vt >= 0 ? vt[c.vt] : Eigen::Vector2f::Zero());
    }
    return it->second;
  };
  for (const ObjTriangle& t : triangles) {
    const int a = vertex(t.corners[0]), b = vertex(t.corners[1]), c = vertex(t.corners[2]);
    mesh.triangles.emplace_back(a, b, c);
  }
  return mesh;
}

// ---------------------------------------------------------------- PLY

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

MeshData ReadMesh(const std::string& path) {
  const std::string extension = Lower(fs::path(path).extension().string());
  if (extension == ".obj") return ReadObj(path);
  if (extension == ".ply") return ReadPly(path);
  Fail(path, "unknown mesh format '" + extension + "' (expected .obj or .ply)");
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

double SignedVolume(const MeshData& mesh) {
  double volume = 0;
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3d p0 = mesh.positions[t[0]].cast<double>();
    const Eigen::Vector3d p1 = mesh.positions[t[1]].cast<double>();
    const Eigen::Vector3d p2 = mesh.positions[t[2]].cast<double>();
    volume += p0.dot(p1.cross(p2));
  }
  return volume / 6.0;
}

// ---------------------------------------------------------------- bunny index.js

namespace {

// A JavaScript array of arrays of numbers, parsed from a fixed text layout.
class JsArrayParser {
 public:
  JsArrayParser(const std::string& path, const std::string& text, const std::string& name)
      : path_(path), text_(text), name_(name) {}

  // Finds `name` followed by '=' or ':' (e.g. `exports.positions=`) and parses the array after it.
  std::vector<std::vector<double>> Parse() {
    size_t at = 0;
    while (true) {
      at = text_.find(name_, at);
      if (at == std::string::npos) Fail(path_, "no '" + name_ + "' array found");
      const bool starts_word = at == 0 || !IsIdentifier(text_[at - 1]);
      pos_ = at + name_.size();
      const bool ends_word = pos_ >= text_.size() || !IsIdentifier(text_[pos_]);
      SkipSpace();
      if (starts_word && ends_word && pos_ < text_.size() && (text_[pos_] == '=' || text_[pos_] == ':')) {
        ++pos_;
        break;
      }
      at += name_.size();
    }
    std::vector<std::vector<double>> rows;
    Expect('[');
    SkipSpace();
    if (Peek() == ']') {
      ++pos_;
      return rows;
    }
    while (true) {
      SkipSpace();
      Expect('[');
      std::vector<double> row;
      SkipSpace();
      if (Peek() != ']') {
        while (true) {
          row.push_back(Number());
          SkipSpace();
          if (Peek() == ',') {
            ++pos_;
            continue;
          }
          Expect(']');
          break;
        }
      } else {
        ++pos_;
      }
      rows.push_back(std::move(row));
      SkipSpace();
      if (Peek() == ',') {
        ++pos_;
        SkipSpace();
        if (Peek() == ']') {  // trailing comma
          ++pos_;
          break;
        }
        continue;
      }
      Expect(']');
      break;
    }
    return rows;
  }

 private:
  static bool IsIdentifier(char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '$';
  }
  char Peek() const { return pos_ < text_.size() ? text_[pos_] : '\0'; }
  void SkipSpace() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  int Line() const { return 1 + static_cast<int>(std::count(text_.begin(), text_.begin() + pos_, '\n')); }
  std::string Where() const { return name_ + ": at byte " + std::to_string(pos_) + ": "; }
  void Expect(char c) {
    SkipSpace();
    if (Peek() != c) {
      const std::string got = pos_ < text_.size() ? "'" + std::string(1, text_[pos_]) + "'" : "end of file";
      FailAt(path_, Line(), Where() + "expected '" + std::string(1, c) + "', got " + got);
    }
    ++pos_;
  }
  double Number() {
    SkipSpace();
    const size_t start = pos_;
    while (pos_ < text_.size() &&
           (std::isdigit(static_cast<unsigned char>(text_[pos_])) || text_[pos_] == '.' ||
            text_[pos_] == '-' || text_[pos_] == '+' || text_[pos_] == 'e' || text_[pos_] == 'E'))
      ++pos_;
    const std::string_view token(text_.data() + start, pos_ - start);
    double value = 0;
    if (token.empty() || !ParseDouble(token, &value) || !std::isfinite(value)) {
      pos_ = start;
      FailAt(path_, Line(),
             Where() + "expected a number, got " + Quoted(token.empty() ? text_.substr(start, 10) : token));
    }
    return value;
  }

  const std::string& path_;
  const std::string& text_;
  std::string name_;
  size_t pos_ = 0;
};

}  // namespace

BunnyConversion ConvertBunnyJs(const std::string& index_js_path, const std::string& out_ply,
                               double height_m) {
  const std::string& path = index_js_path;
  if (!(height_m > 0) || !std::isfinite(height_m))
    Fail(path, "the target height must be a positive number of metres");
  std::error_code ec;
  if (!fs::exists(path, ec)) Fail(path, "no such file");
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, std::string("cannot open: ") + std::strerror(errno));
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());

  const std::vector<std::vector<double>> positions = JsArrayParser(path, text, "positions").Parse();
  const std::vector<std::vector<double>> cells = JsArrayParser(path, text, "cells").Parse();
  if (positions.empty()) Fail(path, "positions is empty");
  std::vector<Eigen::Vector3d> points;
  points.reserve(positions.size());
  for (size_t i = 0; i < positions.size(); ++i) {
    if (positions[i].size() != 3)
      Fail(path, "positions[" + std::to_string(i) + "] has " + std::to_string(positions[i].size()) +
                     " numbers, expected 3");
    // Y up -> Z up: a +90 degree rotation about X, (x, y, z) -> (x, -z, y).
    points.emplace_back(positions[i][0], -positions[i][2], positions[i][1]);
  }
  MeshData mesh;
  for (size_t i = 0; i < cells.size(); ++i) {
    const std::vector<double>& cell = cells[i];
    if (cell.size() < 3)
      Fail(path, "cells[" + std::to_string(i) + "] has " + std::to_string(cell.size()) +
                     " indices (at least 3 needed)");
    for (double index : cell)
      if (!(index >= 0 && index < static_cast<double>(points.size())) || index != std::floor(index))
        Fail(path, "cells[" + std::to_string(i) + "] references vertex " + std::to_string(index) +
                       " but there are " + std::to_string(points.size()) + " vertices");
    for (size_t j = 1; j + 1 < cell.size(); ++j)
      mesh.triangles.emplace_back(static_cast<int>(cell[0]), static_cast<int>(cell[j]),
                                  static_cast<int>(cell[j + 1]));
  }
  if (mesh.triangles.empty()) Fail(path, "cells is empty");

  Eigen::Vector3d lo = points[0], hi = points[0];
  for (const Eigen::Vector3d& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double extent = hi.z() - lo.z();
  if (!(extent > 0)) Fail(path, "the mesh has no height (all vertices at the same up coordinate)");
  const double scale = height_m / extent;
  const Eigen::Vector3d origin(0.5 * (lo.x() + hi.x()), 0.5 * (lo.y() + hi.y()), lo.z());
  mesh.positions.reserve(points.size());
  for (const Eigen::Vector3d& p : points) mesh.positions.push_back(((p - origin) * scale).cast<float>());
  if (SignedVolume(mesh) < 0)
    for (Eigen::Vector3i& t : mesh.triangles) std::swap(t[1], t[2]);
  WritePlyBinary(out_ply, mesh);

  BunnyConversion result;
  result.vertices = static_cast<int>(mesh.positions.size());
  result.triangles = static_cast<int>(mesh.triangles.size());
  float z_lo = mesh.positions[0].z(), z_hi = z_lo;
  for (const Eigen::Vector3f& p : mesh.positions) {
    z_lo = std::min(z_lo, p.z());
    z_hi = std::max(z_hi, p.z());
  }
  result.height_m = static_cast<double>(z_hi) - z_lo;
  return result;
}

}  // namespace umbra
