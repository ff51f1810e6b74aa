// Stage 6a of the per-frame walk (daemon/pipeline.h): the detection threshold
// measured on null maps (estimator/null_calibration.h NullCalibrator), for
// noise the Gaussian, independent-texel Bonferroni rule does not describe.
//
// Seed (at reference completion): the leave-one-out differences of the K
// reference frames, gain-compensated with PixelNoise's reference gains and
// scaled to the variance a live map has under the reference policy, go
// through the same solve (SolveStage, its robust step included), matched
// filter and normalisation (the single-frame variance) as live frames; each
// map's max |z| is a null sample. Live frames (AddFrame): the filtered map of
// a frame is a null sample once no event was open within guard_frames frames
// before and after it. The guard keeps out the run-up of an event (an
// occluder's first, still sub-threshold maps) and its tail (the temporal
// filter's decay): fed back as null maps, such signal raises the threshold,
// which lets more of it through, until nothing is detected. Frames with a
// blob that never became an event are fed: those are the false alarms the
// rate counts (with events.min_frames 1 every blob is an event, so the
// measured rate then misses the alarms themselves). Threshold(): the calibrator's, which falls
// back to the Bonferroni-Gaussian threshold (DetectionThreshold) until
// enough maps are collected and never goes more than max_below_bonferroni
// below it. With calibration off, Threshold() is that Bonferroni threshold.
//
// Empirical null (EmpiricalNullOptions, detection.empirical_null): the
// propagated variance is a model of the map's noise, and on noise the model
// does not describe (Monte Carlo light sampling through the robust clip, a
// fixed-pattern camera, a temporal filter whose variance allows for a
// change that does not come) it is off by a factor, and the map keeps a
// per-texel offset (what the clip does to a skewed noise; the reference's
// own noise, common to every live map). The null maps measure both: each
// texel's mean of z over the accepted null maps (forgetting over `window`
// maps, shrunk towards 0 by `prior_maps` pseudo-maps) and one sd of z about
// those means (the texels' median: on path-traced and on camera noise the
// texels' own sds were within +-14 % of it, 5-95 %, and a per-texel sd from
// a few dozen correlated maps has a tail of its own). Once `min_maps` are
// in, Standardise() turns a live map's z into (z - mean) / sd, and the null
// maxima collected before (in the old units)
// are replaced by those live null maps' maxima re-scored in the new ones
// (dropping them alone would leave the Bonferroni threshold on maps whose
// tails it does not describe, and the events it then starts keep every
// later map from being a null map).
// The same guard as for the maxima keeps an event's run-up and tail out.
// Units: z (dimensionless). Not thread-safe.
#pragma once

#include <deque>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/null_calibration.h"

namespace umbra {

class ReferenceStage;
class SolveStage;
class FilterStage;


struct CalibrationStatus {
  double configured_false_alarm = 0;  // the per-map rate asked for
  double measured_false_alarm = 0;    // the fraction of collected null maps at or above the threshold
  double threshold_z = 0;             // the threshold in use
  double bonferroni_z = 0;            // DetectionThreshold(kept_texels, configured rate)
  int maps = 0;                       // null maps collected
  std::string method;                 // "bonferroni", "gumbel", "empirical" (NullCalibrationMethodName)
  bool standardised = false;          // the empirical null applies (Standardise changes maps)
  double null_weight = 0;             // null maps in the empirical null (after forgetting)
  double null_sd = 1;                 // the null maps' sd of z about each texel's mean (1 = the model is right)
  double null_mean_max = 0;           // largest |mean z| of a texel over the null maps
  // CameraPipeline::calibration() with a coarse scale (0 there without one; never set here)
  double coarse_threshold_z = 0;      // the coarse scale's threshold in use
  double coarse_null_sd = 0;          // its null_sd
  std::string coarse_method;          // its method
};

class CalibrationStage {
 public:
  // options.false_alarm is the configured per-map rate; enabled false: the
  // Bonferroni threshold only (nothing is collected). Throws
  // std::invalid_argument if options fail their Check() (the config checks them).
  CalibrationStage(int kept_texels, NullCalibrationOptions options, bool enabled, int guard_frames,
                   EmpiricalNullOptions empirical = {});

  // Adds the reference's leave-one-out null maps (reference ready, the solve
  // folded, the filter's variances set). Returns the number of maps added.
  int Seed(const ReferenceStage& reference, const SolveStage& solve, const FilterStage& filter);
  // One live frame: value and variance [kept_texels] (the filtered map and
  // its variance, as thresholded); event_near: an event was open before or
  // after this frame, or started in it (or the tracker is off: camera moved).
  // Its max |z| is held for guard_frames frames and dropped if an event comes.
  void AddFrame(const Eigen::VectorXd& value, const Eigen::VectorXd& variance, bool event_near);
  // Forgets every null map (a new reference).
  void Reset();
  // value, variance [kept_texels]: a live map as thresholded. With the
  // empirical null in use, changes them so that value / sqrt(variance) is
  // (z - mean) / sd of the texel's null maps; else leaves them. Texels of
  // zero or non-finite variance are left as they are.
  void Standardise(Eigen::VectorXd* value, Eigen::VectorXd* variance) const;
  bool standardising() const;

  double Threshold() const;
  // The measured rate is recounted (O(maps)) at most every 64 new maps once
  // over a thousand are collected, so that a per-frame status stays cheap.
  CalibrationStatus Status() const;
  bool enabled() const { return enabled_; }

 private:
  NullCalibrator calibrator_;
  bool enabled_;
  int guard_frames_;
  long quiet_frames_ = 0;       // frames since the last one near an event
  struct Pending {
    double max_abs = 0;  // max |z| as thresholded (standardised when the empirical null applies)
    Eigen::VectorXd z;   // the map's z in the model's units (empirical null)
  };
  void AddNull(const Eigen::VectorXd& z);
  // From the forgetting-weighted sums over weight maps: each texel's null
  // mean of z (shrunk) and one sd of z about those means (the texels'
  // median); false below min_weight or without a texel of two maps.
  bool TexelNull(const Eigen::VectorXd& sum, const Eigen::VectorXd& sum2, const Eigen::VectorXd& count, double weight,
                 double min_weight, Eigen::VectorXd* mean, double* sd) const;
  // max |z| of a map as thresholded now (standardised once the null applies).
  double MaxStandardised(const Eigen::VectorXd& z) const;

  EmpiricalNullOptions empirical_;
  std::deque<Pending> pending_;  // quiet frames not yet guard_frames old
  Eigen::VectorXd null_sum_, null_sum2_, null_count_;  // per texel, forgetting-weighted
  double null_weight_ = 0;                              // null maps, forgetting-weighted
  bool standardised_ = false;  // min_maps reached (the maxima were reset then)
  std::deque<Eigen::VectorXf> recent_nulls_;  // the null maps' z before that, re-scored then (<= 2 min_maps)
  Eigen::VectorXd null_mean_;  // TexelNull as of the last AddNull
  double null_sd_ = 1;
  mutable CalibrationStatus cached_;
  mutable int cached_at_maps_ = -1;
};

}  // namespace umbra
