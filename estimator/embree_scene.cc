#include "estimator/embree_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <embree3/rtcore.h>

namespace umbra {

struct EmbreeScene::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<unsigned> geometry_to_surface;
  int packet_width = 4;  // widest natively supported rtcOccludedN
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

namespace {

void ThrowOnDeviceError(RTCDevice device, const char* what) {
  const RTCError err = rtcGetDeviceError(device);
  if (err != RTC_ERROR_NONE)
    throw std::runtime_error(std::string("Embree failed while ") + what + " (error " +
                             std::to_string(static_cast<int>(err)) + ")");
}

}  // namespace

EmbreeScene::EmbreeScene(const std::vector<Mesh>& meshes) : impl_(std::make_unique<Impl>()), meshes_(meshes) {
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) throw std::runtime_error("Embree could not create a device");
  if (rtcGetDeviceProperty(impl_->device, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED))
    impl_->packet_width = 16;
  else if (rtcGetDeviceProperty(impl_->device, RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED))
    impl_->packet_width = 8;
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_HIGH);
  // Robust traversal costs the transport builder only ~4% (measured) and
  // keeps its rays decided as they always were.
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
  for (size_t s = 0; s < meshes.size(); ++s) {
    const Mesh& mesh = meshes[s];
    RTCGeometry geom = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
    auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(
        geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), mesh.positions.size()));
    auto* indices = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
        geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), mesh.triangles.size()));
    if (!vertices || !indices) {
      rtcReleaseGeometry(geom);
      throw std::runtime_error("Embree could not allocate buffers for surface '" + mesh.name + "'");
    }
    for (size_t v = 0; v < mesh.positions.size(); ++v)
      for (int k = 0; k < 3; ++k) vertices[3 * v + k] = mesh.positions[v][k];
    for (size_t t = 0; t < mesh.triangles.size(); ++t)
      for (int k = 0; k < 3; ++k) indices[3 * t + k] = static_cast<unsigned>(mesh.triangles[t][k]);
    rtcCommitGeometry(geom);
    const unsigned id = rtcAttachGeometry(impl_->scene, geom);
    rtcReleaseGeometry(geom);
    if (impl_->geometry_to_surface.size() <= id) impl_->geometry_to_surface.resize(id + 1);
    impl_->geometry_to_surface[id] = static_cast<unsigned>(s);
  }
  rtcCommitScene(impl_->scene);
  ThrowOnDeviceError(impl_->device, "building the scene");
}

EmbreeScene::~EmbreeScene() = default;

SurfaceHit EmbreeScene::Intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_near) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh;
  rh.ray.org_x = static_cast<float>(origin.x());
  rh.ray.org_y = static_cast<float>(origin.y());
  rh.ray.org_z = static_cast<float>(origin.z());
  rh.ray.dir_x = static_cast<float>(dir.x());
  rh.ray.dir_y = static_cast<float>(dir.y());
  rh.ray.dir_z = static_cast<float>(dir.z());
  rh.ray.tnear = static_cast<float>(t_near);
  rh.ray.tfar = std::numeric_limits<float>::infinity();
  rh.ray.time = 0;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &context, &rh);
  SurfaceHit out;
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return out;
  out.hit = true;
  out.surface = static_cast<int>(impl_->geometry_to_surface[rh.hit.geomID]);
  out.triangle = static_cast<int>(rh.hit.primID);
  out.distance = rh.ray.tfar;
  const Mesh& mesh = meshes_[out.surface];
  const Eigen::Vector3i& tri = mesh.triangles[out.triangle];
  const Eigen::Vector3d p0 = mesh.positions[tri[0]].cast<double>();
  const Eigen::Vector3d p1 = mesh.positions[tri[1]].cast<double>();
  const Eigen::Vector3d p2 = mesh.positions[tri[2]].cast<double>();
  const double b1 = rh.hit.u, b2 = rh.hit.v;
  // Recompute the point from barycentrics in double: more accurate than o + t d.
  out.point = (1 - b1 - b2) * p0 + b1 * p1 + b2 * p2;
  Eigen::Vector3d n = (p1 - p0).cross(p2 - p0);
  const double len = n.norm();
  n = len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d(-dir.normalized());
  // Surfaces are two-sided: the normal faces the side the ray came from.
  if (n.dot(dir) > 0) n = -n;
  out.normal = n;
  if (!mesh.uvs.empty()) {
    out.uv = static_cast<float>(1 - b1 - b2) * mesh.uvs[tri[0]] + static_cast<float>(b1) * mesh.uvs[tri[1]] +
             static_cast<float>(b2) * mesh.uvs[tri[2]];
  }
  return out;
}

void EmbreeScene::Occluded16(const float (*origins)[3], const float (*dirs)[3], const bool* active, int count,
                             bool* occluded) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(64) int valid[16];
  alignas(64) RTCRay16 rays;
  for (int k = 0; k < 16; ++k) {
    const bool on = k < count && active[k];
    valid[k] = on ? -1 : 0;
    rays.org_x[k] = on ? origins[k][0] : 0.f;
    rays.org_y[k] = on ? origins[k][1] : 0.f;
    rays.org_z[k] = on ? origins[k][2] : 0.f;
    rays.dir_x[k] = on ? dirs[k][0] : 0.f;
    rays.dir_y[k] = on ? dirs[k][1] : 0.f;
    rays.dir_z[k] = on ? dirs[k][2] : 1.f;
    rays.tnear[k] = 0.f;
    rays.tfar[k] = std::numeric_limits<float>::infinity();
    rays.time[k] = 0.f;
    rays.mask[k] = 0xFFFFFFFFu;
    rays.id[k] = static_cast<unsigned>(k);
    rays.flags[k] = 0;
  }
  rtcOccluded16(valid, impl_->scene, &context, &rays);
  for (int k = 0; k < count; ++k) occluded[k] = valid[k] && rays.tfar[k] < 0;  // Embree sets tfar = -inf on a hit
}

namespace {

// One packet of up to W rays from `origin` (lanes >= n are invalid).
template <int W, typename RayW, typename Occluded>
void OccludedPacket(RTCScene scene, const float* origin, const float (*dirs)[3], int n, std::uint8_t* occluded,
                    Occluded occluded_w) {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(64) int valid[W];
  alignas(64) RayW rays;
  for (int k = 0; k < W; ++k) {
    const bool on = k < n;
    valid[k] = on ? -1 : 0;
    rays.org_x[k] = origin[0];
    rays.org_y[k] = origin[1];
    rays.org_z[k] = origin[2];
    rays.dir_x[k] = on ? dirs[k][0] : 0.f;
    rays.dir_y[k] = on ? dirs[k][1] : 0.f;
    rays.dir_z[k] = on ? dirs[k][2] : 1.f;
    rays.tnear[k] = 0.f;
    rays.tfar[k] = std::numeric_limits<float>::infinity();
    rays.time[k] = 0.f;
    rays.mask[k] = 0xFFFFFFFFu;
    rays.id[k] = static_cast<unsigned>(k);
    rays.flags[k] = 0;
  }
  occluded_w(valid, scene, &context, &rays);
  for (int k = 0; k < n; ++k) occluded[k] = rays.tfar[k] < 0 ? 1 : 0;  // Embree sets tfar = -inf on a hit
}

}  // namespace

int EmbreeScene::PacketWidth() const { return impl_->packet_width; }

void EmbreeScene::OccludedFromPoint(const float* origin, const float (*dirs)[3], int n,
                                    std::uint8_t* occluded) const {
  const int w = impl_->packet_width;
  for (int start = 0; start < n; start += w) {
    const int lanes = std::min(w, n - start);
    if (w == 16)
      OccludedPacket<16, RTCRay16>(impl_->scene, origin, dirs + start, lanes, occluded + start, rtcOccluded16);
    else if (w == 8)
      OccludedPacket<8, RTCRay8>(impl_->scene, origin, dirs + start, lanes, occluded + start, rtcOccluded8);
    else
      OccludedPacket<4, RTCRay4>(impl_->scene, origin, dirs + start, lanes, occluded + start, rtcOccluded4);
  }
}

bool EmbreeScene::Occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRay ray;
  ray.org_x = static_cast<float>(origin.x());
  ray.org_y = static_cast<float>(origin.y());
  ray.org_z = static_cast<float>(origin.z());
  ray.dir_x = static_cast<float>(dir.x());
  ray.dir_y = static_cast<float>(dir.y());
  ray.dir_z = static_cast<float>(dir.z());
  ray.tnear = 0.f;
  ray.tfar = std::numeric_limits<float>::infinity();
  ray.time = 0.f;
  ray.mask = 0xFFFFFFFFu;
  ray.id = 0;
  ray.flags = 0;
  rtcOccluded1(impl_->scene, &context, &ray);
  return ray.tfar < 0;
}

Eigen::Vector3f EmbreeScene::AlbedoAt(const SurfaceHit& hit) const {
  const Albedo& albedo = meshes_[hit.surface].albedo;
  if (albedo.texture) return albedo.texture->Lookup(hit.uv.x(), hit.uv.y());
  return albedo.constant;
}

Eigen::Vector3d EmbreeScene::OffsetOrigin(const SurfaceHit& hit) const {
  // Float vertices: keep the offset well above float resolution at the point.
  const double scale = std::max(1.0, hit.point.cwiseAbs().maxCoeff());
  return hit.point + hit.normal * (2e-5 * scale);
}

}  // namespace umbra
