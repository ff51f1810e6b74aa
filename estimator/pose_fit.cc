#include "estimator/pose_fit.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include <Eigen/Geometry>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"

namespace umbra {
namespace {

// Rotation about +Z by `radians` (counter-clockwise seen from above).
Eigen::Matrix3d RotationZ(double radians) { return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

}  // namespace

Eigen::Matrix4d DeltaTransform(const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world) {
  const Eigen::Matrix3d a = delta.scale * RotationZ(delta.theta_deg * kPi / 180.0);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = a;
  m.topRightCorner<3, 1>() = pivot_in_world + Eigen::Vector3d(delta.dx, delta.dy, 0) - a * pivot_in_world;
  return m;
}

SilhouetteCaster::SilhouetteCaster(const Scene& scene, int object) {
  if (object < 0 || object >= static_cast<int>(scene.surfaces.size())) {
    std::fprintf(stderr, "SilhouetteCaster: object %d out of range (%zu surfaces)\n", object, scene.surfaces.size());
    std::abort();
  }
  object_meshes_.push_back(scene.surfaces[object]);
  for (size_t i = 0; i < scene.surfaces.size(); ++i)
    if (static_cast<int>(i) != object) static_meshes_.push_back(scene.surfaces[i]);
  object_scene_ = std::make_unique<EmbreeScene>(object_meshes_);
  if (!static_meshes_.empty()) static_scene_ = std::make_unique<EmbreeScene>(static_meshes_);
  const std::vector<Eigen::Vector3f>& v = object_meshes_[0].positions;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double zmin = std::numeric_limits<double>::infinity(), zmax = -zmin;
  for (const Eigen::Vector3f& p : v) {
    sum += p.cast<double>();
    zmin = std::min(zmin, static_cast<double>(p.z()));
    zmax = std::max(zmax, static_cast<double>(p.z()));
  }
  pivot_ = Eigen::Vector3d(sum.x() / v.size(), sum.y() / v.size(), zmin);
  for (const Eigen::Vector3f& p : v) radius_ = std::max(radius_, (p.cast<double>() - pivot_).head<2>().norm());
  height_ = zmax - zmin;
}

SilhouetteCaster::Pose SilhouetteCaster::PoseOf(const PlanarDelta& d) const {
  return {RotationZ(-d.theta_deg * kPi / 180.0), Eigen::Vector3d(d.dx, d.dy, 0), d.scale};
}

bool SilhouetteCaster::Sees(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const Pose& pose) const {
  const Eigen::Vector3d local_origin = pose.rotation_inverse * (origin - pivot_ - pose.shift) / pose.scale + pivot_;
  const Eigen::Vector3d local_dir = pose.rotation_inverse * dir;
  const SurfaceHit hit = object_scene_->Intersect(local_origin, local_dir);
  if (!hit.hit) return false;
  if (!static_scene_) return true;
  const double t = hit.distance * pose.scale;  // the similarity scales distances
  const SurfaceHit other = static_scene_->Intersect(origin, dir);
  return !(other.hit && other.distance < t * (1 - 1e-7));
}

std::vector<float> SilhouetteCoverage(const SilhouetteCaster& caster, const CameraModel& camera, const PixelRect& roi,
                                      int ss, const PlanarDelta& delta, std::atomic<long>* rays) {
  const SilhouetteCaster::Pose pose = caster.PoseOf(delta);
  const Eigen::Vector3d eye = camera.CenterInWorld();
  const Eigen::Matrix3d world_from_camera = camera.camera_from_world_rotation.transpose();
  auto sees = [&](double u, double v) {
    const Eigen::Vector3d dir =
        (world_from_camera * Eigen::Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0)).normalized();
    return caster.Sees(eye, dir, pose);
  };
  const size_t w = static_cast<size_t>(std::max(roi.width, 0));
  // Centre rays first: the band that gets stratified rays is where they disagree.
  std::vector<std::uint8_t> centre(w * std::max(roi.height, 0));
  tbb::parallel_for(tbb::blocked_range<int>(0, roi.height), [&](const tbb::blocked_range<int>& r) {
    for (int y = r.begin(); y < r.end(); ++y) {
      std::uint8_t* row = centre.data() + y * w;
      for (int x = 0; x < roi.width; ++x) row[x] = sees(roi.x + x, roi.y + y) ? 1 : 0;
    }
  });
  const long traced = roi.area();
  std::vector<float> coverage(centre.size());
  std::atomic<long> extra{0};
  tbb::parallel_for(tbb::blocked_range<int>(0, roi.height), [&](const tbb::blocked_range<int>& r) {
    long local = 0;
    for (int y = r.begin(); y < r.end(); ++y) {
      float* out = coverage.data() + y * w;
      for (int x = 0; x < roi.width; ++x) {
        const std::uint8_t c = centre[y * w + x];
        bool edge = false;
        for (int dy = -1; dy <= 1 && !edge; ++dy)
          for (int dx = -1; dx <= 1 && !edge; ++dx) {
            const int yy = std::clamp(y + dy, 0, roi.height - 1), xx = std::clamp(x + dx, 0, roi.width - 1);
            edge = centre[yy * w + xx] != c;
          }
        if (!edge) {
          out[x] = c;
          continue;
        }
        int hits = 0;
        for (int a = 0; a < ss; ++a)
          for (int b = 0; b < ss; ++b)
            hits += sees(roi.x + x + (b + 0.5) / ss - 0.5, roi.y + y + (a + 0.5) / ss - 0.5) ? 1 : 0;
        local += ss * ss;
        out[x] = static_cast<float>(hits) / (ss * ss);
      }
    }
    extra += local;
  });
  if (rays) *rays += traced + extra.load();
  return coverage;
}

PixelRect SilhouetteBounds(const SilhouetteCaster& caster, const CameraModel& camera, const PlanarDelta& centre,
                           double radius_m, double max_scale, int pad) {
  const PixelRect image{0, 0, camera.width, camera.height};
  const Eigen::Vector3d p = caster.pivot() + Eigen::Vector3d(centre.dx, centre.dy, 0);
  const double r = caster.radius() * centre.scale * (1 + max_scale) + radius_m;
  const double h = caster.height() * centre.scale * (1 + max_scale);
  double u0 = std::numeric_limits<double>::infinity(), v0 = u0, u1 = -u0, v1 = -u0;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d q = p + Eigen::Vector3d(corner & 1 ? r : -r, corner & 2 ? r : -r, corner & 4 ? h : 0);
    double u, v;
    if (!camera.Project(q, &u, &v)) return image;
    u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
  }
  const PixelRect box{static_cast<int>(std::floor(u0)) - pad, static_cast<int>(std::floor(v0)) - pad,
                      static_cast<int>(std::ceil(u1 - u0)) + 2 * pad + 1,
                      static_cast<int>(std::ceil(v1 - v0)) + 2 * pad + 1};
  // Intersection with the image (as cv::Rect's operator& does: empty is all zeros).
  const int x0 = std::max(box.x, image.x), y0 = std::max(box.y, image.y);
  const int x1 = std::min(box.x + box.width, image.x + image.width);
  const int y1 = std::min(box.y + box.height, image.y + image.height);
  if (x1 <= x0 || y1 <= y0) return PixelRect{};
  return PixelRect{x0, y0, x1 - x0, y1 - y0};
}

}  // namespace umbra
