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
// The fixed pattern's streams, apart from the per-frame noise.
constexpr std::uint64_t kPrnuDomain = 0x50524E55ull;  // "PRNU"
constexpr std::uint64_t kHotDomain = 0x484F54ull;     // "HOT"
constexpr double kTwoPi = 6.283185307179586;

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
  if (!(prnu >= 0 && prnu <= 0.5)) errors.push_back("prnu must be in [0, 0.5], got " + Num(prnu));
  if (hot_pixels < 0) errors.push_back("hot_pixels must be >= 0, got " + std::to_string(hot_pixels));
  if (!(hot_pixel_level >= 0) || !std::isfinite(hot_pixel_level))
    errors.push_back("hot_pixel_level must be finite and >= 0, got " + Num(hot_pixel_level));
  if (!(flicker_depth >= 0 && flicker_depth < 1)) errors.push_back("flicker_depth must be in [0, 1), got " + Num(flicker_depth));
  if (!(flicker_hz > 0) || !std::isfinite(flicker_hz))
    errors.push_back("flicker_hz must be finite and > 0, got " + Num(flicker_hz));
  if (!std::isfinite(time_s)) errors.push_back("time_s must be finite, got " + Num(time_s));
  if (!(exposure_time_s >= 0) || !std::isfinite(exposure_time_s))
    errors.push_back("exposure_time_s must be finite and >= 0, got " + Num(exposure_time_s));
  return errors;
}

double FlickerFactor(const SensorOptions& options) {
  const double m = options.flicker_depth;
  if (m == 0) return 1.0;
  const double w = kTwoPi * options.flicker_hz, t = options.time_s, duration = options.exposure_time_s;
  // Below a millionth of a period the average is the instantaneous value to ~1e-6 (and the quotient would cancel).
  if (w * duration < 1e-6 * kTwoPi) return 1.0 + m * std::sin(w * t);
  return 1.0 + m * (std::cos(w * t) - std::cos(w * (t + duration))) / (w * duration);
}

Eigen::VectorXf FixedPatternGain(int pixels, const SensorOptions& options) {
  Eigen::VectorXf gain = Eigen::VectorXf::Ones(std::max(0, pixels));
  if (options.prnu <= 0) return gain;
  for (int p = 0; p < pixels; ++p) {
    Random rng(options.pattern_seed, static_cast<std::uint64_t>(p), kPrnuDomain);
    gain[p] = static_cast<float>(std::max(0.0, 1.0 + options.prnu * rng.Gaussian()));
  }
  return gain;
}

std::vector<int> HotPixelIndices(int pixels, const SensorOptions& options) {
  const int count = std::min(std::max(0, options.hot_pixels), std::max(0, pixels));
  if (count == 0) return {};
  // Partial Fisher-Yates: the first `count` entries of a seeded shuffle.
  std::vector<int> order(static_cast<size_t>(pixels));
  for (int p = 0; p < pixels; ++p) order[static_cast<size_t>(p)] = p;
  Random rng(options.pattern_seed, 0, kHotDomain);
  for (int i = 0; i < count; ++i) std::swap(order[static_cast<size_t>(i)], order[static_cast<size_t>(i + rng.Below(pixels - i))]);
  order.resize(static_cast<size_t>(count));
  std::sort(order.begin(), order.end());
  return order;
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

  if (options.hot_pixels > width * height)
    throw std::invalid_argument("ApplySensor: " + std::to_string(options.hot_pixels) + " hot pixels in an image of " +
                                std::to_string(width * height) + " pixels");

  const Eigen::Index channels = linear.cols();
  const double levels = options.bits > 0 ? std::ldexp(1.0, options.bits) - 1.0 : 0.0;
  const double flicker = FlickerFactor(options);
  const Eigen::VectorXf pattern_gain = FixedPatternGain(width * height, options);
  std::vector<std::uint8_t> hot(static_cast<size_t>(width) * height, 0);
  for (int p : HotPixelIndices(width * height, options)) hot[static_cast<size_t>(p)] = 1;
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
          s *= flicker * pattern_gain[pixel];
          if (hot[static_cast<size_t>(pixel)]) s += options.hot_pixel_level;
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
