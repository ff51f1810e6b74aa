#include "estimator/path_tracer.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/random.h"

namespace umbra {
namespace {

constexpr int kMaxSamplesPerPixel = 1 << 16;
constexpr int kMaxBounces = 64;
// Separates the renderer's random streams from other users of (seed, pixel).
constexpr std::uint64_t kRenderDomain = 0x52454E44ull;  // "REND"
// Each sample's path below the first vertex draws from its own stream, so a
// path that changes (say it now meets an occluder) leaves every other sample
// of the pixel unchanged: renders of two scenes with one seed differ only
// where light really changed (common random numbers).
constexpr std::uint64_t kPathDomain = 0x50415448ull;  // "PATH"

using Point2 = std::array<double, 2>;

// n stratified points in [0, 1)^2 in random order: multi-jittered sampling
// (Chiu, Shirley, Wang 1994) on an m x k grid, m k = n, m the largest divisor
// of n not above sqrt(n). The points are stratified in the m x k cells and,
// projected on either axis, in n strata; so integrands that vary mostly along
// one axis (a sky that depends on elevation, a cosine lobe) converge as well
// as with n 1D strata. Each point is uniform over the square on its own, so
// the estimate is unbiased.
void Stratified2D(int n, Random& rng, std::vector<Point2>* out) {
  int m = static_cast<int>(std::sqrt(static_cast<double>(n)));
  while (m > 1 && n % m != 0) --m;
  const int k = n / m;
  out->resize(n);
  // Canonical arrangement: cell (i, j) holds the point whose sub-column is j
  // and sub-row is i, so the n fine columns and rows are each used once.
  for (int j = 0; j < k; ++j)
    for (int i = 0; i < m; ++i)
      (*out)[j * m + i] = {(i + (j + rng.Uniform()) / k) / m, (j + (i + rng.Uniform()) / m) / k};
  // Shuffle the fine x offsets among the cells of each coarse column i and
  // the fine y offsets among the cells of each coarse row j: every point
  // stays in its cell and every fine column and row is still used once.
  for (int i = 0; i < m; ++i)
    for (int j = k - 1; j > 0; --j) std::swap((*out)[j * m + i][0], (*out)[rng.Below(j + 1) * m + i][0]);
  for (int j = 0; j < k; ++j)
    for (int i = m - 1; i > 0; --i) std::swap((*out)[j * m + i][1], (*out)[j * m + rng.Below(i + 1)][1]);
  // Random order, so that the strata of different dimensions pair up at random.
  for (int i = n - 1; i > 0; --i) std::swap((*out)[i], (*out)[rng.Below(i + 1)]);
}

// Orthonormal basis around a unit normal (Duff et al. 2017, "Building an
// Orthonormal Basis, Revisited").
void Basis(const Eigen::Vector3d& n, Eigen::Vector3d* t, Eigen::Vector3d* b) {
  const double sign = std::copysign(1.0, n.z());
  const double a = -1.0 / (sign + n.z());
  const double c = n.x() * n.y() * a;
  *t = Eigen::Vector3d(1.0 + sign * n.x() * n.x() * a, sign * c, -sign * n.x());
  *b = Eigen::Vector3d(c, sign + n.y() * n.y() * a, -n.y());
}

// Cosine-weighted hemisphere around n (Malley's method: uniform disk lifted
// to the hemisphere), pdf(w) = cos(theta) / pi.
Eigen::Vector3d SampleCosine(const Eigen::Vector3d& n, double u1, double u2) {
  const double r = std::sqrt(u1), phi = 2.0 * kPi * u2;
  const double x = r * std::cos(phi), y = r * std::sin(phi);
  const double z = std::sqrt(std::max(0.0, 1.0 - u1));
  Eigen::Vector3d t, b;
  Basis(n, &t, &b);
  return (x * t + y * b + z * n).normalized();
}

// Power heuristic with beta = 2 (Veach 1997, eq. 9.13) for one sample from
// each of two techniques: w_a = p_a^2 / (p_a^2 + p_b^2). 0 when both are 0.
double PowerHeuristic(double pdf_a, double pdf_b) {
  if (!(pdf_a > 0)) return 0;
  if (!(pdf_b > 0)) return 1;
  const double r = pdf_b / pdf_a;  // ratio form: no overflow for huge densities
  return 1.0 / (1.0 + r * r);
}

// All 14 OpenCV coefficients k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 tauX tauY (missing = 0).
std::array<double, 14> Coefficients(const CameraModel& camera) {
  std::array<double, 14> k{};
  for (size_t i = 0; i < camera.distortion.size() && i < k.size(); ++i) k[i] = camera.distortion[i];
  return k;
}

// OpenCV's tilted-sensor projection (computeTiltProjectionMatrix).
Eigen::Matrix3d TiltMatrix(double tau_x, double tau_y) {
  const double cx = std::cos(tau_x), sx = std::sin(tau_x), cy = std::cos(tau_y), sy = std::sin(tau_y);
  Eigen::Matrix3d rot_x, rot_y, proj_z;
  rot_x << 1, 0, 0, 0, cx, sx, 0, -sx, cx;
  rot_y << cy, 0, -sy, 0, 1, 0, sy, 0, cy;
  const Eigen::Matrix3d rot_xy = rot_y * rot_x;
  proj_z << rot_xy(2, 2), 0, -rot_xy(0, 2), 0, rot_xy(2, 2), -rot_xy(1, 2), 0, 0, 1;
  return proj_z * rot_xy;
}

bool HasDistortion(const CameraModel& camera) {
  return std::any_of(camera.distortion.begin(), camera.distortion.end(), [](double k) { return k != 0; });
}

}  // namespace

std::vector<std::string> RenderOptions::Check() const {
  std::vector<std::string> errors;
  if (samples_per_pixel < 1 || samples_per_pixel > kMaxSamplesPerPixel)
    errors.push_back("samples_per_pixel must be in [1, " + std::to_string(kMaxSamplesPerPixel) + "], got " +
                     std::to_string(samples_per_pixel));
  if (max_bounces < 0 || max_bounces > kMaxBounces)
    errors.push_back("max_bounces must be in [0, " + std::to_string(kMaxBounces) + "], got " +
                     std::to_string(max_bounces));
  if (rr_start < 0) errors.push_back("rr_start must be >= 0, got " + std::to_string(rr_start));
  return errors;
}

Eigen::Vector2d DistortNormalized(const CameraModel& camera, const Eigen::Vector2d& xy) {
  const std::array<double, 14> k = Coefficients(camera);
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
  const double radial = (1 + k[0] * r2 + k[1] * r4 + k[4] * r6) / (1 + k[5] * r2 + k[6] * r4 + k[7] * r6);
  double xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x) + k[8] * r2 + k[9] * r4;
  double yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y + k[10] * r2 + k[11] * r4;
  if (k[12] != 0 || k[13] != 0) {
    const Eigen::Vector3d tilted = TiltMatrix(k[12], k[13]) * Eigen::Vector3d(xd, yd, 1);
    const double inv = tilted.z() != 0 ? 1.0 / tilted.z() : 1.0;
    xd = tilted.x() * inv;
    yd = tilted.y() * inv;
  }
  return {camera.fx * xd + camera.cx, camera.fy * yd + camera.cy};
}

Eigen::Vector2d UndistortPixel(const CameraModel& camera, double u, double v) {
  double x = (u - camera.cx) / camera.fx, y = (v - camera.cy) / camera.fy;
  if (!HasDistortion(camera)) return {x, y};
  const std::array<double, 14> k = Coefficients(camera);
  if (k[12] != 0 || k[13] != 0) {
    const Eigen::Vector3d untilted = TiltMatrix(k[12], k[13]).inverse() * Eigen::Vector3d(x, y, 1);
    const double inv = untilted.z() != 0 ? 1.0 / untilted.z() : 1.0;
    x = untilted.x() * inv;
    y = untilted.y() * inv;
  }
  // Fixed point of x = (x_d - tangential(x)) / radial(x), as cv::undistortPoints,
  // started at the distorted point; stops when a step moves < 1e-14.
  const double x0 = x, y0 = y;
  for (int iteration = 0; iteration < 20; ++iteration) {
    const double r2 = x * x + y * y;
    const double inv_radial = (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2);
    if (!(inv_radial > 0)) return {x0, y0};  // outside the model's valid range (OpenCV does the same)
    const double dx = 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x) + k[8] * r2 + k[9] * r2 * r2;
    const double dy = k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y + k[10] * r2 + k[11] * r2 * r2;
    const double nx = (x0 - dx) * inv_radial, ny = (y0 - dy) * inv_radial;
    const double step = std::abs(nx - x) + std::abs(ny - y);
    x = nx;
    y = ny;
    if (step < 1e-14) break;
  }
  return {x, y};
}

Eigen::MatrixXf RenderImage(const Scene& scene, const EnvironmentLight& env, const RenderOptions& options,
                            const ProgressCallback& progress, RenderStats* stats) {
  auto join = [](const std::vector<std::string>& errors) {
    std::string s;
    for (const std::string& e : errors) s += (s.empty() ? "" : "; ") + e;
    return s;
  };
  if (const auto errors = options.Check(); !errors.empty())
    throw std::invalid_argument("render options: " + join(errors));
  const CameraModel& camera = scene.camera;
  if (const auto errors = camera.Check(); !errors.empty()) throw std::invalid_argument("camera: " + join(errors));
  // A stand-in for the surfaces' albedo that only the transport builder
  // knows how to use: rendering with it would not be the scene's image.
  if (scene.bounce_albedo)
    throw std::invalid_argument("scene '" + scene.source + "' carries a bounce albedo map: the path tracer renders "
                                "the surfaces' own albedo only");

  const auto start = std::chrono::steady_clock::now();
  const EmbreeScene embree(scene.surfaces);
  const int width = camera.width, height = camera.height, spp = options.samples_per_pixel;
  const Eigen::Matrix3d world_from_camera = camera.camera_from_world_rotation.transpose();
  const Eigen::Vector3d eye = camera.CenterInWorld();
  Eigen::MatrixXf image(static_cast<Eigen::Index>(width) * height, 3);
  std::atomic<std::uint64_t> total_rays{0}, total_invalid{0};
  Progress report(static_cast<std::uint64_t>(width) * height, progress);

  tbb::parallel_for(tbb::blocked_range<int>(0, height, 1), [&](const tbb::blocked_range<int>& rows) {
    std::vector<Point2> pixel_jitter, light_first, bsdf_first;
    for (int v = rows.begin(); v < rows.end(); ++v) {
      std::uint64_t rays = 0, invalid = 0;
      for (int u = 0; u < width; ++u) {
        const int pixel = v * width + u;
        Random rng(options.seed, static_cast<std::uint64_t>(pixel), kRenderDomain);
        // The first vertex's light and BSDF samples are stratified over the
        // pixel's samples like the sub-pixel positions: direct light, the
        // largest term, then converges faster than 1/sqrt(spp).
        Stratified2D(spp, rng, &pixel_jitter);
        Stratified2D(spp, rng, &light_first);
        Stratified2D(spp, rng, &bsdf_first);
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        for (int s = 0; s < spp; ++s) {
          Random path_rng(options.seed, static_cast<std::uint64_t>(pixel) * kMaxSamplesPerPixel + s, kPathDomain);
          // Pixel (u, v) covers [u - 0.5, u + 0.5] x [v - 0.5, v + 0.5].
          const double pu = u - 0.5 + pixel_jitter[s][0], pv = v - 0.5 + pixel_jitter[s][1];
          const Eigen::Vector2d xy = UndistortPixel(camera, pu, pv);
          const Eigen::Vector3d dir = (world_from_camera * Eigen::Vector3d(xy.x(), xy.y(), 1.0)).normalized();
          Eigen::Vector3d radiance = Eigen::Vector3d::Zero();
          SurfaceHit hit = embree.Intersect(eye, dir);
          ++rays;
          if (!hit.hit) {
            radiance = env.Radiance(dir).cast<double>();  // background: no light sampling, no MIS
          } else {
            Eigen::Vector3d throughput = Eigen::Vector3d::Ones();  // product of f cos / pdf so far
            for (int depth = 0;; ++depth) {
              const Eigen::Vector3d albedo = embree.AlbedoAt(hit).cast<double>();
              if (!(albedo.maxCoeff() > 0)) break;
              const Eigen::Vector3d& normal = hit.normal;  // faces the arriving ray: two-sided surfaces
              const Eigen::Vector3d origin = embree.OffsetOrigin(hit);

              // Next-event estimation: one env sample, weighted against the
              // BSDF technique. Contribution f L cos / pdf_env * w_env with
              // f = rho / pi, w_env = pdf_env^2 / (pdf_env^2 + pdf_bsdf^2),
              // pdf_bsdf = cos / pi.
              const Point2 ul = depth == 0 ? light_first[s] : Point2{path_rng.Uniform(), path_rng.Uniform()};
              const EnvSample light = options.env_sampling ? env.Sample(ul[0], ul[1]) : EnvSample{};
              const double cos_light = normal.dot(light.dir);
              if (options.env_sampling && light.pdf > 0 && cos_light > 0 && light.radiance.maxCoeff() > 0) {
                ++rays;
                if (!embree.Occluded(origin, light.dir)) {
                  const double weight = PowerHeuristic(light.pdf, cos_light / kPi);
                  radiance += throughput.cwiseProduct(albedo / kPi).cwiseProduct(light.radiance.cast<double>()) *
                              (cos_light * weight / light.pdf);
                }
              }

              // BSDF sample (cosine-weighted): f cos / pdf_bsdf = rho. If it
              // escapes it is the other MIS technique for the env; if it hits
              // a surface it continues the path.
              const Point2 ub = depth == 0 ? bsdf_first[s] : Point2{path_rng.Uniform(), path_rng.Uniform()};
              const Eigen::Vector3d next_dir = SampleCosine(normal, ub[0], ub[1]);
              const double cos_next = normal.dot(next_dir);
              if (!(cos_next > 0)) break;
              ++rays;
              const SurfaceHit next = embree.Intersect(origin, next_dir);
              if (!next.hit) {
                const double weight = options.env_sampling ? PowerHeuristic(cos_next / kPi, env.Pdf(next_dir)) : 1.0;
                radiance += throughput.cwiseProduct(albedo).cwiseProduct(env.Radiance(next_dir).cast<double>()) *
                            weight;
                break;
              }
              if (depth >= options.max_bounces) break;  // interreflections beyond the budget are dropped
              throughput = throughput.cwiseProduct(albedo);
              // Russian roulette (unbiased: survivors are divided by the
              // survival probability q = max throughput, at least 0.05).
              if (depth + 1 >= options.rr_start) {
                const double q = std::clamp(throughput.maxCoeff(), 0.05, 1.0);
                if (q < 1.0) {
                  if (path_rng.Uniform() >= q) break;
                  throughput /= q;
                }
              }
              hit = next;
            }
          }
          if (radiance.allFinite()) {
            sum += radiance;
          } else {
            ++invalid;  // never expected; keeps a NaN from reaching the image
          }
        }
        image.row(pixel) = (sum / spp).cast<float>().transpose();
      }
      total_rays += rays;
      total_invalid += invalid;
      report.Add(width);
    }
  });
  report.Finish();
  if (stats) {
    stats->rays = total_rays.load();
    stats->samples = static_cast<std::uint64_t>(width) * height * spp;
    stats->invalid_samples = total_invalid.load();
    stats->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return image;
}

}  // namespace umbra
