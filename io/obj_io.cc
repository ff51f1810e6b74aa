// Wavefront OBJ in.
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
  // Long: one pass over the statements, then the vt split that makes uvs per vertex.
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

}  // namespace umbra
