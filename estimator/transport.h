// The ray transport matrix A: column n is the model image the scene shows when
// only env texel n emits unit radiance (estimator/conventions.h, docs/MODEL.md). Built once with Embree;
// what the scene does not need is left out and counted in TransportStats.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/equirect.h"
#include "estimator/progress.h"
#include "estimator/scene.h"

namespace umbra {

// Bumped whenever the transport's integration changes what A holds, so that
// models built by older code are rebuilt rather than reused.
inline constexpr int kTransportVersion = 3;

struct TransportStats {
  std::uint64_t rays = 0;        // primary + occlusion + indirect rays traced
  double seconds = 0;            // wall time of the build
  int pixels_total = 0;          // model width * height
  int pixels_masked = 0;         // dropped by model.mask
  int pixels_missed = 0;         // no sub-pixel sample hits a modelled surface
  int pixels_partial = 0;        // some sub-pixel samples miss: the footprint sees unmodelled things
  int pixels_unobserved = 0;     // the footprint sees a surface marked observed: false
  int pixels_kept = 0;
  int texels_total = 0;
  int texels_dropped = 0;        // column norm below texel_threshold * max
  int texels_kept = 0;
  double max_column_norm = 0;
  bool bounce_pass = false;      // false when bounces == 0: the pass is skipped entirely
  double RaysPerSecond() const { return seconds > 0 ? rays / seconds : 0; }
};

// The transport matrices, one per channel, held by a shared pointer:
// copies of a Transport (and so of a Model) share them until one is
// written (copy on write), so that cameras of one model file in one umbrad
// hold one A (71 MB for the demo) instead of one each. Reading goes
// through the const accessors; a writer takes Mutable(), which first makes
// a private copy if another Transport shares the matrices.
class TransportMatrices {
 public:
  TransportMatrices() = default;
  TransportMatrices(std::initializer_list<Eigen::MatrixXf> matrices)
      : data_(std::make_shared<std::vector<Eigen::MatrixXf>>(matrices)) {}
  explicit TransportMatrices(std::vector<Eigen::MatrixXf> matrices)
      : data_(std::make_shared<std::vector<Eigen::MatrixXf>>(std::move(matrices))) {}

  std::size_t size() const { return data_ ? data_->size() : 0; }
  bool empty() const { return size() == 0; }
  const Eigen::MatrixXf& operator[](std::size_t c) const { return (*data_)[c]; }
  const Eigen::MatrixXf& front() const { return data_->front(); }
  const Eigen::MatrixXf& back() const { return data_->back(); }
  std::vector<Eigen::MatrixXf>::const_iterator begin() const { return data_ ? data_->cbegin() : kEmpty.cbegin(); }
  std::vector<Eigen::MatrixXf>::const_iterator end() const { return data_ ? data_->cend() : kEmpty.cend(); }

  // The matrices to write: a private copy first when shared.
  std::vector<Eigen::MatrixXf>& Mutable() {
    if (!data_) {
      data_ = std::make_shared<std::vector<Eigen::MatrixXf>>();
    } else if (data_.use_count() > 1) {
      data_ = std::make_shared<std::vector<Eigen::MatrixXf>>(*data_);
    }
    return *data_;
  }
  void push_back(Eigen::MatrixXf m) { Mutable().push_back(std::move(m)); }
  // Replaces the matrices (no copy of the old ones is made).
  void Reset(std::vector<Eigen::MatrixXf> matrices) {
    data_ = std::make_shared<std::vector<Eigen::MatrixXf>>(std::move(matrices));
  }
  TransportMatrices& operator=(std::vector<Eigen::MatrixXf> matrices) {
    Reset(std::move(matrices));
    return *this;
  }
  // True when both hold the same storage (not merely equal matrices).
  bool SharesWith(const TransportMatrices& o) const { return data_ && data_ == o.data_; }
  // A handle on the storage that does not keep it alive (a registry of
  // loaded models), and the matrices back from a live one.
  using Storage = std::shared_ptr<std::vector<Eigen::MatrixXf>>;
  std::weak_ptr<std::vector<Eigen::MatrixXf>> WeakHandle() const { return data_; }
  static TransportMatrices FromStorage(Storage storage) {
    TransportMatrices m;
    m.data_ = std::move(storage);
    return m;
  }

 private:
  static inline const std::vector<Eigen::MatrixXf> kEmpty{};
  std::shared_ptr<std::vector<Eigen::MatrixXf>> data_;
};

struct Transport {
  EnvGrid grid;
  int image_width = 0;   // model image
  int image_height = 0;
  int channels = 1;      // 1: grey albedo (or mono camera), shared by every frame channel; 3: RGB
  std::vector<int> kept_texels;  // env texel indices (row * W + col), ascending
  std::vector<int> kept_pixels;  // model pixel indices (v * width + u), ascending
  // A[c]: [kept_pixels x kept_texels], column-major float, linear image value per unit radiance.
  TransportMatrices A;
  TransportStats stats;
};

// How the builder queries Embree. kPackets16: coherent packets (16, 8 or 4
// lanes, the widest the CPU runs natively) of one footprint point's rays;
// kSingle: the same rays one at a time (identical A; the benchmark compares
// their speed); kReference: the original scalar per-texel builder, kept
// to check the fast path against (the same rays in the same order, so A
// agrees up to float rounding).
enum class RayQueries { kPackets16, kSingle, kReference };

// Builds A for the scene's camera rescaled to the model resolution. Parallel
// over pixels with TBB; deterministic for a seed whatever the thread count
// (each pixel draws from its own random stream). `progress` counts pixels.
// Throws std::runtime_error if the scene fails Check() or nothing is kept.
Transport BuildTransport(const Scene& scene, const ProgressCallback& progress = {},
                         RayQueries queries = RayQueries::kPackets16);

// Keeps only the texels of `transport` whose column norm is at least
// threshold * max; updates kept_texels, A and stats (used by BuildTransport).
void PruneTexels(Transport* transport, double threshold);

}  // namespace umbra
