// Internal to the transport builder (estimator/transport*.cc): the sampling
// and texel geometry shared by the fast builder and the scalar reference
// builder, so that both draw exactly the same rays. Pure functions on plain
// data; thread-safe.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "estimator/embree_scene.h"
#include "estimator/equirect.h"
#include "estimator/random.h"
#include "estimator/scene.h"

namespace umbra::transport_detail {

// Stratified 2D points in [0,1)^2: a jittered grid when n is a perfect
// square, else Latin hypercube (n-rooks) with a random permutation.
void Stratified2D(int n, Random& rng, std::vector<std::array<double, 2>>* out);

struct SurfacePoint {
  Eigen::Vector3d origin;  // world, metres, offset off the surface
  Eigen::Vector3d normal;  // unit, facing the camera / incoming ray
  Eigen::Vector3f rho;     // per transport channel (channel 0 only when grey/mono)
  int texel_of_normal = -1;       // env texels holding +n and -n (Classify)
  int texel_of_antinormal = -1;
};

// The albedo the transport uses per channel: RGB, or grey (luminance for a
// mono camera) replicated.
Eigen::Vector3f ChannelAlbedo(const Eigen::Vector3f& rgb, int channels, bool mono);

// The albedo of the points a bounce reaches under Scene::bounce_albedo: the
// value of the model pixel a point projects to when the camera sees the
// point there (the eye ray through the projection meets it first, within
// 1e-3 of the distance, and the point faces the camera); else the mean of
// the known pixels whose centre ray meets the point's surface, or of all
// known pixels. Built once per transport; At is thread-safe.
class BounceAlbedoLookup {
 public:
  // `camera` at the model resolution; `map` passed Check.
  BounceAlbedoLookup(const EmbreeScene& embree, const CameraModel& camera, const PixelAlbedoMap& map);
  float At(const SurfaceHit& hit) const;
  // The answer for a point of `surface` the camera does not see there.
  float SurfaceMean(int surface) const { return surface_mean_[static_cast<size_t>(surface)]; }

 private:
  const EmbreeScene& embree_;
  CameraModel camera_;
  const PixelAlbedoMap& map_;
  Eigen::Vector3d eye_;
  std::vector<float> surface_mean_;
};

// `bounce`: when given, the point's albedo is its answer (grey) instead of
// the surface's.
SurfacePoint MakePoint(const EmbreeScene& embree, const EnvGrid& grid, const SurfaceHit& hit, int channels,
                       bool mono, const BounceAlbedoLookup* bounce = nullptr);

// Cosine-weighted direction about n (Malley's method), u1, u2 in [0, 1).
Eigen::Vector3d SampleCosine(const Eigen::Vector3d& n, double u1, double u2);

// Closed-form geometry of one texel: solid angle and W = integral of w dw,
// so that the unoccluded cosine integral is n.W when the texel lies entirely
// above the local horizon.
struct TexelGeometry {
  double t0, t1, p0, p1;  // theta and phi edges, radians
  double sin_t[2], cos_t[2], sin_p[2], cos_p[2];  // at the edges
  double phi_mid, sin_mid, cos_mid;  // mid azimuth of the texel, radians, and its sine and cosine
  double omega;           // steradians
  Eigen::Vector3d w_integral;
};

TexelGeometry MakeTexelGeometry(const EnvGrid& grid, int row, int col);

// sin d and cos d for |d| <= pi/4 by their Taylor series to d^17 / d^16
// (truncation below 3e-18): a few ulp of libm, several times cheaper.
inline void SinCosSmall(double d, double* sin_d, double* cos_d) {
  const double d2 = d * d;
  *sin_d = d * (1 + d2 * (-1.0 / 6 + d2 * (1.0 / 120 + d2 * (-1.0 / 5040 + d2 * (1.0 / 362880 +
           d2 * (-1.0 / 39916800 + d2 * (1.0 / 6227020800 + d2 * (-1.0 / 1307674368000 +
           d2 * (1.0 / 355687428096000)))))))));
  *cos_d = 1 + d2 * (-1.0 / 2 + d2 * (1.0 / 24 + d2 * (-1.0 / 720 + d2 * (1.0 / 40320 +
           d2 * (-1.0 / 3628800 + d2 * (1.0 / 479001600 + d2 * (-1.0 / 87178291200 +
           d2 * (1.0 / 20922789888000))))))));
}

// The direction of EnvGrid::DirectionUniform(row, col, a, b) without its
// trigonometry: the texel's edge cosines are reused and cos/sin phi come
// from the angle's offset to the texel's mid azimuth (|offset| <= pi/4 since
// the env is at least 4 texels wide). Equal to it to a few ulp in double,
// so the float ray and the weights match it up to float rounding.
inline Eigen::Vector3d TexelDirection(const TexelGeometry& g, double phi_step, double a, double b) {
  const double c0 = g.cos_t[0], c1 = g.cos_t[1];
  const double cos_theta = c0 + (c1 - c0) * a;
  const double sin_theta = std::sqrt(std::max(0.0, 1.0 - cos_theta * cos_theta));
  const double phi = g.p0 + phi_step * b;
  double sin_d, cos_d;
  SinCosSmall(phi - g.phi_mid, &sin_d, &cos_d);
  const double cos_phi = g.cos_mid * cos_d - g.sin_mid * sin_d;
  const double sin_phi = g.sin_mid * cos_d + g.cos_mid * sin_d;
  return {sin_theta * cos_phi, sin_theta * sin_phi, cos_theta};
}

enum class HorizonClass : std::uint8_t { kAbove, kBelow, kStraddle };

// Where the local horizon of normal n lies relative to the texel (entirely
// above, entirely below, or through it). `texel_of_n`, `texel_of_minus_n`:
// the texels holding +n and -n.
HorizonClass Classify(const TexelGeometry& g, int texel, const Eigen::Vector3d& n, int texel_of_n,
                      int texel_of_minus_n);

// Which footprint point sample s of a texel uses: cycles through the
// points, shifted per texel so that spt < spp still covers the footprint.
inline int PointIndex(int s, int texel, int point_count) { return (s + texel) % point_count; }

// The estimate of the integral over a texel of V max(0, n.w) dw from its
// samples' sums (see TraceTexel in transport_reference.cc for the estimator).
inline double TexelIntegral(HorizonClass c, const TexelGeometry& g, const Eigen::Vector3d& normal,
                            double visible_cos, double total_cos, int count) {
  switch (c) {
    case HorizonClass::kBelow: return 0;
    case HorizonClass::kAbove: return total_cos > 0 ? normal.dot(g.w_integral) * visible_cos / total_cos : 0;
    case HorizonClass::kStraddle: return count > 0 ? g.omega * visible_cos / count : 0;
  }
  return 0;
}

enum class PixelFate { kKept, kMasked, kMissed, kPartial, kUnobserved };

// A channel of the transport while it is built: [pixels x texels], one
// contiguous row per pixel (each pixel writes its own row).
using PixelRows = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// The pixel's footprint: its samples_per_pixel stratified sub-pixel points
// (`camera` at the model resolution), drawn from `rng` first. `points`
// receives the hits; the fate says whether the pixel is kept. Adds the
// primary rays to *rays.
PixelFate TraceFootprint(const EmbreeScene& embree, const CameraModel& camera, const EnvGrid& grid,
                         const Scene& scene, int channels, int pixel, Random& rng,
                         std::vector<std::array<double, 2>>* strata, std::vector<SurfacePoint>* points,
                         std::uint64_t* rays);

}  // namespace umbra::transport_detail
