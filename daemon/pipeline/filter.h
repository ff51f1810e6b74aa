// Stage 5 of the per-frame walk (daemon/pipeline.h): the matched filter and
// the temporal filter. A solved map dx is smoothed over the sphere (S dx,
// estimator/detector.h SphereSmoothing, sigma detection.smoothing_deg) and
// integrated over consecutive frames (TemporalFilter: none, mean or
// Kalman); the variance of the result is propagated from the pixel noise
// through the solve and S (TexelNoise). S is linear and the temporal
// filter's gain is the same for every texel, so smoothing before or after
// the filter is the same. Units: texel values in the env map's unit. Not
// thread-safe.
#pragma once

#include <string>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "estimator/detector.h"
#include "estimator/model.h"

namespace umbra {

class FilterStage {
 public:
  // Builds S and the noise propagation of S dx (about a second at the demo
  // size). cache_dir (may be empty: none): the propagation is read from
  // there when a run before saved it for the same model file, lambdas and
  // smoothing (io/matrix_cache.h), else formed and saved there.
  // cut_sigmas: S's support, in sigmas (SphereSmoothing).
  FilterStage(const Model& model, double smoothing_deg, const FilterOptions& options,
              const std::string& cache_dir = {}, double cut_sigmas = 3);

  // The noise propagation of S dx, for ReferenceStage::TexelVariances.
  const TexelNoise& noise() const { return noise_; }
  // How the propagation was obtained ("read from CACHE", "formed, saved to CACHE", or why not cached).
  const std::string& noise_note() const { return noise_note_; }
  // The per-texel variances of one frame's map (ReferenceStage::TexelVariances).
  void SetVariances(Eigen::VectorXd var_frame, Eigen::VectorXd var_common);
  // One solved map (luminance at kept texels). Returns the single-frame S dx.
  // gain_offset: g0 - 1 for the gain g0 the solve compensated; with a
  // reference map set, the map as it would be without that compensation,
  // S dx + gain_offset S m_ref (the solve is linear; the robust clip, which
  // acted on the compensated difference, only approximately so), goes
  // through a second temporal filter of its own (uncompensated_mean()).
  Eigen::VectorXd Update(const Eigen::VectorXd& luminance, double gain_offset = 0);
  // m_ref: the reference frame's own map (luminance at kept texels), or empty
  // (no uncompensated map). Resets the uncompensated filter.
  void SetReferenceMap(const Eigen::VectorXd& reference_map);
  bool has_uncompensated() const { return reference_smooth_.size() > 0; }
  const Eigen::VectorXd& uncompensated_mean() const { return uncompensated_.mean(); }
  // S luminance without touching the temporal filter (the calibration's null maps).
  Eigen::VectorXd Smooth(const Eigen::VectorXd& luminance) const { return smoother_.Apply(luminance); }
  const Eigen::VectorXd& mean() const { return filter_.mean(); }        // filtered map
  Eigen::VectorXd variance() const { return filter_.variance(); }       // its per-texel variance
  Eigen::VectorXd single_frame_variance() const { return var_frame_ + var_common_; }  // of Update's return
  double latency_frames() const { return filter_.latency_frames(); }
  void Reset() {
    filter_.Reset();
    uncompensated_.Reset();
  }

 private:
  // S (identity at smoothing_deg 0), applied per map by the grid's symmetry
  // (BM_SmoothMap: 4x faster than the sparse product at the coarse scale,
  // 2.7x at the fine one), and as the matrix the noise propagation is formed
  // with (made only then).
  SphereSmoother smoother_;
  Eigen::Index texels_;                    // kept texels
  std::string noise_note_;                 // (before noise_: its constructor sets it)
  TexelNoise noise_;                       // of S dx
  TemporalFilter filter_;
  Eigen::VectorXd reference_smooth_;  // S m_ref (empty: none)
  TemporalFilter uncompensated_;      // of S dx + gain_offset S m_ref
  Eigen::VectorXd var_frame_, var_common_;  // per kept texel
};

}  // namespace umbra
