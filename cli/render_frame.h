// One frame of `umbra render`: the independent path tracer
// (estimator/path_tracer.h) followed by the sensor model
// (estimator/sensor.h), written as a linear EXR or an encoded PNG with its
// settings. Shared by the single-frame command and sequences
// (cli/sequence.h), which call it once per frame.
#pragma once

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "estimator/conventions.h"
#include "estimator/environment.h"
#include "estimator/path_tracer.h"
#include "estimator/scene.h"
#include "estimator/sensor.h"
#include "io/exr_io.h"

namespace umbra {

// Settings as ordered (key, value) pairs: EXR header attributes or the PNG's YAML sidecar.
using FrameSettings = std::vector<std::pair<std::string, std::string>>;

struct HdriClampCounts {
  long negatives = 0;   // values < 0 set to 0
  long non_finite = 0;  // NaN / Inf set to 0
  float min_value = 0;  // most negative value seen
};

// ReadExr with negative and non-finite values set to 0 (logged when any).
EnvImage ReadHdriClamped(const std::string& path, HdriClampCounts* counts);

// Multiplies the HDRI pixels whose direction, after rotating the HDRI by
// rotation_deg about +Z, satisfies `inside(azimuth_rad in [0, 2pi), elevation_rad)`
// by `transmission`. Returns the number of pixels changed.
template <typename Inside>
long DarkenHdri(EnvImage* hdri, double rotation_deg, double transmission, Inside inside);

struct RenderedFrame {
  Eigen::MatrixXf linear;  // [w*h x 3] renderer output, radiance units
  Eigen::MatrixXf frame;   // [w*h x C] after the sensor: encoded on the 2^bits - 1 grid, or linear (bits 0);
                           // C = 1 (Rec.709 luminance) for a scene with input.mono, else 3
  RenderStats stats;
};

// Renders and applies the sensor (the sensor's seed is taken as given).
RenderedFrame RenderSensorFrame(const Scene& scene, const EnvironmentLight& env, const RenderOptions& render,
                                const SensorOptions& sensor, const ProgressCallback& progress);
// The sensor alone on a rendered linear image ([w*h x 3]): Rec.709 luminance first for a mono camera.
Eigen::MatrixXf ApplySensorFor(const Scene& scene, const Eigen::MatrixXf& linear, const SensorOptions& sensor);

// The settings every rendered frame records (renderer, scene, env, sensor, stats).
FrameSettings BasicFrameSettings(const Scene& scene, const std::string& scene_path, const std::string& env_path,
                                 const EnvImage& hdri, long clamped, double rotation_deg,
                                 const std::string& occluder, const RenderOptions& render,
                                 const SensorOptions& sensor, const RenderStats& stats);

// Writes `frame` (sensor output) to `path`: .exr with the settings as
// attributes (bits must be 0), else a PNG (8 bits: 8-bit RGB; 12/16 bits:
// 16-bit RGB) plus, when `sidecar`, PATH.yaml holding the settings. Atomic.
void WriteRenderedFrame(const std::string& path, const Eigen::MatrixXf& frame, const CameraModel& camera,
                        int bits, const FrameSettings& settings, bool sidecar);

// "a; b; c".
std::string JoinProblems(const std::vector<std::string>& problems);

// Every bad render, sensor or rotation setting at once, before any file is
// read: throws std::invalid_argument listing them.
void CheckRenderSettings(const RenderOptions& render, const SensorOptions& sensor, double rotate_deg);

// Encoded (PNG) frames are written in the scene's own input encoding, so
// that umbra diff reads them back correctly: sets sensor->srgb from it, and
// throws std::invalid_argument naming the scene if it reads a power gamma
// (which the sensor model does not write). Float frames (bits 0) need nothing.
// --width W: replaces scene->camera by the same camera sampled W pixels
// across (height, focal lengths and centre rescaled, distortion kept). 0
// leaves it unchanged; throws std::invalid_argument naming the scene if W is
// negative or the height would round to less than one pixel.
void UseScaledCamera(int width, const std::string& scene_path, Scene* scene);
void UseSceneEncoding(const Scene& scene, const std::string& scene_path, SensorOptions* sensor);

template <typename Inside>
long DarkenHdri(EnvImage* hdri, double rotation_deg, double transmission, Inside inside) {
  long covered = 0;
  for (int r = 0; r < hdri->height; ++r) {
    const double elevation = kPi / 2 - kPi * (r + 0.5) / hdri->height;
    for (int c = 0; c < hdri->width; ++c) {
      double azimuth = std::fmod(2 * kPi * (c + 0.5) / hdri->width + rotation_deg * kPi / 180, 2 * kPi);
      if (azimuth < 0) azimuth += 2 * kPi;
      if (!inside(azimuth, elevation)) continue;
      for (int ch = 0; ch < hdri->channels; ++ch) hdri->at(r, c, ch) *= static_cast<float>(transmission);
      ++covered;
    }
  }
  return covered;
}

}  // namespace umbra
