#include "estimator/sensor.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/random.h"

namespace umbra {
namespace {

// Separates the sensor's random streams from the renderer's.
constexpr std::uint64_t kSensorDomain = 0x53454E53ull;  // "SENS"

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

}  // namespace

double LinearToSrgbCurve(double v) {
  v = std::clamp(v, 0.0, 1.0);
  return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055;
}

std::vector<std::string> SensorOptions::Check() const {
  std::vector<std::string> errors;
  if (!(exposure > 0) || !std::isfinite(exposure)) errors.push_back("exposure must be finite and > 0, got " + Num(exposure));
  if (!(photons_per_unit >= 0) || !std::isfinite(photons_per_unit))
    errors.push_back("photons_per_unit must be finite and >= 0 (0 = no shot noise), got " + Num(photons_per_unit));
  if (!(read_noise >= 0) || !std::isfinite(read_noise))
    errors.push_back("read_noise must be finite and >= 0, got " + Num(read_noise));
  if (!(vignetting >= 0 && vignetting <= 1)) errors.push_back("vignetting must be in [0, 1], got " + Num(vignetting));
  if (!(saturation > 0)) errors.push_back("saturation must be > 0, got " + Num(saturation));
  if (bits != 0 && bits != 8 && bits != 12 && bits != 16)
    errors.push_back("bits must be 8, 12, 16 or 0 (float), got " + std::to_string(bits));
  return errors;
}

Eigen::MatrixXf ApplySensor(const Eigen::MatrixXf& linear, int width, int height, const CameraModel& camera,
                            const SensorOptions& options) {
  if (const auto errors = options.Check(); !errors.empty()) {
    std::string s;
    for (const std::string& e : errors) s += (s.empty() ? "" : "; ") + e;
    throw std::invalid_argument("sensor options: " + s);
  }
  if (width <= 0 || height <= 0 || linear.rows() != static_cast<Eigen::Index>(width) * height || linear.cols() < 1)
    throw std::invalid_argument("ApplySensor: image is " + std::to_string(linear.rows()) + " x " +
                                std::to_string(linear.cols()) + " values, expected " + std::to_string(width) + "*" +
                                std::to_string(height) + " rows and at least one channel");
  if (camera.width != width || camera.height != height)
    throw std::invalid_argument("ApplySensor: image is " + std::to_string(width) + "x" + std::to_string(height) +
                                " but the camera is " + std::to_string(camera.width) + "x" +
                                std::to_string(camera.height));
  if (options.vignetting > 0 && !(camera.fx > 0 && camera.fy > 0))
    throw std::invalid_argument("ApplySensor: vignetting needs positive camera fx and fy");

  const Eigen::Index channels = linear.cols();
  const double levels = options.bits > 0 ? std::ldexp(1.0, options.bits) - 1.0 : 0.0;
  Eigen::MatrixXf out(linear.rows(), channels);
  tbb::parallel_for(tbb::blocked_range<int>(0, height), [&](const tbb::blocked_range<int>& rows) {
    for (int v = rows.begin(); v < rows.end(); ++v) {
      for (int u = 0; u < width; ++u) {
        const Eigen::Index pixel = static_cast<Eigen::Index>(v) * width + u;
        Random rng(options.seed, static_cast<std::uint64_t>(pixel), kSensorDomain);
        double gain = options.exposure;
        if (options.vignetting > 0) {
          // cos^2(alpha) = 1 / (1 + x^2 + y^2) for the pinhole ray (x, y, 1).
          const double x = (u - camera.cx) / camera.fx, y = (v - camera.cy) / camera.fy;
          const double cos2 = 1.0 / (1.0 + x * x + y * y);
          gain *= (1.0 - options.vignetting) + options.vignetting * cos2 * cos2;
        }
        for (Eigen::Index c = 0; c < channels; ++c) {
          const float in = linear(pixel, c);
          double s = std::isfinite(in) ? std::max(0.0, static_cast<double>(in)) * gain : 0.0;
          if (options.photons_per_unit > 0) s = rng.Poisson(s * options.photons_per_unit) / options.photons_per_unit;
          if (options.read_noise > 0) s += options.read_noise * rng.Gaussian();
          s = std::clamp(s, 0.0, options.saturation);
          if (options.bits > 0) {
            const double e = options.srgb ? LinearToSrgbCurve(std::min(s, 1.0)) : std::min(s, 1.0);
            s = std::round(e * levels) / levels;
          }
          out(pixel, c) = static_cast<float>(s);
        }
      }
    }
  });
  return out;
}

}  // namespace umbra
