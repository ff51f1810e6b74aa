// The scene file: YAML -> umbra::Scene (estimator/scene.h), strictly checked.
//
// Every problem is a ConfigError whose message has the form
//   FILE:LINE: KEY: what is wrong
// with LINE 1-based and KEY a dotted path such as `camera.fx` or
// `surfaces[1].albedo`. Unknown keys are errors that list the allowed ones,
// missing required keys and wrong types are errors; a typo never falls back
// to a default. File names inside the scene (meshes, textures, the mask) are
// relative to the scene file's directory. The full schema, with defaults from
// the structs in estimator/scene.h:
//
//   camera:                       # required
//     width: 512                  # native pixels, required (also height, fx, fy, cx, cy)
//     height: 512
//     fx: 1200.0
//     fy: 1200.0
//     cx: 255.5
//     cy: 255.5
//     distortion: [k1, k2, p1, p2, k3]   # optional; 4, 5, 8, 12 or 14 numbers (OpenCV order)
//     # world-to-camera extrinsics, exactly one of:
//     rvec: [rx, ry, rz]          # OpenCV Rodrigues vector, with tvec: [tx, ty, tz]
//     # R: 3x3 (nested or 9 numbers, row-major) with t: [tx, ty, tz]
//     # camera_from_world: 4x4 (nested or 16 numbers, row-major), last row 0 0 0 1
//   model:                        # optional, every key optional
//     width: 128
//     height: 128
//     env: {height: 32, width: 64}
//     samples_per_pixel: 4
//     samples_per_texel: 16
//     bounces: 0
//     indirect_samples: 4
//     seed: 1
//     texel_threshold: 1.0e-3
//     mask: mask.png              # image resized (nearest) to model width x height; nonzero = use pixel
//   surfaces:                     # required, non-empty; each item has exactly one of mesh / plane
//     - mesh: bunny.ply           # .obj or .ply
//       name: bunny               # optional, defaults to the file stem ("plane" for planes)
//       transform: 4x4            # or any of translation / rotation / scale (not both forms):
//       translation: [0, 0, 0]
//       rotation: {axis: [0, 0, 1], degrees: 30}   # or a 3x3 rotation matrix
//       scale: 1.0                # or [sx, sy, sz]
//       albedo: 0.5               # number, [r, g, b] or {texture: file.png, encoding: srgb|linear}
//       observed: true            # false: pixels seeing it are dropped (it still casts shadows)
//     - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 20.0}   # size: number or [su, sv]
//       name: ground
//       albedo: 0.8
//       observed: true
//   regularization: {lambda_s: 1.0, lambda_r: 1.0e-2}
//   input: {encoding: srgb, gamma: 2.2, saturation: 0.99, mono: false}   # encoding: srgb|gamma|linear
//
// Meshes are placed by p_world = translation * rotation * scale * p_file (a
// negative determinant reverses the winding so that fronts stay fronts).
// Textures are 8- or 16-bit 1/3/4-channel images (alpha dropped), decoded
// from sRGB unless `encoding: linear`. The loader is thread-compatible.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "estimator/scene.h"
#include "io/config_error.h"

namespace umbra {

// Loads, validates (including Scene::Check) and returns the scene, with
// Scene::source = path and Scene::hash = HexDigest of FNV-1a 64 over
// kConventionsVersion (4 bytes, little endian), the scene file's bytes, then
// the bytes of every file it names in order of appearance. Throws ConfigError.
Scene LoadScene(const std::string& path);

// Empty when every surface of the scene has the same grey constant albedo
// (then *value, if given, is it); else the surfaces that break that, each as
// "NAME (a texture)", "NAME (colour)" or "NAME (0.6)" (the grey constants
// are all listed when they differ). An albedo estimate (`umbra albedo`, the
// daemon's refresh) scales the rows of a model built so: white (1), or one
// grey m with bounces, whose bounce light then comes from surroundings of
// albedo m.
std::vector<std::string> NonUniformAlbedoSurfaces(const Scene& scene, float* value = nullptr);

// The scene file followed by every file it names (meshes, textures, mask) in
// order of appearance, as paths resolved against the scene file's directory:
// what the hash covers and what a reload should watch. Loads the scene to
// find them, so it throws ConfigError like LoadScene.
std::vector<std::string> SceneInputFiles(const std::string& path);

}  // namespace umbra
