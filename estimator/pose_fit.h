// The geometry of fitting an object's placement on the ground to its
// silhouette in a frame (`umbra align`, io/alignment.cc): the planar
// correction of a placement, and the ray cast of the moved object's
// silhouette through the scene's camera (occlusion by the other surfaces
// included) without rebuilding its BVH. Pure compute (Embree through
// estimator/embree_scene.h); conventions: estimator/conventions.h (world Z
// up, metres; pixel centres at integers).
#pragma once

#include <atomic>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "estimator/embree_scene.h"
#include "estimator/scene.h"

namespace umbra {

// A change of an object's placement on the ground: every point q of the
// object moves to  q' = s Rz(theta) (q - pivot) + pivot + (dx, dy, 0),
// pivot = (centroid x, centroid y, lowest z) of its world vertices, so the
// object keeps standing on the plane it stands on.
struct PlanarDelta {
  double dx = 0, dy = 0;  // metres, world X and Y
  double theta_deg = 0;   // rotation about +Z (counter-clockwise seen from above), degrees
  double scale = 1;       // uniform scale about the pivot, > 0
};

// world_from_file' = D(delta) * world_from_file: the delta as a 4x4 world
// transform (pivot as in PlanarDelta).
Eigen::Matrix4d DeltaTransform(const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world);

// A rectangle of whole pixels: columns [x, x + width), rows [y, y + height).
struct PixelRect {
  int x = 0, y = 0, width = 0, height = 0;
  long area() const { return static_cast<long>(width) * height; }
};

// Ray casts one object's silhouette as the object is moved by a PlanarDelta:
// each world ray is taken into the object's scene-file placement by the
// inverse similarity instead of moving the mesh. The other surfaces are kept
// in a second scene so that they can hide the object. Thread-safety: after
// construction every method is const and may be called from any thread.
class SilhouetteCaster {
 public:
  // `object` indexes scene.surfaces (a programming error otherwise: aborts).
  // Throws std::runtime_error if Embree refuses a mesh.
  SilhouetteCaster(const Scene& scene, int object);

  struct Pose {
    Eigen::Matrix3d rotation_inverse;  // Rz(-theta)
    Eigen::Vector3d shift;             // (dx, dy, 0), metres
    double scale = 1;
  };
  Pose PoseOf(const PlanarDelta& d) const;

  // True if the ray (world origin, unit world `dir`) meets the moved object before anything else.
  bool Sees(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const Pose& pose) const;

  const Eigen::Vector3d& pivot() const { return pivot_; }  // world, metres (PlanarDelta's pivot)
  double radius() const { return radius_; }  // largest horizontal distance of a vertex from the pivot, metres
  double height() const { return height_; }  // vertical extent of the object, metres

 private:
  std::vector<Mesh> object_meshes_, static_meshes_;  // EmbreeScene keeps references: declared first
  std::unique_ptr<EmbreeScene> object_scene_, static_scene_;
  Eigen::Vector3d pivot_ = Eigen::Vector3d::Zero();
  double radius_ = 0, height_ = 0;
};

// Coverage of each pixel of `roi` by the object moved by `delta`, seen by
// the pinhole `camera` (its distortion ignored): row-major roi.height x
// roi.width values in [0, 1]. One ray through each pixel centre, then
// ss x ss stratified rays in the pixels next to a change (the contour
// band). Adds the rays traced to *rays when given. Parallel (TBB).
std::vector<float> SilhouetteCoverage(const SilhouetteCaster& caster, const CameraModel& camera, const PixelRect& roi,
                                      int ss, const PlanarDelta& delta, std::atomic<long>* rays);

// Pixels of `camera` that the object can cover when moved by up to
// radius_m (metres) from `centre` (any rotation, scale up to
// (1 + max_scale) times centre's), padded by `pad` pixels and clipped to the
// image; the whole image when a corner of that volume is behind the camera,
// an empty rectangle when it is out of view.
PixelRect SilhouetteBounds(const SilhouetteCaster& caster, const CameraModel& camera, const PlanarDelta& centre,
                           double radius_m, double max_scale, int pad);

}  // namespace umbra
