#include "estimator/transport_geometry.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "estimator/conventions.h"

namespace umbra::transport_detail {
namespace {

// Range of f(t) = P sin t + Q cos t + R over an interval shorter than pi,
// given sin and cos at its ends: the endpoints, plus the one stationary
// point (value R +- sqrt(P^2 + Q^2)) if f' = P cos t - Q sin t changes sign.
void SinusoidRange(double P, double Q, double R, double s0, double c0, double s1, double c1, double* lo,
                   double* hi) {
  const double f0 = P * s0 + Q * c0 + R, f1 = P * s1 + Q * c1 + R;
  *lo = std::min(f0, f1);
  *hi = std::max(f0, f1);
  const double d0 = P * c0 - Q * s0, d1 = P * c1 - Q * s1;
  const double amplitude = std::sqrt(P * P + Q * Q);
  if (d0 > 0 && d1 < 0) *hi = R + amplitude;
  if (d0 < 0 && d1 > 0) *lo = R - amplitude;
}


}  // namespace

// Stratified 2D points in [0,1)^2: a jittered grid when n is a perfect
// square, else Latin hypercube (n-rooks) with a random permutation.
void Stratified2D(int n, Random& rng, std::vector<std::array<double, 2>>* out) {
  out->resize(n);
  const int g = static_cast<int>(std::lround(std::sqrt(static_cast<double>(n))));
  if (g * g == n) {
    for (int i = 0; i < g; ++i)
      for (int j = 0; j < g; ++j) (*out)[i * g + j] = {(i + rng.Uniform()) / g, (j + rng.Uniform()) / g};
    return;
  }
  std::vector<int> perm(n);
  std::iota(perm.begin(), perm.end(), 0);
  for (int i = n - 1; i > 0; --i) std::swap(perm[i], perm[rng.Below(i + 1)]);
  for (int i = 0; i < n; ++i) (*out)[i] = {(i + rng.Uniform()) / n, (perm[i] + rng.Uniform()) / n};
}


Eigen::Vector3f ChannelAlbedo(const Eigen::Vector3f& rgb, int channels, bool mono) {
  if (channels == 3) return rgb;
  // Rec. 709 luminance: a mono camera sees the luminance of the scene.
  const float grey = mono ? umbra::Luminance(rgb.x(), rgb.y(), rgb.z()) : rgb.x();
  return Eigen::Vector3f::Constant(grey);
}

// Cosine-weighted direction about n (Malley's method).
Eigen::Vector3d SampleCosine(const Eigen::Vector3d& n, double u1, double u2) {
  const double r = std::sqrt(u1), phi = 2 * kPi * u2;
  const double x = r * std::cos(phi), y = r * std::sin(phi), z = std::sqrt(std::max(0.0, 1 - u1));
  const Eigen::Vector3d helper = std::abs(n.x()) > 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d t = n.cross(helper).normalized();
  const Eigen::Vector3d b = n.cross(t);
  return x * t + y * b + z * n;
}

// With theta in [t0, t1], phi in [p0, p1]:
//   W = ( T (sin p1 - sin p0), T (cos p0 - cos p1), (sin^2 t1 - sin^2 t0)/2 (p1 - p0) ),
//   T = [t/2 - sin(2t)/4] from t0 to t1.

TexelGeometry MakeTexelGeometry(const EnvGrid& grid, int row, int col) {
  TexelGeometry g;
  g.t0 = grid.ThetaEdge(row);
  g.t1 = grid.ThetaEdge(row + 1);
  g.p0 = grid.PhiEdge(col);
  g.p1 = grid.PhiEdge(col + 1);
  g.omega = grid.SolidAngle(row);
  g.phi_mid = 0.5 * (g.p0 + g.p1);
  g.sin_mid = std::sin(g.phi_mid);
  g.cos_mid = std::cos(g.phi_mid);
  const double t[2] = {g.t0, g.t1}, p[2] = {g.p0, g.p1};
  for (int e = 0; e < 2; ++e) {
    g.sin_t[e] = std::sin(t[e]);
    g.cos_t[e] = std::cos(t[e]);
    g.sin_p[e] = std::sin(p[e]);
    g.cos_p[e] = std::cos(p[e]);
  }
  const double T = (g.t1 / 2 - std::sin(2 * g.t1) / 4) - (g.t0 / 2 - std::sin(2 * g.t0) / 4);
  g.w_integral = {T * (g.sin_p[1] - g.sin_p[0]), T * (g.cos_p[0] - g.cos_p[1]),
                  0.5 * (g.sin_t[1] * g.sin_t[1] - g.sin_t[0] * g.sin_t[0]) * (g.p1 - g.p0)};
  return g;
}

// Where the local horizon of normal n lies relative to the texel: n.w is
// smooth on the sphere with its only extremes at w = +-n, so its range over
// the texel is its range over the four boundary arcs unless the texel holds
// +-n (`texel_of_n`, `texel_of_minus_n`).
HorizonClass Classify(const TexelGeometry& g, int texel, const Eigen::Vector3d& n, int texel_of_n,
                      int texel_of_minus_n) {
  double lo = INFINITY, hi = -INFINITY, a, b;
  for (int e = 0; e < 2; ++e) {  // parallels: sin t (nx cos p + ny sin p) + nz cos t, over p
    SinusoidRange(g.sin_t[e] * n.y(), g.sin_t[e] * n.x(), n.z() * g.cos_t[e], g.sin_p[0], g.cos_p[0], g.sin_p[1],
                  g.cos_p[1], &a, &b);
    lo = std::min(lo, a);
    hi = std::max(hi, b);
  }
  for (int e = 0; e < 2; ++e) {  // meridians: (nx cos p + ny sin p) sin t + nz cos t, over t
    SinusoidRange(n.x() * g.cos_p[e] + n.y() * g.sin_p[e], n.z(), 0.0, g.sin_t[0], g.cos_t[0], g.sin_t[1],
                  g.cos_t[1], &a, &b);
    lo = std::min(lo, a);
    hi = std::max(hi, b);
  }
  if (texel == texel_of_n) hi = 1;
  if (texel == texel_of_minus_n) lo = -1;
  if (lo > 0) return HorizonClass::kAbove;
  if (hi <= 0) return HorizonClass::kBelow;
  return HorizonClass::kStraddle;
}

BounceAlbedoLookup::BounceAlbedoLookup(const EmbreeScene& embree, const CameraModel& camera,
                                       const PixelAlbedoMap& map)
    : embree_(embree), camera_(camera), map_(map), eye_(camera.CenterInWorld()) {
  const size_t surfaces = embree.meshes().size();
  std::vector<double> sum(surfaces, 0.0);
  std::vector<int> count(surfaces, 0);
  double all_sum = 0;
  int all_count = 0;
  for (int v = 0; v < map.height; ++v)
    for (int u = 0; u < map.width; ++u) {
      const float a = map.albedo[static_cast<size_t>(v) * map.width + u];
      if (std::isnan(a)) continue;
      all_sum += a;
      ++all_count;
      const SurfaceHit hit = embree.Intersect(eye_, camera.RayDirectionInWorld(u, v));
      if (!hit.hit) continue;
      sum[static_cast<size_t>(hit.surface)] += a;
      ++count[static_cast<size_t>(hit.surface)];
    }
  const float all_mean = all_count > 0 ? static_cast<float>(all_sum / all_count) : 0.5f;
  surface_mean_.resize(surfaces);
  for (size_t s = 0; s < surfaces; ++s)
    surface_mean_[s] = count[s] > 0 ? static_cast<float>(sum[s] / count[s]) : all_mean;
}

float BounceAlbedoLookup::At(const SurfaceHit& hit) const {
  const float fallback = surface_mean_[static_cast<size_t>(hit.surface)];
  const Eigen::Vector3d to_eye = eye_ - hit.point;
  const double distance = to_eye.norm();
  if (!(distance > 0) || hit.normal.dot(to_eye) <= 0) return fallback;  // faces away (normal faces the ray)
  double u, v;
  if (!camera_.Project(hit.point, &u, &v)) return fallback;
  const long col = std::lround(u), row = std::lround(v);
  if (col < 0 || row < 0 || col >= map_.width || row >= map_.height) return fallback;
  const float a = map_.albedo[static_cast<size_t>(row) * map_.width + static_cast<size_t>(col)];
  if (std::isnan(a)) return fallback;
  // Seen there only if the eye ray towards the point meets it first.
  const SurfaceHit first = embree_.Intersect(eye_, -to_eye / distance);
  if (!first.hit || first.surface != hit.surface || std::abs(first.distance - distance) > 1e-3 * distance)
    return fallback;
  return a;
}

SurfacePoint MakePoint(const EmbreeScene& embree, const EnvGrid& grid, const SurfaceHit& hit, int channels,
                       bool mono, const BounceAlbedoLookup* bounce) {
  const Eigen::Vector3f rho =
      bounce ? Eigen::Vector3f::Constant(bounce->At(hit)) : ChannelAlbedo(embree.AlbedoAt(hit), channels, mono);
  SurfacePoint p{embree.OffsetOrigin(hit), hit.normal, rho};
  int r, c;
  grid.TexelOf(hit.normal, &r, &c);
  p.texel_of_normal = grid.Index(r, c);
  grid.TexelOf(-hit.normal, &r, &c);
  p.texel_of_antinormal = grid.Index(r, c);
  return p;
}

PixelFate TraceFootprint(const EmbreeScene& embree, const CameraModel& camera, const EnvGrid& grid,
                         const Scene& scene, int channels, int pixel, Random& rng,
                         std::vector<std::array<double, 2>>* strata, std::vector<SurfacePoint>* points,
                         std::uint64_t* rays) {
  const ModelOptions& opt = scene.model;
  if (!opt.mask.empty() && opt.mask[pixel] == 0) return PixelFate::kMasked;
  const int u = pixel % opt.width, v = pixel / opt.width;
  const int spp = opt.samples_per_pixel;
  Stratified2D(spp, rng, strata);
  points->clear();
  const Eigen::Vector3d eye = camera.CenterInWorld();
  int misses = 0;
  bool unobserved = false;
  for (int k = 0; k < spp; ++k) {
    const double px = u - 0.5 + (*strata)[k][0], py = v - 0.5 + (*strata)[k][1];
    const SurfaceHit hit = embree.Intersect(eye, camera.RayDirectionInWorld(px, py));
    ++*rays;
    if (!hit.hit) {
      ++misses;
      continue;
    }
    if (!embree.meshes()[hit.surface].observed) unobserved = true;
    points->push_back(MakePoint(embree, grid, hit, channels, scene.input.mono));
  }
  if (misses == spp) return PixelFate::kMissed;
  if (misses > 0) return PixelFate::kPartial;
  if (unobserved) return PixelFate::kUnobserved;
  return PixelFate::kKept;
}

}  // namespace umbra::transport_detail
