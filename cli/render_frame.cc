#include "cli/render_frame.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include <opencv2/core.hpp>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "cli/progress_printer.h"
#include "daemon/logging.h"
#include "daemon/outputs.h"
#include "io/model_images.h"
#include "estimator/conventions.h"
#include "io/atomic_file.h"
#include "io/image_codec.h"
#include "io/image_io.h"

namespace umbra {

namespace fs = std::filesystem;

namespace {

std::shared_ptr<spdlog::logger> Log() { return spdlog::get("cli"); }

// Encoded values in [0, 1] on the 2^8 - 1 grid -> 8-bit RGB PNG (OpenCV BGR), atomically.
// encoded: [width*height x C], C = 1 (grey PNG) or 3 (RGB, stored BGR).
void WriteEncodedPng8(const std::string& path, const Eigen::MatrixXf& encoded, int width, int height) {
  const int channels = static_cast<int>(encoded.cols());
  cv::Mat png(height, width, channels == 1 ? CV_8UC1 : CV_8UC3);
  for (int v = 0; v < height; ++v) {
    std::uint8_t* row = png.ptr<std::uint8_t>(v);
    for (int u = 0; u < width; ++u)
      for (int c = 0; c < channels; ++c)
        row[u * channels + (channels == 1 ? 0 : 2 - c)] = static_cast<std::uint8_t>(
            std::lround(255.0 * std::clamp(encoded(static_cast<Eigen::Index>(v) * width + u, c), 0.0f, 1.0f)));
  }
  const std::vector<std::uint8_t> bytes = EncodePng(png, path);
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

}  // namespace

std::string JoinProblems(const std::vector<std::string>& problems) {
  std::string s;
  for (const std::string& p : problems) s += (s.empty() ? "" : "; ") + p;
  return s;
}

EnvImage ReadHdriClamped(const std::string& path, HdriClampCounts* counts) {
  EnvImage hdri = ReadExr(path);
  HdriClampCounts n;
  for (float& value : hdri.data) {
    if (!std::isfinite(value)) {
      ++n.non_finite;
      value = 0;
    } else if (value < 0) {
      ++n.negatives;
      n.min_value = std::min(n.min_value, value);
      value = 0;
    }
  }
  if (n.negatives > 0 || n.non_finite > 0)
    Log()->info("'{}': {} negative (min {:.4g}) and {} non-finite values set to 0", path, n.negatives, n.min_value,
                n.non_finite);
  if (counts) *counts = n;
  return hdri;
}

RenderedFrame RenderSensorFrame(const Scene& scene, const EnvironmentLight& env, const RenderOptions& render,
                                const SensorOptions& sensor, const ProgressCallback& progress) {
  RenderedFrame out;
  out.linear = RenderImage(scene, env, render, progress, &out.stats);
  if (out.stats.invalid_samples > 0)
    Log()->warn("{} of {} samples were not finite and were dropped", out.stats.invalid_samples, out.stats.samples);
  out.frame = ApplySensorFor(scene, out.linear, sensor);
  return out;
}

Eigen::MatrixXf ApplySensorFor(const Scene& scene, const Eigen::MatrixXf& linear, const SensorOptions& sensor) {
  if (scene.input.mono) {
    // A monochrome camera: one channel of Rec.709 luminance goes through the sensor (estimator/conventions.h: no
    // colour when the camera is mono).
    const Eigen::MatrixXf grey = linear * Eigen::Vector3d(kLuminanceR, kLuminanceG, kLuminanceB).cast<float>();
    return ApplySensor(grey, scene.camera.width, scene.camera.height, scene.camera, sensor);
  }
  return ApplySensor(linear, scene.camera.width, scene.camera.height, scene.camera, sensor);
}

FrameSettings BasicFrameSettings(const Scene& scene, const std::string& scene_path, const std::string& env_path,
                                 const EnvImage& hdri, long clamped, double rotation_deg,
                                 const std::string& occluder, const RenderOptions& render,
                                 const SensorOptions& sensor, const RenderStats& stats) {
  const std::string encoding = sensor.bits == 0 ? "linear float" : (sensor.srgb ? "srgb" : "linear");
  FrameSettings settings{
      {"renderer", "umbra path tracer (estimator/path_tracer.cc): env importance sampling + cosine BSDF "
                   "sampling, power-heuristic MIS"},
      {"conventions_version", std::to_string(kConventionsVersion)},
      {"scene", scene_path},
      {"scene_hash", scene.hash},
      {"width", std::to_string(scene.camera.width)},
      {"height", std::to_string(scene.camera.height)},
      {"env", env_path},
      {"env_size", fmt::format("{}x{}", hdri.height, hdri.width)},
      {"env_values_clamped", std::to_string(clamped)},
      {"env_lookup", "bilinear"},
      {"rotation_deg", fmt::format("{}", rotation_deg)},
      {"occluder", occluder},
      {"samples_per_pixel", std::to_string(render.samples_per_pixel)},
      {"max_bounces", std::to_string(render.max_bounces)},
      {"rr_start", std::to_string(render.rr_start)},
      {"seed", std::to_string(render.seed)},
      {"exposure", fmt::format("{}", sensor.exposure)},
      {"photons_per_unit", fmt::format("{}", sensor.photons_per_unit)},
      {"read_noise", fmt::format("{}", sensor.read_noise)},
      {"vignetting", fmt::format("{}", sensor.vignetting)},
      {"saturation", fmt::format("{}", sensor.saturation)},
      {"bits", std::to_string(sensor.bits)},
      {"encoding", encoding},
      {"rays", std::to_string(stats.rays)},
      {"render_seconds", fmt::format("{:.3f}", stats.seconds)},
  };
  // The sensor's defects, only when there are any (older frames carry none).
  if (sensor.prnu > 0 || sensor.hot_pixels > 0) {
    settings.push_back({"prnu", fmt::format("{}", sensor.prnu)});
    settings.push_back({"hot_pixels", std::to_string(sensor.hot_pixels)});
    settings.push_back({"hot_pixel_level", fmt::format("{}", sensor.hot_pixel_level)});
    settings.push_back({"pattern_seed", std::to_string(sensor.pattern_seed)});
  }
  if (sensor.flicker_depth > 0) {
    settings.push_back({"flicker_depth", fmt::format("{}", sensor.flicker_depth)});
    settings.push_back({"flicker_hz", fmt::format("{}", sensor.flicker_hz)});
    settings.push_back({"exposure_time_s", fmt::format("{}", sensor.exposure_time_s)});
    settings.push_back({"time_s", fmt::format("{}", sensor.time_s)});
  }
  return settings;
}

void WriteRenderedFrame(const std::string& path, const Eigen::MatrixXf& frame, const CameraModel& camera,
                        int bits, const FrameSettings& settings, bool sidecar) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".exr") {
    std::map<std::string, std::string> attributes(settings.begin(), settings.end());
    attributes["kind"] = "rendered frame";
    WriteFrameExr(path, frame, camera.width, camera.height, static_cast<int>(frame.cols()), {}, attributes);
    return;
  }
  if (bits == 8)
    WriteEncodedPng8(path, frame, camera.width, camera.height);
  else  // 12 or 16 bits: values on the 2^bits - 1 grid, stored scaled to the full 16-bit range
    WriteFramePng16(path, frame, camera.width, camera.height, static_cast<int>(frame.cols()), Encoding::kLinear);
  if (!sidecar) return;
  std::string yaml = "# Settings of " + fs::path(path).filename().string() + ", written by `umbra render`.\n";
  for (const auto& [key, value] : settings) {
    const bool number = !value.empty() && value.find_first_not_of("0123456789.+-e") == std::string::npos &&
                        key != "scene_hash";
    yaml += key + ": " + (number ? value : JsonString(value)) + "\n";
  }
  WriteFileAtomically(path + ".yaml", yaml.data(), yaml.size());
}

void UseScaledCamera(int width, const std::string& scene_path, Scene* scene) {
  if (width == 0) return;
  const CameraModel& c = scene->camera;
  const int height = static_cast<int>(std::lround(static_cast<double>(width) * c.height / c.width));
  if (width < 0 || height < 1 || width > 65536)
    throw std::invalid_argument(fmt::format("--width {}: must be a positive pixel count for the {}x{} camera of '{}'",
                                            width, c.width, c.height, scene_path));
  Log()->info("rendering at {}x{} instead of the scene camera's {}x{} (intrinsics rescaled)", width, height, c.width,
              c.height);
  scene->camera = c.Rescaled(width, height);
}

void CheckRenderSettings(const RenderOptions& render, const SensorOptions& sensor, double rotate_deg) {
  std::vector<std::string> problems = render.Check();
  for (const std::string& p : sensor.Check()) problems.push_back(p);
  if (!std::isfinite(rotate_deg)) problems.push_back("--rotate must be finite");
  if (!problems.empty()) throw std::invalid_argument("bad render settings: " + JoinProblems(problems));
}

void UseSceneEncoding(const Scene& scene, const std::string& scene_path, SensorOptions* sensor) {
  if (sensor->bits == 0) return;
  if (scene.input.encoding == Encoding::kGamma)
    throw std::invalid_argument("scene '" + scene_path +
                                "' reads frames with a power gamma, which the sensor model does not write: "
                                "set input.encoding to srgb or linear, or write linear EXR frames");
  sensor->srgb = scene.input.encoding == Encoding::kSrgb;
}

}  // namespace umbra
