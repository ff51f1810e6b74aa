// The albedo evaluation scene (scenes/eval/albedo) made small for tests: a
// 64x64 camera at the demo's pose, a 32x32 model with a 16x32 env, the
// bunny at 0.6 on a 1.6 m ground with the patched, striped albedo texture
// (`white`: albedo 1 on both instead). Used by albedo_cli_test and
// albedo_refresh_test.
#pragma once

#include <filesystem>
#include <string>

namespace umbra::testing {

inline std::string SmallAlbedoScene(const std::filesystem::path& bunny, const std::filesystem::path& texture,
                                    bool white) {
  const std::string bunny_albedo = white ? "1" : "0.6";
  const std::string ground_albedo = white ? "1" : "{texture: " + texture.string() + ", encoding: linear}";
  return "camera:\n  width: 64\n  height: 64\n  fx: 175.0\n  fy: 175.0\n  cx: 31.5\n  cy: 31.5\n"
         "  R: [[1.0, 0.0, 0.0], [0.0, -0.64278761, -0.766044443], [0.0, 0.766044443, -0.64278761]]\n"
         "  t: [0.0, 0.068944, 1.257850885]\n"
         "model:\n  width: 32\n  height: 32\n  env: {height: 16, width: 32}\n  samples_per_pixel: 4\n"
         "  samples_per_texel: 8\n  bounces: 0\n  seed: 1\n"
         "surfaces:\n  - mesh: " + bunny.string() + "\n    name: bunny\n    albedo: " + bunny_albedo + "\n"
         "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 1.6}\n    name: ground\n    albedo: " +
         ground_albedo + "\n"
         "regularization: {lambda_s: 1.0, lambda_r: 1.0e-2}\n"
         "input: {encoding: linear, mono: true}\n";
}

}  // namespace umbra::testing
