#include "estimator/transport_reference.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "estimator/conventions.h"
#include "estimator/random.h"

namespace umbra::transport_detail {

ReferenceTracer::ReferenceTracer(const Scene& scene, const EmbreeScene& embree, int channels)
    : scene_(scene), embree_(embree), grid_{scene.model.env_height, scene.model.env_width},
      camera_(scene.camera.Rescaled(scene.model.width, scene.model.height)), channels_(channels) {
  texel_geometry_.resize(grid_.size());
  for (int r = 0; r < grid_.height; ++r)
    for (int c = 0; c < grid_.width; ++c) texel_geometry_[grid_.Index(r, c)] = MakeTexelGeometry(grid_, r, c);
  if (scene.bounce_albedo) bounce_.emplace(embree_, camera_, *scene.bounce_albedo);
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
void ReferenceTracer::TraceTexel(int row, int col, const std::vector<std::array<double, 2>>& strata, int point_count,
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
    embree_.Occluded16(origins, dirs, active, lanes, occluded);
    *rays += live;
    for (int lane = 0; lane < lanes; ++lane) {
      if (!active[lane]) continue;
      const int k = lane_point[lane];
      total_cos[k] += cosines[lane];
      if (!occluded[lane]) visible_cos[k] += cosines[lane];
    }
  }
  for (int k = 0; k < point_count; ++k)
    integral[k] = TexelIntegral(classes[k], geo, point_of(k).normal, visible_cos[k], total_cos[k], count[k]);
}

PixelFate ReferenceTracer::TracePixel(int pixel, std::vector<PixelRows>* A, std::uint64_t* rays) const {
  const ModelOptions& opt = scene_.model;
  // Each pixel draws from its own stream seeded by (seed, pixel), so results
  // do not depend on how pixels are spread over threads.
  Random rng(opt.seed, static_cast<std::uint64_t>(pixel));
  std::vector<std::array<double, 2>> strata;
  std::vector<SurfacePoint> points;
  const PixelFate fate = TraceFootprint(embree_, camera_, grid_, scene_, channels_, pixel, rng, &strata, &points, rays);
  if (fate != PixelFate::kKept) return fate;
  const int spp = opt.samples_per_pixel;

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
          const SurfacePoint next = MakePoint(embree_, grid_, hit, channels_, scene_.input.mono, bounce_ ? &*bounce_ : nullptr);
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


}  // namespace umbra::transport_detail
