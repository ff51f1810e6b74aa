#include "estimator/transport.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstring>
#include <numeric>
#include <optional>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/random.h"
#include "estimator/transport_geometry.h"
#include "estimator/transport_reference.h"

namespace umbra {
namespace {

using transport_detail::HorizonClass;
using transport_detail::PixelFate;
using transport_detail::SurfacePoint;
using transport_detail::TexelGeometry;

std::shared_ptr<spdlog::logger> Logger() {
  auto logger = spdlog::get("transport");
  return logger ? logger : spdlog::default_logger();
}

// Per-task working memory of FastTracer, reused across the pixels of a TBB
// range so that the hot loop allocates nothing.
struct Scratch {
  std::vector<std::array<double, 2>> strata;
  std::vector<SurfacePoint> points;
  std::vector<double> acc;  // [channel][texel]
  // Per footprint point: its rays over all texels, in texel then sample order.
  struct Rays {
    std::vector<std::array<float, 3>> dirs;
    std::vector<double> cosines;
    std::vector<int> texels;
    std::vector<std::uint8_t> occluded;
  };
  std::vector<Rays> rays;
  // Per (point, texel): the sums TexelIntegral needs, then the integral.
  std::vector<double> visible_cos, total_cos, integral;
  std::vector<int> count;
  // Horizon classes of every texel for the last few normals seen (ground
  // pixels share one normal, so this skips most Classify calls).
  struct Classes {
    Eigen::Vector3d normal;
    int texel_of_normal = -1, texel_of_antinormal = -1;
    std::uint64_t last_use = 0;
    std::vector<HorizonClass> of_texel;  // its data() is handed out: entries never move (reserved)
  };
  std::vector<Classes> classes;
  static constexpr size_t kClassSlots = 20;  // > 16 footprint points
  std::uint64_t clock = 0;
  Scratch() { classes.reserve(kClassSlots); }
};

// The builder: the same rays as the reference (transport_reference.cc)
// drawn in the same order from the same per-pixel streams, but generated
// without redundant trigonometry, classified once per distinct normal, and
// traced per footprint point over all texels at once, so that each packet
// has one origin and neighbouring directions (coherent) and every packet is
// full. Sums run in the reference's order, so A matches it bit for bit
// when the Embree scenes agree on every ray.
class FastTracer {
 public:
  FastTracer(const Scene& scene, const EmbreeScene& embree, int channels, bool single_rays)
      : scene_(scene), embree_(embree), single_rays_(single_rays), grid_{scene.model.env_height, scene.model.env_width},
        camera_(scene.camera.Rescaled(scene.model.width, scene.model.height)), channels_(channels),
        phi_step_(2.0 * kPi / grid_.width) {
    texel_geometry_.resize(grid_.size());
    for (int r = 0; r < grid_.height; ++r)
      for (int c = 0; c < grid_.width; ++c)
        texel_geometry_[grid_.Index(r, c)] = transport_detail::MakeTexelGeometry(grid_, r, c);
    if (scene.bounce_albedo) bounce_.emplace(embree_, camera_, *scene.bounce_albedo);
  }

  // Fills row `pixel` of every A[c]; see ReferenceTracer::TracePixel.
  PixelFate TracePixel(int pixel, Scratch* scratch, std::vector<transport_detail::PixelRows>* A,
                       std::uint64_t* rays) const {
    const ModelOptions& opt = scene_.model;
    // Each pixel draws from its own stream seeded by (seed, pixel), so results
    // do not depend on how pixels are spread over threads.
    Random rng(opt.seed, static_cast<std::uint64_t>(pixel));
    std::vector<SurfacePoint>& points = scratch->points;
    const PixelFate fate = transport_detail::TraceFootprint(embree_, camera_, grid_, scene_, channels_, pixel, rng,
                                                            &scratch->strata, &points, rays);
    if (fate != PixelFate::kKept) return fate;
    const int spp = opt.samples_per_pixel;
    const int texels = grid_.size();
    std::vector<double>& acc = scratch->acc;
    acc.assign(static_cast<size_t>(channels_) * texels, 0.0);

    // Direct: A[m, n] = 1 / (pi * spt) * sum_k rho_k count_k I_k, where I_k
    // estimates the visible cosine integral over texel n from footprint
    // point k with count_k of the texel's samples.
    const int spt = opt.samples_per_texel;
    const double direct_weight = 1.0 / (kPi * spt);
    IntegrateTexels(points.data(), spp, spt, rng, scratch, rays);
    for (int texel = 0; texel < texels; ++texel)
      for (int k = 0; k < spp; ++k) {
        const size_t kt = static_cast<size_t>(k) * texels + texel;
        for (int c = 0; c < channels_; ++c)
          acc[static_cast<size_t>(c) * texels + texel] +=
              points[k].rho[c] * scratch->integral[kt] * scratch->count[kt] * direct_weight;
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
            const Eigen::Vector3d dir = transport_detail::SampleCosine(current.normal, rng.Uniform(), rng.Uniform());
            const SurfaceHit hit = embree_.Intersect(current.origin, dir);
            ++*rays;
            if (!hit.hit) break;  // escaped: that light is the direct term's
            const SurfacePoint next = transport_detail::MakePoint(embree_, grid_, hit, channels_, scene_.input.mono,
                                                                      bounce_ ? &*bounce_ : nullptr);
            IntegrateTexels(&next, 1, spt2, rng, scratch, rays);
            for (int texel = 0; texel < texels; ++texel) {
              const double integral = scratch->integral[texel];
              if (integral == 0) continue;
              const double t = integral / kPi * path_weight;
              for (int c = 0; c < channels_; ++c)
                acc[static_cast<size_t>(c) * texels + texel] += throughput[c] * next.rho[c] * t;
            }
            throughput = throughput.cwiseProduct(next.rho);
            current = next;
          }
        }
      }
    }
    for (int c = 0; c < channels_; ++c)
      for (int texel = 0; texel < texels; ++texel)
        (*A)[c](pixel, texel) = static_cast<float>(acc[static_cast<size_t>(c) * texels + texel]);
    return PixelFate::kKept;
  }

 private:
  // Horizon classes of every texel for point p's normal (cached in
  // scratch). The least recently used slot is replaced, so the slots handed
  // out for the other points of the same IntegrateTexels call (at most 16,
  // fewer than the slots) stay valid.
  const HorizonClass* ClassesOf(const SurfacePoint& p, Scratch* scratch) const {
    ++scratch->clock;
    for (Scratch::Classes& entry : scratch->classes)
      if (entry.normal == p.normal && entry.texel_of_normal == p.texel_of_normal &&
          entry.texel_of_antinormal == p.texel_of_antinormal) {
        entry.last_use = scratch->clock;
        return entry.of_texel.data();
      }
    Scratch::Classes* slot;
    if (scratch->classes.size() < Scratch::kClassSlots) {
      slot = &scratch->classes.emplace_back();
    } else {
      slot = &*std::min_element(scratch->classes.begin(), scratch->classes.end(),
                                [](const Scratch::Classes& a, const Scratch::Classes& b) {
                                  return a.last_use < b.last_use;
                                });
    }
    slot->normal = p.normal;
    slot->texel_of_normal = p.texel_of_normal;
    slot->texel_of_antinormal = p.texel_of_antinormal;
    slot->last_use = scratch->clock;
    slot->of_texel.resize(grid_.size());
    for (int texel = 0; texel < grid_.size(); ++texel)
      slot->of_texel[texel] = transport_detail::Classify(texel_geometry_[texel], texel, p.normal, p.texel_of_normal,
                                                         p.texel_of_antinormal);
    return slot->of_texel.data();
  }

  // For each of the point_count points and every texel, the estimate of the
  // integral over the texel of V max(0, n.w) dw (scratch->integral[k * T +
  // texel]) and the samples it used (scratch->count), from spt stratified
  // directions per texel drawn from rng in texel order and dealt to the
  // points by PointIndex: the estimator of ReferenceTracer::TraceTexel.
  void IntegrateTexels(const SurfacePoint* points, int point_count, int spt, Random& rng, Scratch* scratch,
                       std::uint64_t* rays) const {
    const int texels = grid_.size();
    const size_t cells = static_cast<size_t>(point_count) * texels;
    scratch->visible_cos.assign(cells, 0.0);
    scratch->total_cos.assign(cells, 0.0);
    scratch->integral.assign(cells, 0.0);
    scratch->count.assign(cells, 0);
    if (static_cast<int>(scratch->rays.size()) < point_count) scratch->rays.resize(point_count);
    const HorizonClass* classes[16];
    for (int k = 0; k < point_count; ++k) {
      classes[k] = ClassesOf(points[k], scratch);
      scratch->rays[k].dirs.clear();
      scratch->rays[k].cosines.clear();
      scratch->rays[k].texels.clear();
    }
    std::vector<std::array<double, 2>>& strata = scratch->strata;
    for (int texel = 0; texel < texels; ++texel) {
      transport_detail::Stratified2D(spt, rng, &strata);
      const TexelGeometry& geo = texel_geometry_[texel];
      for (int s = 0; s < spt; ++s) {
        const int k = transport_detail::PointIndex(s, texel, point_count);
        ++scratch->count[static_cast<size_t>(k) * texels + texel];
        if (classes[k][texel] == HorizonClass::kBelow) continue;
        const Eigen::Vector3d w = transport_detail::TexelDirection(geo, phi_step_, strata[s][0], strata[s][1]);
        const double cosine = std::max(0.0, points[k].normal.dot(w));
        if (!(cosine > 0)) continue;
        Scratch::Rays& r = scratch->rays[k];
        r.dirs.push_back({static_cast<float>(w[0]), static_cast<float>(w[1]), static_cast<float>(w[2])});
        r.cosines.push_back(cosine);
        r.texels.push_back(texel);
      }
    }
    for (int k = 0; k < point_count; ++k) {
      Scratch::Rays& r = scratch->rays[k];
      const int n = static_cast<int>(r.dirs.size());
      r.occluded.resize(n);
      const float origin[3] = {static_cast<float>(points[k].origin[0]), static_cast<float>(points[k].origin[1]),
                               static_cast<float>(points[k].origin[2])};
      if (single_rays_) {
        const Eigen::Vector3d o = Eigen::Vector3f(origin[0], origin[1], origin[2]).cast<double>();
        for (int i = 0; i < n; ++i)
          r.occluded[i] = embree_.Occluded(o, Eigen::Vector3f(r.dirs[i][0], r.dirs[i][1], r.dirs[i][2]).cast<double>());
      } else {
        embree_.OccludedFromPoint(origin, reinterpret_cast<const float(*)[3]>(r.dirs.data()), n, r.occluded.data());
      }
      *rays += static_cast<std::uint64_t>(n);
      const size_t base = static_cast<size_t>(k) * texels;
      for (int i = 0; i < n; ++i) {
        scratch->total_cos[base + r.texels[i]] += r.cosines[i];
        if (!r.occluded[i]) scratch->visible_cos[base + r.texels[i]] += r.cosines[i];
      }
      for (int texel = 0; texel < texels; ++texel)
        scratch->integral[base + texel] =
            transport_detail::TexelIntegral(classes[k][texel], texel_geometry_[texel], points[k].normal,
                                            scratch->visible_cos[base + texel], scratch->total_cos[base + texel],
                                            scratch->count[base + texel]);
    }
  }

  const Scene& scene_;
  const EmbreeScene& embree_;
  bool single_rays_;
  EnvGrid grid_;
  CameraModel camera_;
  int channels_;
  double phi_step_;  // 2 pi / env width, as EnvGrid::DirectionUniform computes it
  std::vector<TexelGeometry> texel_geometry_;
  std::optional<transport_detail::BounceAlbedoLookup> bounce_;  // with scene.bounce_albedo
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
    for (Eigen::MatrixXf& a : t->A.Mutable()) {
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

  const bool reference = queries == RayQueries::kReference;
  EmbreeScene embree(scene.surfaces);
  std::vector<transport_detail::PixelRows> full(t.channels, transport_detail::PixelRows::Zero(pixels, texels));
  std::vector<PixelFate> fate(pixels);
  std::atomic<std::uint64_t> rays{0};
  Progress progress(pixels, progress_callback);
  if (reference) {
    const transport_detail::ReferenceTracer tracer(scene, embree, t.channels);
    tbb::parallel_for(tbb::blocked_range<int>(0, pixels, 16), [&](const tbb::blocked_range<int>& range) {
      std::uint64_t local_rays = 0;
      for (int m = range.begin(); m != range.end(); ++m) fate[m] = tracer.TracePixel(m, &full, &local_rays);
      rays += local_rays;
      progress.Add(range.size());
    });
  } else {
    const FastTracer tracer(scene, embree, t.channels, queries == RayQueries::kSingle);
    // Each pixel's row depends only on its own random stream, so neither
    // the split nor the thread count changes A.
    tbb::parallel_for(tbb::blocked_range<int>(0, pixels, 16), [&](const tbb::blocked_range<int>& range) {
      Scratch scratch;
      std::uint64_t local_rays = 0;
      for (int m = range.begin(); m != range.end(); ++m) fate[m] = tracer.TracePixel(m, &scratch, &full, &local_rays);
      rays += local_rays;
      progress.Add(range.size());
    });
  }
  progress.Finish();

  for (int m = 0; m < pixels; ++m) {
    switch (fate[m]) {
      case PixelFate::kKept: t.kept_pixels.push_back(m); break;
      case PixelFate::kMasked: ++t.stats.pixels_masked; break;
      case PixelFate::kMissed: ++t.stats.pixels_missed; break;
      case PixelFate::kPartial: ++t.stats.pixels_partial; break;
      case PixelFate::kUnobserved: ++t.stats.pixels_unobserved; break;
    }
  }
  t.stats.pixels_kept = static_cast<int>(t.kept_pixels.size());
  if (t.kept_pixels.empty())
    throw std::runtime_error("scene '" + scene.source + "': no model pixel sees a modelled, observed surface " +
                             "(check the camera pose and the mask)");
  t.A.Mutable().resize(t.channels);
  for (int c = 0; c < t.channels; ++c) {
    // Gather the kept rows to the top in place (kept_pixels ascends, so
    // kept_pixels[i] >= i), then one transposing copy into column-major A.
    transport_detail::PixelRows& rows = full[c];
    for (size_t i = 0; i < t.kept_pixels.size(); ++i)
      if (t.kept_pixels[i] != static_cast<int>(i))
        rows.row(static_cast<Eigen::Index>(i)) = rows.row(t.kept_pixels[i]);
    t.A.Mutable()[c] = rows.topRows(static_cast<Eigen::Index>(t.kept_pixels.size()));
    rows = transport_detail::PixelRows();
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
