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

MeshData ReadMesh(const std::string& path) {
  const std::string extension = Lower(fs::path(path).extension().string());
  if (extension == ".obj") return ReadObj(path);
  if (extension == ".ply") return ReadPly(path);
  Fail(path, "unknown mesh format '" + extension + "' (expected .obj or .ply)");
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

}  // namespace umbra
