// The only wrapper around Embree: an RAII device + scene built from umbra
// meshes, with single-ray intersection and 16-wide occlusion queries.
// Thread-safety: after construction all queries are const and may be called
// from any number of threads at once.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "estimator/scene.h"

namespace umbra {

struct SurfaceHit {
  bool hit = false;
  int surface = -1;         // index into the mesh list
  int triangle = -1;
  Eigen::Vector3d point;    // world, metres
  Eigen::Vector3d normal;   // unit geometric normal, facing the incoming ray
  Eigen::Vector2f uv{0, 0}; // interpolated texture coordinates (0 if the mesh has none)
  double distance = 0;
};

class EmbreeScene {
 public:
  // Throws std::runtime_error if Embree cannot create the device or a mesh is invalid.
  explicit EmbreeScene(const std::vector<Mesh>& meshes);
  ~EmbreeScene();
  EmbreeScene(const EmbreeScene&) = delete;
  EmbreeScene& operator=(const EmbreeScene&) = delete;

  // Closest hit along origin + t dir, t in (t_near, inf).
  SurfaceHit Intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_near = 0) const;
  // Occlusion of up to 16 rays (t in (0, inf)). occluded[k] is set for k <
  // count with active[k]; inactive lanes are left false.
  void Occluded16(const float (*origins)[3], const float (*dirs)[3], const bool* active, int count,
                  bool* occluded) const;
  bool Occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) const;
  // Occlusion of n rays sharing one origin (t in (0, inf)), traced as
  // coherent packets of the widest size the device runs natively (16, 8 or
  // 4 lanes). dirs[i] need not be normalised; occluded[i] = 1 if blocked.
  void OccludedFromPoint(const float* origin, const float (*dirs)[3], int n, std::uint8_t* occluded) const;
  // Lanes of the packets OccludedFromPoint traces (16, 8 or 4).
  int PacketWidth() const;

  // Albedo of a hit, per channel (linear RGB).
  Eigen::Vector3f AlbedoAt(const SurfaceHit& hit) const;
  // Origin offset for secondary rays leaving a surface point along its normal.
  Eigen::Vector3d OffsetOrigin(const SurfaceHit& hit) const;
  const std::vector<Mesh>& meshes() const { return meshes_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  const std::vector<Mesh>& meshes_;
};

}  // namespace umbra
