// Internal to the transport builder: the original scalar per-texel builder,
// kept as the reference the fast builder (transport.cc) is checked against
// (RayQueries::kReference). One pixel at a time, one texel at a time, rays
// of a texel traced in packets of 16 that mix the footprint's points.
// Thread-safety: TracePixel is const and may run on any number of threads.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "estimator/embree_scene.h"
#include "estimator/scene.h"
#include "estimator/transport_geometry.h"

namespace umbra::transport_detail {

class ReferenceTracer {
 public:
  ReferenceTracer(const Scene& scene, const EmbreeScene& embree, int channels);
  // Fills row `pixel` of every A[c] (full texel set, [pixels x texels]).
  // Adds the rays it traced to *rays. Returns the pixel's fate.
  PixelFate TracePixel(int pixel, std::vector<PixelRows>* A, std::uint64_t* rays) const;

 private:
  template <typename PointOf>
  void TraceTexel(int row, int col, const std::vector<std::array<double, 2>>& strata, int point_count,
                  PointOf point_of, double* integral, int* count, std::uint64_t* rays) const;

  const Scene& scene_;
  const EmbreeScene& embree_;
  EnvGrid grid_;
  CameraModel camera_;
  int channels_;
  std::vector<TexelGeometry> texel_geometry_;
  std::optional<BounceAlbedoLookup> bounce_;  // with scene.bounce_albedo
};

}  // namespace umbra::transport_detail
