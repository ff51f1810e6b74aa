// The npm `bunny` package's index.js converted into a PLY asset.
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
