// An independent Monte Carlo path tracer: renders what the scene's camera
// sees under a distant environment light, for frames that were NOT made
// with the transport matrix (solving y = A x with the same A proves nothing).
// It shares the scene, the camera model and the Embree wrapper with
// estimator/transport.cc, but none of its integration code.
//
// Estimator, per native pixel (u, v) covering [u - 0.5, u + 0.5] x
// [v - 0.5, v + 0.5]: the mean over samples_per_pixel camera rays through
// stratified jittered positions of
//   - the env radiance if the ray escapes (background), else
//   - a path over Lambertian two-sided surfaces (f = rho / pi, the normal
//     facing the arriving ray): at every vertex next-event estimation with
//     one env sample and one cosine-weighted BSDF sample, combined by
//     multiple importance sampling (power heuristic); the BSDF sample also
//     continues the path. Surfaces emit nothing: light comes only from the env.
// max_bounces counts surface interactions after the first hit: 0 = direct
// light only, 1 = one interreflection, ... Russian roulette starts at
// interaction rr_start (survival probability = the largest throughput
// component, at least 0.05). The sub-pixel positions and the first vertex's
// env and BSDF samples are multi-jittered over the pixel's samples (the
// direct term, usually the largest, converges faster than 1/sqrt(spp));
// deeper vertices use independent random numbers.
//
// Distortion: if the camera has OpenCV distortion coefficients the ray of
// pixel (u, v) goes through the undistorted normalised point of (u, v), so
// the image is what the real distorted camera records (io/ undistorts such
// frames before the model sees them).
//
// Deterministic for a seed: every pixel draws from its own random stream
// seeded by (seed, pixel index), so the image is bitwise identical for any
// thread count. Thread-safety: RenderImage may be called concurrently.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/environment.h"
#include "estimator/progress.h"
#include "estimator/scene.h"

namespace umbra {

struct RenderOptions {
  int samples_per_pixel = 64;  // camera rays per native pixel, [1, 1048576]
  int max_bounces = 3;         // surface interactions after the first hit, [0, 64]; 0 = direct light only
  int rr_start = 2;            // Russian roulette from this interaction on (>= 0; 1 = from the first bounce)
  std::uint64_t seed = 1;      // any value
  // false: no next-event estimation; light is found only by cosine-sampled
  // rays that escape (with MIS weight 1). For comparisons only: it shows
  // what env importance sampling buys (PathTracer.ImportanceSamplingPaysOff).
  bool env_sampling = true;
  // Lists every violation (empty = fine).
  std::vector<std::string> Check() const;
};

struct RenderStats {
  std::uint64_t rays = 0;             // camera + shadow + continuation rays traced
  std::uint64_t samples = 0;          // camera samples taken (pixels * samples_per_pixel)
  std::uint64_t invalid_samples = 0;  // samples dropped because they were not finite (should stay 0)
  double seconds = 0;                 // wall time
  double RaysPerSecond() const { return seconds > 0 ? rays / seconds : 0; }
};

// Renders the scene's camera at its native resolution.
// Returns [camera.width * camera.height x 3], linear RGB in the env's radiance
// units, row index = v * width + u. `progress` counts pixels; `stats` may be
// null. A scene without surfaces renders the background. Throws
// std::invalid_argument if options or the camera fail Check(),
// std::runtime_error if Embree fails.
Eigen::MatrixXf RenderImage(const Scene& scene, const EnvironmentLight& env, const RenderOptions& options,
                            const ProgressCallback& progress = {}, RenderStats* stats = nullptr);

// Inverse of OpenCV's lens distortion for one pixel: the normalised,
// undistorted image point (x, y) (the camera ray is (x, y, 1)) whose
// projection with `camera`'s distortion lands on pixel (u, v). Fixed-point
// iteration as cv::undistortPoints (including the thin-prism and tilt terms
// of 12 and 14 coefficients); plain (u - cx) / fx, (v - cy) / fy without
// distortion.
Eigen::Vector2d UndistortPixel(const CameraModel& camera, double u, double v);

// OpenCV's forward model: a normalised undistorted point -> pixel (the
// projection cv::projectPoints applies after the pinhole division).
Eigen::Vector2d DistortNormalized(const CameraModel& camera, const Eigen::Vector2d& xy);

}  // namespace umbra
