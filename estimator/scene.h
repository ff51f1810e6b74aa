// The scene umbra models: a calibrated pinhole camera, Lambertian surfaces in
// the world frame, and the options of the model built from them. Plain data,
// no file parsing (io/scene_file.h fills it from YAML). Conventions:
// estimator/conventions.h.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace umbra {

// OpenCV pinhole camera, world-to-camera extrinsics.
struct CameraModel {
  int width = 0;   // native image width, pixels
  int height = 0;  // native image height, pixels
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels of the native resolution
  // OpenCV distortion k1 k2 p1 p2 [k3 [k4 k5 k6]]; empty = none. Frames are
  // undistorted (same K) before the model sees them.
  std::vector<double> distortion;
  // point_in_camera = camera_from_world_rotation * point_in_world + camera_from_world_translation
  Eigen::Matrix3d camera_from_world_rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d camera_from_world_translation = Eigen::Vector3d::Zero();

  // The same camera at another resolution covering the same field of view
  // (area downsampling): pixel edges map to pixel edges.
  CameraModel Rescaled(int new_width, int new_height) const;
  // Camera centre in world coordinates, metres.
  Eigen::Vector3d CenterInWorld() const;
  // Unit ray direction in world through (u, v) (pixel centres at integers).
  Eigen::Vector3d RayDirectionInWorld(double u, double v) const;
  // Projects a world point; returns false if it is behind the camera.
  bool Project(const Eigen::Vector3d& point_in_world, double* u, double* v) const;
  // Lists what is wrong (empty = fine).
  std::vector<std::string> Check() const;
};

// World-to-camera rotation of a camera at `eye` looking at `target`, with
// `up` (world) appearing upwards in the image (OpenCV axes: x right, y down,
// z forward). `up` must not be parallel to the viewing direction.
Eigen::Matrix3d CameraFromWorldLookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                      const Eigen::Vector3d& up);

// A pinhole camera (square pixels, principal point at the image centre, no
// distortion) at `eye` looking at `target`, with world +Z up in the image, or
// +Y when the view is within 8 degrees of vertical.
CameraModel MakeLookAtCamera(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int width, int height,
                             double focal_px);

// Linear RGB texture, row 0 at the top of the image (v = 1).
struct Texture {
  int width = 0;
  int height = 0;
  std::vector<Eigen::Vector3f> texels;  // width*height, row-major, linear albedo in [0,1]
  // Bilinear lookup with wrap-around at UV (conventions.h: v=0 is the bottom row).
  Eigen::Vector3f Lookup(float u, float v) const;
};

struct Albedo {
  Eigen::Vector3f constant{0.5f, 0.5f, 0.5f};  // linear RGB in [0, 1]
  std::shared_ptr<const Texture> texture;       // if set, overrides constant
  // True if every value it can return has r == g == b.
  bool IsGrey() const;
};

// A triangle mesh already transformed into the world frame.
struct Mesh {
  std::string name;                      // for messages ("bunny", "plane", file name)
  std::vector<Eigen::Vector3f> positions;  // world, metres
  std::vector<Eigen::Vector3i> triangles;  // indices into positions, counter-clockwise = front
  std::vector<Eigen::Vector2f> uvs;        // per vertex, or empty
  Albedo albedo;
  // false: pixels whose footprint sees this surface are dropped from the
  // solve (e.g. mask the object's own pixels); it still casts shadows.
  bool observed = true;
};

struct ModelOptions {
  int width = 128;   // model image width, pixels (frames area-averaged to it)
  int height = 128;  // model image height, pixels
  int env_height = 32;
  int env_width = 64;
  int samples_per_pixel = 4;   // stratified sub-pixel surface points, >= 1
  int samples_per_texel = 16;  // stratified jittered directions per texel and pixel, >= 1
  int bounces = 0;             // 0 = direct only; 1-3 interreflections
  int indirect_samples = 4;    // cosine-sampled continuation paths per sub-pixel point when bounces > 0
  std::uint64_t seed = 1;
  // Texels whose column norm is below texel_threshold * (largest column norm)
  // are left out of the model.
  double texel_threshold = 1e-3;
  // Model-resolution mask (row-major, width*height, nonzero = use) or empty.
  std::vector<std::uint8_t> mask;
  std::vector<std::string> Check() const;
};

struct Regularization {
  // Dimensionless, relative to mean(diag(A^T W A)) (docs/MODEL.md). The
  // defaults are the pair with the lowest error against the truth in the
  // solver report's lambda sweep on path-traced frames of the demo scene
  // (docs/BENCHMARKS.md, "Regularisation"); GCV is flat there.
  double lambda_s = 1.0;   // smoothness weight on D^T D
  double lambda_r = 1e-2;  // ridge weight on I
  std::vector<std::string> Check() const;
};

enum class Encoding { kSrgb, kGamma, kLinear };

struct InputOptions {
  Encoding encoding = Encoding::kSrgb;
  double gamma = 2.2;        // used when encoding == kGamma
  double saturation = 0.99;  // encoded value (fraction of full scale) at or above which a pixel is saturated
  bool mono = false;         // camera delivers one channel (luminance)
  std::vector<std::string> Check() const;
};

// A grey albedo as the camera sees it: one value per model-image pixel
// (row-major, the model's width x height), NaN where unknown. `umbra albedo
// --rebuilds` estimates one per pixel and rebuilds the transport with it as
// the albedo of the surfaces a bounce reaches (docs/ALBEDO.md).
struct PixelAlbedoMap {
  int width = 0, height = 0;
  std::vector<float> albedo;  // in [0, 1] or NaN
  std::vector<std::string> Check(int model_width, int model_height) const;
};

struct Scene {
  CameraModel camera;
  ModelOptions model;
  std::vector<Mesh> surfaces;
  Regularization regularization;
  InputOptions input;
  // Hash of the scene file and every file it names (io fills it), hex.
  std::string hash;
  std::string source;  // path of the scene file, for messages
  // Set only by code, never by a scene file. When set, the transport builder
  // takes the albedo of every surface point a bounce reaches from this map:
  // the value of the model pixel the point projects to, when the camera
  // sees the point there; else the mean of the known pixels on the point's
  // surface (of all known pixels when none of its surface is known). The
  // points the pixels see first keep their surface's albedo, so each row
  // stays a surface albedo times a transport whose bounce light comes from
  // surroundings of the mapped albedo. The path tracer refuses it.
  std::shared_ptr<const PixelAlbedoMap> bounce_albedo;
  // True if every surface albedo is grey (or the camera is mono): one transport channel suffices.
  bool NeedsOneChannel() const;
  std::vector<std::string> Check() const;
};

// A rectangular plane (two triangles) facing `normal`, with side lengths along
// its in-plane axes: the u axis is +X projected into the plane (or +Y when the
// normal is within 25 degrees of X), v = normal x u. UV (0,0) is the corner at
// centre - size_u/2 u - size_v/2 v; for normal +Z, u = +X and v = +Y.
Mesh MakePlane(const Eigen::Vector3d& center, const Eigen::Vector3d& normal, double size_u,
               double size_v, const Albedo& albedo, const std::string& name = "plane");
// UV sphere (for tests and occluders), outward normals.
Mesh MakeSphere(const Eigen::Vector3d& center, double radius, int rings, int segments,
                const Albedo& albedo, const std::string& name = "sphere");
// A capsule (cylinder with hemispherical caps, `height` overall) standing on
// z = ground_z at (x, y), outward winding: the walking occluder of rendered
// sequences and the near-field model's person (estimator/near_field.h).
Mesh MakeCapsule(double x, double y, double ground_z, double height, double radius, const Albedo& albedo,
                 const std::string& name = "walker");

}  // namespace umbra
