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
// Units: z (dimensionless). Not thread-safe.
#pragma once

#include <deque>
#include <string>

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
};

class CalibrationStage {
 public:
  // options.false_alarm is the configured per-map rate; enabled false: the
  // Bonferroni threshold only (nothing is collected). Throws
  // std::invalid_argument if options fail their Check() (the config checks them).
  CalibrationStage(int kept_texels, NullCalibrationOptions options, bool enabled, int guard_frames);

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
  std::deque<double> pending_;  // max |z| of quiet frames not yet guard_frames old
  mutable CalibrationStatus cached_;
  mutable int cached_at_maps_ = -1;
};

}  // namespace umbra
