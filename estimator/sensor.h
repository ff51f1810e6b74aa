// A camera sensor applied to a rendered linear image (estimator/path_tracer.h):
// exposure, lens vignetting, photon shot noise, read noise, saturation,
// then optional sRGB encoding and quantisation. Pure compute; deterministic
// for a seed (each pixel draws from its own random stream), whatever the
// thread count. Thread-safe.
//
// Per pixel and channel, in order:
//   s = linear * exposure * vignetting(u, v)            image units, 1 = full scale
//   s = s * flicker(t) * prnu_gain(u, v)                 light flicker; fixed per-pixel gain
//   s = s + hot_pixel_level                              at the hot pixels only (dark current)
//   s = Poisson(s * photons_per_unit) / photons_per_unit  if photons_per_unit > 0
//   s = s + read_noise * N(0, 1)                         if read_noise > 0
//   s = clamp(s, 0, saturation)                          the sensor clips at both ends
// then, for an integer output (bits 8, 12 or 16), with full scale = 1 and
// n = 2^bits - 1:
//   e = srgb ? sRGB(min(s, 1)) : min(s, 1);   out = round(e * n) / n
// or, for bits = 0, out = s (linear float, srgb ignored).
// Vignetting: (1 - V) + V cos^4(alpha), alpha the angle between the pixel's
// pinhole ray ((u - cx) / fx, (v - cy) / fy, 1) and the optical axis: the
// natural cos^4 fall-off at V = 1, none at V = 0.
//
// Fixed pattern (the same sensor in every frame; its own seed, pattern_seed,
// so that the per-frame noise seed does not move it): prnu_gain = max(0, 1 +
// prnu N(0, 1)) per pixel, shared by its channels; hot_pixels distinct
// positions drawn uniformly (HotPixelIndices), each with hot_pixel_level of
// extra dark signal in every channel. Light flicker: the scene is multiplied
// by 1 + m sin(2 pi f tau) at time tau (m = flicker_depth, f = flicker_hz:
// lamps on 50 Hz mains flicker at 100 Hz), averaged over the exposure
// [time_s, time_s + exposure_time_s] (FlickerFactor). All off by default:
// then the output is bit-identical to a sensor without them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/scene.h"

namespace umbra {

struct SensorOptions {
  double exposure = 1.0;          // scale from rendered radiance to image units, > 0
  double photons_per_unit = 0;    // mean photon count of a pixel at value 1; 0 = no shot noise; else > 0
  double read_noise = 0;          // Gaussian sigma in image units (full scale = 1), >= 0
  double vignetting = 0;          // cos^4 strength, [0, 1]
  double saturation = 1.0;        // clip level in image units, > 0 (integer outputs also clip at full scale 1)
  int bits = 16;                  // 8, 12 or 16: quantised encoded values; 0 = linear float
  bool srgb = true;               // apply the sRGB curve before quantising (integer outputs only)
  std::uint64_t seed = 1;         // noise seed
  double prnu = 0;                // relative sigma of the fixed per-pixel gain, [0, 0.5]
  int hot_pixels = 0;             // number of hot pixels, >= 0 (at most the pixel count)
  double hot_pixel_level = 0.25;  // their extra dark level, image units, finite and >= 0
  std::uint64_t pattern_seed = 1; // seed of the fixed pattern (PRNU, hot pixel positions)
  double flicker_depth = 0;       // m, [0, 1); 0 = steady light
  double flicker_hz = 100;        // f, finite and > 0
  double time_s = 0;              // start of this frame's exposure, seconds, finite
  double exposure_time_s = 0;     // exposure duration, seconds, finite and >= 0 (0 = instantaneous)
  // Lists every violation (empty = fine).
  std::vector<std::string> Check() const;
};

// linear: [width*height x channels] (any channel count), row index = v * width + u.
// camera: its width/height must be width/height (intrinsics for vignetting).
// Returns the same shape: encoded values in [0, 1] on the 2^bits - 1 grid,
// or linear floats for bits = 0. Non-finite inputs are treated as 0. Throws
// std::invalid_argument on bad options or mismatched sizes.
Eigen::MatrixXf ApplySensor(const Eigen::MatrixXf& linear, int width, int height, const CameraModel& camera,
                            const SensorOptions& options);

// The flicker multiplier of a frame: 1 + m sin(2 pi f t) for an instantaneous
// exposure, else its mean over [t, t + T]:
// 1 + m (cos(2 pi f t) - cos(2 pi f (t + T))) / (2 pi f T). 1 when m = 0.
double FlickerFactor(const SensorOptions& options);
// The fixed per-pixel gain for an image of `pixels` pixels ([pixels], all 1
// when prnu = 0). Deterministic for pattern_seed.
Eigen::VectorXf FixedPatternGain(int pixels, const SensorOptions& options);
// The hot pixels' indices (v * width + u), sorted ascending, min(hot_pixels,
// pixels) of them. Deterministic for pattern_seed.
std::vector<int> HotPixelIndices(int pixels, const SensorOptions& options);

// The sRGB transfer curve (IEC 61966-2-1), linear [0, 1] -> encoded [0, 1].
double LinearToSrgbCurve(double linear);

}  // namespace umbra
