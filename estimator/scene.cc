#include "estimator/scene.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>

#include "estimator/conventions.h"
#include "estimator/limits.h"

namespace umbra {

CameraModel CameraModel::Rescaled(int new_width, int new_height) const {
  CameraModel out = *this;
  const double sx = static_cast<double>(new_width) / width;
  const double sy = static_cast<double>(new_height) / height;
  out.width = new_width;
  out.height = new_height;
  out.fx = fx * sx;
  out.fy = fy * sy;
  // Pixel centres are at integers, so the left edge of the image is at -0.5:
  // u' + 0.5 = (u + 0.5) * s.
  out.cx = (cx + 0.5) * sx - 0.5;
  out.cy = (cy + 0.5) * sy - 0.5;
  out.distortion.clear();  // frames are undistorted before downsampling
  return out;
}

Eigen::Vector3d CameraModel::CenterInWorld() const {
  return -camera_from_world_rotation.transpose() * camera_from_world_translation;
}

Eigen::Vector3d CameraModel::RayDirectionInWorld(double u, double v) const {
  const Eigen::Vector3d dir_in_camera((u - cx) / fx, (v - cy) / fy, 1.0);
  return (camera_from_world_rotation.transpose() * dir_in_camera).normalized();
}

bool CameraModel::Project(const Eigen::Vector3d& point_in_world, double* u, double* v) const {
  const Eigen::Vector3d p = camera_from_world_rotation * point_in_world + camera_from_world_translation;
  if (p.z() <= 0) return false;
  *u = fx * p.x() / p.z() + cx;
  *v = fy * p.y() / p.z() + cy;
  return true;
}

std::vector<std::string> CameraModel::Check() const {
  std::vector<std::string> errors;
  if (width <= 0 || height <= 0) errors.push_back("camera width and height must be positive");
  if (!(fx > 0) || !(fy > 0)) errors.push_back("camera fx and fy must be positive");
  if (!std::isfinite(cx) || !std::isfinite(cy)) errors.push_back("camera cx and cy must be finite");
  const Eigen::Matrix3d rtr = camera_from_world_rotation.transpose() * camera_from_world_rotation;
  if (!camera_from_world_rotation.allFinite() ||
      (rtr - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 ||
      camera_from_world_rotation.determinant() < 0)
    errors.push_back("camera rotation is not a proper rotation matrix (R^T R = I, det = +1)");
  if (!camera_from_world_translation.allFinite()) errors.push_back("camera translation must be finite");
  const size_t nd = distortion.size();
  if (nd != 0 && nd != 4 && nd != 5 && nd != 8 && nd != 12 && nd != 14)
    errors.push_back("camera distortion must have 4, 5, 8, 12 or 14 coefficients (OpenCV order)");
  // Bounds (estimator/limits.h): values no camera has, which would otherwise
  // give rays Embree's float arithmetic cannot trace or garbage undistortion.
  if (width > limits::kMaxCameraSidePx || height > limits::kMaxCameraSidePx)
    errors.push_back("camera width and height must be at most " + std::to_string(limits::kMaxCameraSidePx));
  if (!(fx < limits::kMaxFocalPx) || !(fy < limits::kMaxFocalPx))
    errors.push_back("camera fx and fy must be below 1e6 px");
  const double max_offset = limits::kMaxPrincipalPointOffsetImages;
  if (!(std::abs(cx - width / 2.0) <= max_offset * width) || !(std::abs(cy - height / 2.0) <= max_offset * height))
    errors.push_back("camera cx and cy must lie within 4 image widths (heights) of the image centre");
  for (double k : distortion)
    if (!(std::abs(k) <= limits::kMaxDistortionCoefficient)) {
      errors.push_back("camera distortion coefficients must be finite and at most 100 in magnitude");
      break;
    }
  if (camera_from_world_rotation.allFinite() && camera_from_world_translation.allFinite() &&
      !(CenterInWorld().cwiseAbs().maxCoeff() <= limits::kMaxSceneCoordinateM))
    errors.push_back("camera centre must lie within 1e5 m of the origin in each coordinate (float rays)");
  return errors;
}

Eigen::Matrix3d CameraFromWorldLookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                      const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  return r;
}

CameraModel MakeLookAtCamera(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int width, int height,
                             double focal_px) {
  CameraModel cam;
  cam.width = width;
  cam.height = height;
  cam.fx = cam.fy = focal_px;
  cam.cx = (width - 1) / 2.0;
  cam.cy = (height - 1) / 2.0;
  const Eigen::Vector3d forward = (target - eye).normalized();
  const Eigen::Vector3d up = std::abs(forward.z()) > 0.99 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitZ();
  cam.camera_from_world_rotation = CameraFromWorldLookAt(eye, target, up);
  cam.camera_from_world_translation = -cam.camera_from_world_rotation * eye;
  return cam;
}

Eigen::Vector3f Texture::Lookup(float u, float v) const {
  if (width <= 0 || height <= 0) return Eigen::Vector3f::Zero();
  // u wraps (seams of closed meshes); v clamps, so that v = 1 is the top row.
  u -= std::floor(u);
  v = std::clamp(v, 0.0f, 1.0f);
  // Texel centres at (col + 0.5)/width; row 0 at the top (v = 1).
  const float x = u * width - 0.5f;
  const float y = (1.0f - v) * height - 0.5f;
  const int x0 = static_cast<int>(std::floor(x));
  const int y0 = static_cast<int>(std::floor(y));
  const float fx = x - x0, fy = y - y0;
  auto at = [&](int xi, int yi) -> const Eigen::Vector3f& {
    xi = ((xi % width) + width) % width;
    yi = std::clamp(yi, 0, height - 1);
    return texels[static_cast<size_t>(yi) * width + xi];
  };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) +
         fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
}

bool Albedo::IsGrey() const {
  auto grey = [](const Eigen::Vector3f& c) {
    return std::abs(c.x() - c.y()) < 1e-6f && std::abs(c.y() - c.z()) < 1e-6f;
  };
  if (!texture) return grey(constant);
  return std::all_of(texture->texels.begin(), texture->texels.end(), grey);
}

std::vector<std::string> ModelOptions::Check() const {
  std::vector<std::string> errors;
  if (width <= 0 || height <= 0) errors.push_back("model width and height must be positive");
  if (env_height < 2 || env_width < 4) errors.push_back("model env must be at least 2 x 4 texels");
  if (env_height > limits::kMaxEnvHeight || env_width > limits::kMaxEnvWidth)
    errors.push_back("model env must be at most 1024 x 2048 texels (height x width)");
  if (width > limits::kMaxCameraSidePx || height > limits::kMaxCameraSidePx)
    errors.push_back("model width and height must be at most " + std::to_string(limits::kMaxCameraSidePx));
  // The dense transport A has one float per (pixel, texel): bound it before a build allocates it.
  if (width > 0 && height > 0 && env_height > 0 && env_width > 0 &&
      static_cast<std::int64_t>(width) * height * env_height * env_width > limits::kMaxTransportEntries)
    errors.push_back("model width x height x env texels must be at most 2^31 (the transport matrix would need "
                     "more than 8 GiB per channel)");
  if (samples_per_pixel < 1 || samples_per_pixel > 16) errors.push_back("model samples_per_pixel must be in [1, 16]");
  if (samples_per_texel < 1) errors.push_back("model samples_per_texel must be >= 1");
  if (bounces < 0 || bounces > 3) errors.push_back("model bounces must be 0, 1, 2 or 3");
  if (indirect_samples < 1) errors.push_back("model indirect_samples must be >= 1");
  if (!(texel_threshold >= 0 && texel_threshold < 1))
    errors.push_back("model texel_threshold must be in [0, 1)");
  if (!mask.empty() && mask.size() != static_cast<size_t>(width) * height)
    errors.push_back("model mask must have width x height entries");
  return errors;
}

std::vector<std::string> Regularization::Check() const {
  std::vector<std::string> errors;
  if (!(lambda_s >= 0) || !std::isfinite(lambda_s)) errors.push_back("regularization lambda_s must be finite and >= 0");
  if (!(lambda_r >= 0) || !std::isfinite(lambda_r)) errors.push_back("regularization lambda_r must be finite and >= 0");
  if (lambda_s == 0 && lambda_r == 0)
    errors.push_back("regularization lambda_s and lambda_r are both 0: the system is singular wherever A is");
  return errors;
}

std::vector<std::string> InputOptions::Check() const {
  std::vector<std::string> errors;
  if (encoding == Encoding::kGamma && !(gamma > 0.1 && gamma < 10))
    errors.push_back("input gamma must be in (0.1, 10)");
  if (!(saturation > 0 && saturation <= 1)) errors.push_back("input saturation must be in (0, 1]");
  return errors;
}

bool Scene::NeedsOneChannel() const {
  if (input.mono) return true;
  return std::all_of(surfaces.begin(), surfaces.end(), [](const Mesh& m) { return m.albedo.IsGrey(); });
}

std::vector<std::string> Scene::Check() const {
  std::vector<std::string> errors = camera.Check();
  auto append = [&](std::vector<std::string> more) { errors.insert(errors.end(), more.begin(), more.end()); };
  append(model.Check());
  append(regularization.Check());
  append(input.Check());
  if (surfaces.empty()) errors.push_back("scene has no surfaces");
  for (const Mesh& m : surfaces) {
    if (m.triangles.empty()) errors.push_back("surface '" + m.name + "' has no triangles");
    for (const Eigen::Vector3i& t : m.triangles)
      if (t.minCoeff() < 0 || t.maxCoeff() >= static_cast<int>(m.positions.size())) {
        errors.push_back("surface '" + m.name + "' has a triangle index out of range");
        break;
      }
    if (!m.uvs.empty() && m.uvs.size() != m.positions.size())
      errors.push_back("surface '" + m.name + "' has a UV count different from its vertex count");
    if (m.albedo.texture && m.uvs.empty())
      errors.push_back("surface '" + m.name + "' has an albedo texture but no UVs");
    const Eigen::Vector3f& c = m.albedo.constant;
    // Written so that NaN fails (comparisons with NaN are false).
    if (!((c.array() >= 0.0f).all() && (c.array() <= 1.0f).all()))
      errors.push_back("surface '" + m.name + "' albedo must be in [0, 1]");
    if (const auto& tex = m.albedo.texture) {
      if (tex->width <= 0 || tex->height <= 0 || tex->texels.size() != static_cast<size_t>(tex->width) * tex->height)
        errors.push_back("surface '" + m.name + "' albedo texture has a size different from width x height");
      else if (!std::all_of(tex->texels.begin(), tex->texels.end(), [](const Eigen::Vector3f& t) {
                 return (t.array() >= 0.0f).all() && (t.array() <= 1.0f).all();
               }))
        errors.push_back("surface '" + m.name + "' albedo texture has values outside [0, 1]");
    }
    for (const Eigen::Vector3f& p : m.positions)
      if (!p.allFinite()) {
        errors.push_back("surface '" + m.name + "' has a non-finite vertex");
        break;
      } else if (!(p.cwiseAbs().maxCoeff() <= limits::kMaxSceneCoordinateM)) {
        errors.push_back("surface '" + m.name +
                         "' extends beyond 1e5 m from the origin (placement, size or mesh extent; float rays)");
        break;
      }
  }
  if (bounce_albedo) append(bounce_albedo->Check(model.width, model.height));
  return errors;
}

std::vector<std::string> PixelAlbedoMap::Check(int model_width, int model_height) const {
  std::vector<std::string> errors;
  if (width != model_width || height != model_height ||
      albedo.size() != static_cast<size_t>(width) * static_cast<size_t>(height)) {
    errors.push_back("bounce albedo map is " + std::to_string(width) + "x" + std::to_string(height) + " with " +
                     std::to_string(albedo.size()) + " values, the model image " + std::to_string(model_width) + "x" +
                     std::to_string(model_height));
    return errors;
  }
  // NaN = unknown; a known value must lie in [0, 1].
  if (std::any_of(albedo.begin(), albedo.end(), [](float a) { return !std::isnan(a) && !(a >= 0.0f && a <= 1.0f); }))
    errors.push_back("bounce albedo map has values outside [0, 1]");
  if (std::all_of(albedo.begin(), albedo.end(), [](float a) { return std::isnan(a); }))
    errors.push_back("bounce albedo map has no known pixel");
  return errors;
}

Mesh MakePlane(const Eigen::Vector3d& center, const Eigen::Vector3d& normal, double size_u,
               double size_v, const Albedo& albedo, const std::string& name) {
  const Eigen::Vector3d n = normal.normalized();
  Eigen::Vector3d helper = Eigen::Vector3d::UnitX();
  if (std::abs(n.dot(helper)) > std::cos(25.0 * kPi / 180.0)) helper = Eigen::Vector3d::UnitY();
  const Eigen::Vector3d u = (helper - n * n.dot(helper)).normalized();
  const Eigen::Vector3d v = n.cross(u);
  Mesh mesh;
  mesh.name = name;
  mesh.albedo = albedo;
  const double hu = 0.5 * size_u, hv = 0.5 * size_v;
  const Eigen::Vector3d corners[4] = {center - hu * u - hv * v, center + hu * u - hv * v,
                                      center + hu * u + hv * v, center - hu * u + hv * v};
  const Eigen::Vector2f uvs[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (int k = 0; k < 4; ++k) {
    mesh.positions.push_back(corners[k].cast<float>());
    mesh.uvs.push_back(uvs[k]);
  }
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  return mesh;
}

Mesh MakeSphere(const Eigen::Vector3d& center, double radius, int rings, int segments,
                const Albedo& albedo, const std::string& name) {
  Mesh mesh;
  mesh.name = name;
  mesh.albedo = albedo;
  rings = std::max(rings, 2);
  segments = std::max(segments, 3);
  for (int i = 0; i <= rings; ++i) {
    const double theta = kPi * i / rings;
    for (int j = 0; j <= segments; ++j) {
      const double phi = 2 * kPi * j / segments;
      const Eigen::Vector3d d(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta));
      mesh.positions.push_back((center + radius * d).cast<float>());
      mesh.uvs.push_back(Eigen::Vector2f(static_cast<float>(j) / segments, 1.0f - static_cast<float>(i) / rings));
    }
  }
  const int stride = segments + 1;
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const int a = i * stride + j, b = a + 1, c = a + stride, d = c + 1;
      // Counter-clockwise seen from outside.
      if (i != 0) mesh.triangles.push_back({a, c, b});
      if (i != rings - 1) mesh.triangles.push_back({b, c, d});
    }
  return mesh;
}

Mesh MakeCapsule(double x, double y, double ground_z, double height, double radius, const Albedo& albedo,
                 const std::string& name) {
  constexpr int kSegments = 24, kCapRings = 6;
  const double top_centre = ground_z + height - radius, bottom_centre = ground_z + radius;
  // Profile from the top pole down: (z, ring radius); the poles are separate vertices.
  std::vector<std::pair<double, double>> rings;
  for (int k = 1; k <= kCapRings; ++k) {
    const double a = k * kPi / 2 / kCapRings;
    rings.push_back({top_centre + radius * std::cos(a), radius * std::sin(a)});
  }
  for (int k = kCapRings; k >= 1; --k) {
    const double a = k * kPi / 2 / kCapRings;
    rings.push_back({bottom_centre - radius * std::cos(a), radius * std::sin(a)});
  }
  Mesh mesh;
  mesh.name = name;
  mesh.albedo = albedo;
  mesh.positions.push_back(Eigen::Vector3f(x, y, ground_z + height));  // 0: top pole
  for (const auto& [z, r] : rings)
    for (int j = 0; j < kSegments; ++j) {
      const double phi = 2 * kPi * j / kSegments;
      mesh.positions.push_back(Eigen::Vector3f(x + r * std::cos(phi), y + r * std::sin(phi), z));
    }
  const int bottom = static_cast<int>(mesh.positions.size());
  mesh.positions.push_back(Eigen::Vector3f(x, y, ground_z));
  auto at = [&](int ring, int j) { return 1 + ring * kSegments + (j % kSegments); };
  const int n = static_cast<int>(rings.size());
  for (int j = 0; j < kSegments; ++j) {
    mesh.triangles.push_back({0, at(0, j), at(0, j + 1)});
    for (int i = 0; i + 1 < n; ++i) {
      mesh.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      mesh.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
    mesh.triangles.push_back({at(n - 1, j), bottom, at(n - 1, j + 1)});
  }
  return mesh;
}

}  // namespace umbra
