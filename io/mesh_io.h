// Triangle meshes from and to files: Wavefront OBJ and Stanford PLY (ASCII,
// binary little and big endian) in, binary little-endian PLY out, and the
// conversion of the npm `bunny` package's index.js into a PLY asset.
//
// Coordinates are passed through unchanged (the scene file places meshes in
// the world frame, Z up, metres; estimator/conventions.h). Every failure is a
// std::runtime_error whose message starts with the file name (and the line
// for text formats): "bunny.ply: face 12 references vertex 9999 but there are
// 8171 vertices". Malformed or truncated files are detected, never read past.
// All functions are thread-compatible (no shared state).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace umbra {

struct MeshData {
  std::vector<Eigen::Vector3f> positions;  // in the file's frame and unit
  std::vector<Eigen::Vector3i> triangles;  // indices into positions, counter-clockwise = front
  std::vector<Eigen::Vector2f> uvs;        // per vertex (same size as positions), or empty
};

// Reads an .obj or .ply file (extension compared case-insensitively).
// OBJ: `v`, `vt`, `f` with v, v/vt, v//vn and v/vt/vn corners, negative
// (relative) indices, polygons fan-triangulated; other statements ignored.
// When faces use texture coordinates, a position used with several `vt` is
// split into several vertices so that uvs are per vertex (corners without
// `vt` in such a file get uv (0, 0)). PLY: vertex x y z of any numeric type,
// optional s t / u v / texture_u texture_v / texture_s texture_t, faces from
// the `vertex_indices` (or `vertex_index`) list with any count and index
// types, polygons fan-triangulated, other elements and properties skipped.
// A file without any triangle is an error.
MeshData ReadMesh(const std::string& path);
MeshData ReadObj(const std::string& path);
MeshData ReadPly(const std::string& path);

// Binary little-endian PLY: float x y z (+ float s t when uvs are present),
// faces as `list uchar int vertex_indices`. Throws naming the file on failure.
void WritePlyBinary(const std::string& path, const MeshData& mesh);

// Signed volume enclosed by the triangles (sum of p0 . (p1 x p2) / 6): positive
// when a closed mesh's counter-clockwise faces point outward. In cubic units.
double SignedVolume(const MeshData& mesh);

struct BunnyConversion {
  int vertices = 0;
  int triangles = 0;
  double height_m = 0;  // z extent of the written mesh, metres
};

// Converts the npm package `bunny`'s index.js (`exports.positions=[[x,y,z],...]`,
// `exports.cells=[[i,j,k],...]`, Y up) into a binary PLY at `out_ply`: rotated
// to Z up by (x, y, z) -> (x, -z, y), scaled uniformly to a height (z extent)
// of `height_m` metres, translated so that min z = 0 and the centre of the x/y
// bounding box is at the origin, and with the winding flipped if needed so
// that the signed volume is positive (faces point outward). Parses the text
// itself (no JavaScript engine). Throws std::runtime_error naming the file.
BunnyConversion ConvertBunnyJs(const std::string& index_js_path, const std::string& out_ply, double height_m);

}  // namespace umbra
