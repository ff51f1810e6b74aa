#include "estimator/transport.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/random.h"

namespace umbra {
namespace {

std::shared_ptr<spdlog::logger> Logger() {
  auto logger = spdlog::get("transport");
  return logger ? logger : spdlog::default_logger();
}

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

struct SurfacePoint {
  Eigen::Vector3d origin;  // offset off the surface
  Eigen::Vector3d normal;
  Eigen::Vector3f rho;     // per transport channel (channel 0 only when grey/mono)
  int texel_of_normal = -1;       // env texels holding +n and -n (Classify)
  int texel_of_antinormal = -1;
};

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

// Closed-form geometry of one texel: solid angle and W = integral of w dw,
// so that the unoccluded cosine integral is n.W when the texel lies entirely
// above the local horizon. With theta in [t0, t1], phi in [p0, p1]:
//   W = ( T (sin p1 - sin p0), T (cos p0 - cos p1), (sin^2 t1 - sin^2 t0)/2 (p1 - p0) ),
//   T = [t/2 - sin(2t)/4] from t0 to t1.
struct TexelGeometry {
  double t0, t1, p0, p1;
  double sin_t[2], cos_t[2], sin_p[2], cos_p[2];  // at the edges
  double omega;
  Eigen::Vector3d w_integral;
};

TexelGeometry MakeTexelGeometry(const EnvGrid& grid, int row, int col) {
  TexelGeometry g;
  g.t0 = grid.ThetaEdge(row);
  g.t1 = grid.ThetaEdge(row + 1);
  g.p0 = grid.PhiEdge(col);
  g.p1 = grid.PhiEdge(col + 1);
  g.omega = grid.SolidAngle(row);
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

enum class HorizonClass { kAbove, kBelow, kStraddle };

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

class Builder {
 public:
  Builder(const Scene& scene, const EmbreeScene& embree, int channels, RayQueries queries)
      : scene_(scene), embree_(embree), queries_(queries), grid_{scene.model.env_height, scene.model.env_width},
        camera_(scene.camera.Rescaled(scene.model.width, scene.model.height)), channels_(channels) {
    texel_geometry_.resize(grid_.size());
    for (int r = 0; r < grid_.height; ++r)
      for (int c = 0; c < grid_.width; ++c) texel_geometry_[grid_.Index(r, c)] = MakeTexelGeometry(grid_, r, c);
  }

  enum class PixelFate { kKept, kMasked, kMissed, kPartial, kUnobserved };

  // Fills row `pixel` of every A[c] (full texel set). Returns the pixel's fate.
  PixelFate TracePixel(int pixel, std::vector<Eigen::MatrixXf>* A, std::uint64_t* rays) const {
    const ModelOptions& opt = scene_.model;
    if (!opt.mask.empty() && opt.mask[pixel] == 0) return PixelFate::kMasked;
    const int u = pixel % opt.width, v = pixel / opt.width;
    // Each pixel draws from its own stream seeded by (seed, pixel), so results
    // do not depend on how pixels are spread over threads.
    Random rng(opt.seed, static_cast<std::uint64_t>(pixel));
    std::vector<std::array<double, 2>> strata;

    // Sub-pixel surface points: the pixel footprint.
    const int spp = opt.samples_per_pixel;
    Stratified2D(spp, rng, &strata);
    std::vector<SurfacePoint> points;
    points.reserve(spp);
    const Eigen::Vector3d eye = camera_.CenterInWorld();
    int misses = 0;
    bool unobserved = false;
    for (int k = 0; k < spp; ++k) {
      const double px = u - 0.5 + strata[k][0], py = v - 0.5 + strata[k][1];
      const SurfaceHit hit = embree_.Intersect(eye, camera_.RayDirectionInWorld(px, py));
      ++*rays;
      if (!hit.hit) {
        ++misses;
        continue;
      }
      if (!embree_.meshes()[hit.surface].observed) unobserved = true;
      points.push_back(MakePoint(hit));
    }
    if (misses == spp) return PixelFate::kMissed;
    if (misses > 0) return PixelFate::kPartial;
    if (unobserved) return PixelFate::kUnobserved;

    std::vector<double> acc(static_cast<size_t>(channels_) * grid_.size(), 0.0);
    // Direct: A[m, n] = 1 / (pi * spt) * sum_k rho_k count_k I_k, where I_k
    // estimates the visible cosine integral over texel n from footprint
    // point k with count_k of the texel's samples (TraceTexel).
    const int spt = opt.samples_per_texel;
    const double direct_weight = 1.0 / (kPi * spt);
    for (int texel = 0; texel < grid_.size(); ++texel) {
      const int row = texel / grid_.width, col = texel % grid_.width;
      Stratified2D(spt, rng, &strata);
      double integral[16];
      int count[16];
      TraceTexel(row, col, strata, spp, [&](int k) -> const SurfacePoint& { return points[k]; }, integral, count,
                 rays);
      for (int k = 0; k < spp; ++k)
        for (int c = 0; c < channels_; ++c)
          acc[static_cast<size_t>(c) * grid_.size() + texel] += points[k].rho[c] * integral[k] * count[k] * direct_weight;
    }

    // Interreflections: cosine-sampled paths from each footprint point; at
    // every surface vertex the path adds throughput * rho/pi * (integral of
    // V cos over each texel). With pdf cos/pi the estimator of the light
    // arriving at the previous vertex is rho_prev * L(next), so the
    // throughput is the product of the albedos along the path.
    if (opt.bounces > 0) {
      const int spt2 = std::max(1, spt / 4);
      const double path_weight = 1.0 / (static_cast<double>(spp) * opt.indirect_samples);
      for (int k = 0; k < spp; ++k) {
        for (int j = 0; j < opt.indirect_samples; ++j) {
          Eigen::Vector3f throughput = points[k].rho;
          SurfacePoint current = points[k];
          for (int b = 0; b < opt.bounces; ++b) {
            const Eigen::Vector3d dir = SampleCosine(current.normal, rng.Uniform(), rng.Uniform());
            const SurfaceHit hit = embree_.Intersect(current.origin, dir);
            ++*rays;
            if (!hit.hit) break;  // escaped: that light is the direct term's
            const SurfacePoint next = MakePoint(hit);
            for (int texel = 0; texel < grid_.size(); ++texel) {
              const int row = texel / grid_.width, col = texel % grid_.width;
              Stratified2D(spt2, rng, &strata);
              double integral;
              int count;
              TraceTexel(row, col, strata, 1, [&](int) -> const SurfacePoint& { return next; }, &integral, &count,
                         rays);
              if (integral == 0) continue;
              const double t = integral / kPi * path_weight;
              for (int c = 0; c < channels_; ++c)
                acc[static_cast<size_t>(c) * grid_.size() + texel] += throughput[c] * next.rho[c] * t;
            }
            throughput = throughput.cwiseProduct(next.rho);
            current = next;
          }
        }
      }
    }
    for (int c = 0; c < channels_; ++c)
      for (int texel = 0; texel < grid_.size(); ++texel)
        (*A)[c](pixel, texel) = static_cast<float>(acc[static_cast<size_t>(c) * grid_.size() + texel]);
    return PixelFate::kKept;
  }

 private:
  SurfacePoint MakePoint(const SurfaceHit& hit) const {
    SurfacePoint p{embree_.OffsetOrigin(hit), hit.normal,
                   ChannelAlbedo(embree_.AlbedoAt(hit), channels_, scene_.input.mono)};
    int r, c;
    grid_.TexelOf(hit.normal, &r, &c);
    p.texel_of_normal = grid_.Index(r, c);
    grid_.TexelOf(-hit.normal, &r, &c);
    p.texel_of_antinormal = grid_.Index(r, c);
    return p;
  }

  // Estimates, for each footprint point k, the integral over the texel of
  // V(p_k, w) max(0, n_k.w) dw from the samples assigned to it (PointIndex),
  // tracing in packets of 16. integral[k] receives the estimate and count[k]
  // the number of samples it used.
  //  - Texel entirely below the local horizon: 0, no ray traced.
  //  - Entirely above: the unoccluded integral n.W is known in closed form
  //    (TexelGeometry), so the estimate is n.W times the cosine-weighted
  //    visible fraction sum(V c) / sum(c): exact when nothing or everything
  //    is occluded (no noise for open sky, exactly 0 behind the ground), a
  //    ratio estimator (bias O(1/n)) in between.
  //  - Straddling the horizon: plain Monte Carlo, Omega * mean(max(0, c) V).
  template <typename PointOf>
  void TraceTexel(int row, int col, const std::vector<std::array<double, 2>>& strata, int point_count,
                  PointOf point_of, double* integral, int* count, std::uint64_t* rays) const {
    const int texel = grid_.Index(row, col);
    const TexelGeometry& geo = texel_geometry_[texel];
    HorizonClass classes[16];
    double visible_cos[16], total_cos[16];
    for (int k = 0; k < point_count; ++k) {
      const SurfacePoint& p = point_of(k);
      classes[k] = Classify(geo, texel, p.normal, p.texel_of_normal, p.texel_of_antinormal);
      visible_cos[k] = total_cos[k] = 0;
      count[k] = 0;
    }
    const int n = static_cast<int>(strata.size());
    float origins[16][3], dirs[16][3];
    bool active[16], occluded[16];
    double cosines[16];
    int lane_point[16];
    for (int start = 0; start < n; start += 16) {
      const int lanes = std::min(16, n - start);
      int live = 0;
      for (int lane = 0; lane < lanes; ++lane) {
        const int s = start + lane;
        const int k = PointIndex(s, texel, point_count);
        lane_point[lane] = k;
        ++count[k];
        active[lane] = false;
        cosines[lane] = 0;
        if (classes[k] == HorizonClass::kBelow) continue;
        const Eigen::Vector3d w = grid_.DirectionUniform(row, col, strata[s][0], strata[s][1]);
        const SurfacePoint& p = point_of(k);
        cosines[lane] = std::max(0.0, p.normal.dot(w));
        active[lane] = cosines[lane] > 0;
        if (!active[lane]) continue;
        ++live;
        for (int a = 0; a < 3; ++a) {
          origins[lane][a] = static_cast<float>(p.origin[a]);
          dirs[lane][a] = static_cast<float>(w[a]);
        }
      }
      if (live == 0) continue;
      if (queries_ == RayQueries::kPackets16) {
        embree_.Occluded16(origins, dirs, active, lanes, occluded);
      } else {
        for (int lane = 0; lane < lanes; ++lane)
          occluded[lane] = active[lane] && embree_.Occluded(Eigen::Vector3f(origins[lane][0], origins[lane][1],
                                                                            origins[lane][2]).cast<double>(),
                                                            Eigen::Vector3f(dirs[lane][0], dirs[lane][1],
                                                                            dirs[lane][2]).cast<double>());
      }
      *rays += live;
      for (int lane = 0; lane < lanes; ++lane) {
        if (!active[lane]) continue;
        const int k = lane_point[lane];
        total_cos[k] += cosines[lane];
        if (!occluded[lane]) visible_cos[k] += cosines[lane];
      }
    }
    for (int k = 0; k < point_count; ++k) {
      switch (classes[k]) {
        case HorizonClass::kBelow: integral[k] = 0; break;
        case HorizonClass::kAbove:
          integral[k] = total_cos[k] > 0 ? point_of(k).normal.dot(geo.w_integral) * visible_cos[k] / total_cos[k] : 0;
          break;
        case HorizonClass::kStraddle:
          integral[k] = count[k] > 0 ? geo.omega * visible_cos[k] / count[k] : 0;
          break;
      }
    }
  }

 public:
  // Which footprint point sample s of a texel uses: cycles through the
  // points, shifted per texel so that spt < spp still covers the footprint.
  static int PointIndex(int s, int texel, int point_count) { return (s + texel) % point_count; }

 private:
  const Scene& scene_;
  const EmbreeScene& embree_;
  RayQueries queries_;
  EnvGrid grid_;
  CameraModel camera_;
  int channels_;
  std::vector<TexelGeometry> texel_geometry_;
};

}  // namespace

void PruneTexels(Transport* t, double threshold) {
  const int n = static_cast<int>(t->kept_texels.size());
  Eigen::VectorXd norms = Eigen::VectorXd::Zero(n);
  for (const Eigen::MatrixXf& a : t->A) norms += a.colwise().squaredNorm().transpose().cast<double>();
  norms = norms.cwiseSqrt();
  const double max_norm = n > 0 ? norms.maxCoeff() : 0.0;
  t->stats.max_column_norm = max_norm;
  std::vector<int> keep;
  for (int j = 0; j < n; ++j)
    if (norms[j] > 0 && norms[j] >= threshold * max_norm) keep.push_back(j);
  if (static_cast<int>(keep.size()) != n) {
    std::vector<int> texels;
    for (int j : keep) texels.push_back(t->kept_texels[j]);
    for (Eigen::MatrixXf& a : t->A) {
      Eigen::MatrixXf kept(a.rows(), static_cast<Eigen::Index>(keep.size()));
      for (size_t j = 0; j < keep.size(); ++j) kept.col(static_cast<Eigen::Index>(j)) = a.col(keep[j]);
      a.swap(kept);
    }
    t->kept_texels.swap(texels);
  }
  t->stats.texels_kept = static_cast<int>(t->kept_texels.size());
  t->stats.texels_dropped = t->stats.texels_total - t->stats.texels_kept;
}

Transport BuildTransport(const Scene& scene, const ProgressCallback& progress_callback, RayQueries queries) {
  const std::vector<std::string> errors = scene.Check();
  if (!errors.empty()) {
    std::string message = "scene '" + scene.source + "' is invalid:";
    for (const std::string& e : errors) message += "\n  " + e;
    throw std::runtime_error(message);
  }
  const ModelOptions& opt = scene.model;
  Transport t;
  t.grid = {opt.env_height, opt.env_width};
  t.image_width = opt.width;
  t.image_height = opt.height;
  t.channels = scene.NeedsOneChannel() ? 1 : 3;
  const int pixels = opt.width * opt.height;
  const int texels = t.grid.size();
  t.stats.pixels_total = pixels;
  t.stats.texels_total = texels;
  t.stats.bounce_pass = opt.bounces > 0;

  EmbreeScene embree(scene.surfaces);
  Builder builder(scene, embree, t.channels, queries);
  std::vector<Eigen::MatrixXf> full(t.channels, Eigen::MatrixXf::Zero(pixels, texels));
  std::vector<Builder::PixelFate> fate(pixels);
  std::atomic<std::uint64_t> rays{0};
  Progress progress(pixels, progress_callback);
  tbb::parallel_for(tbb::blocked_range<int>(0, pixels, 16), [&](const tbb::blocked_range<int>& range) {
    std::uint64_t local_rays = 0;
    for (int m = range.begin(); m != range.end(); ++m) fate[m] = builder.TracePixel(m, &full, &local_rays);
    rays += local_rays;
    progress.Add(range.size());
  });
  progress.Finish();

  for (int m = 0; m < pixels; ++m) {
    switch (fate[m]) {
      case Builder::PixelFate::kKept: t.kept_pixels.push_back(m); break;
      case Builder::PixelFate::kMasked: ++t.stats.pixels_masked; break;
      case Builder::PixelFate::kMissed: ++t.stats.pixels_missed; break;
      case Builder::PixelFate::kPartial: ++t.stats.pixels_partial; break;
      case Builder::PixelFate::kUnobserved: ++t.stats.pixels_unobserved; break;
    }
  }
  t.stats.pixels_kept = static_cast<int>(t.kept_pixels.size());
  if (t.kept_pixels.empty())
    throw std::runtime_error("scene '" + scene.source + "': no model pixel sees a modelled, observed surface " +
                             "(check the camera pose and the mask)");
  t.A.resize(t.channels);
  for (int c = 0; c < t.channels; ++c) {
    t.A[c].resize(static_cast<Eigen::Index>(t.kept_pixels.size()), texels);
    for (size_t i = 0; i < t.kept_pixels.size(); ++i) t.A[c].row(static_cast<Eigen::Index>(i)) = full[c].row(t.kept_pixels[i]);
    full[c] = Eigen::MatrixXf();
  }
  t.kept_texels.resize(texels);
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  PruneTexels(&t, opt.texel_threshold);
  if (t.kept_texels.empty())
    throw std::runtime_error("scene '" + scene.source + "': every texel's column is empty: nothing lights any pixel");
  t.stats.rays = rays.load();
  t.stats.seconds = progress.Elapsed();
  Logger()->info("transport: {} x {} kept ({} of {} pixels, {} of {} texels), {:.3g} rays in {:.1f} s = {:.3g} rays/s",
                 t.kept_pixels.size(), t.kept_texels.size(), t.stats.pixels_kept, pixels, t.stats.texels_kept,
                 texels, static_cast<double>(t.stats.rays), t.stats.seconds, t.stats.RaysPerSecond());
  return t;
}

}  // namespace umbra
