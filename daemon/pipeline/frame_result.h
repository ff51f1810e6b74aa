// What the per-frame walk (daemon/pipeline.h) decides about one frame, and
// the pipeline's running counters: the data the sinks see. Plain values.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/detector.h"
#include "estimator/residual_test.h"

namespace umbra {

struct FrameResult {
  long index = 0;
  double timestamp_s = 0, wall_time = 0;
  enum class Kind { kInvalid, kReference, kSolved, kFailed } kind = Kind::kInvalid;
  std::string invalid_reason;  // kInvalid / kFailed
  double gain = 1;             // fitted g
  int excluded_pixels = 0;
  double solve_ms = 0, total_ms = 0;
  bool batched = false;  // the map came from a batch solved ahead (its solve is not in solve_ms)
  // The strongest blob of the filtered map (if any) and of the single-frame map (if any).
  std::optional<Blob> filtered_peak, single_peak;
  int blobs = 0;
  double threshold_z = 0;  // solved: the |z| the maps were thresholded at (calibrate.h)
  int coarse_blobs = 0;           // solved: blobs only the coarse scale found (after the fine ones in blobs)
  int gain_ambiguous_blobs = 0;   // solved: blobs dropped as not in the map without the gain compensation
  std::vector<TrackEvent> events;     // tracker output for this frame
  bool rebaselined = false;
  // Camera-moved check (every camera_moved.check_every frames): the image
  // shift against the reference by phase correlation, native pixels.
  bool shift_checked = false;
  double shift_x = 0, shift_y = 0;
  bool camera_moved = false;  // this frame found a shift beyond the threshold (occluder events end)
  bool moved_resumed = false;  // ... and the reference is rebuilt on the new view (camera_moved.resume)
  Eigen::VectorXd map;                // filtered dx (luminance) at kept texels (empty unless solved)
  // The residual test (daemon/pipeline/residual.h), solved frames.
  bool residual_tested = false;       // the full test (A dx) ran
  bool unexplained = false;           // a change the map cannot explain: this frame's blobs withheld
  bool unexplained_started = false;   // the first frame of such a change (one unexplained_change event)
  double residual_q_dy = 0, residual_q_r = 0;  // mean dy^2 / var and (tested) r^2 / var over the pixels used
  // The strongest unexplained region: mean r^2 / var, fraction of dy explained, excess in standard deviations.
  double residual_region_ratio = 0, residual_explained = 1, residual_score = 0;
  std::vector<ResidualRegion> residual_regions;       // model image pixels, strongest first
  // The near-field fit (estimator/near_field.h), on frames with a blocked
  // blob (or a near occluder seen in the last event_gap frames): fitted,
  // accepted as near (the frame's occluder blob is then the near one), and
  // the fit's position, scores and cost.
  bool near_fitted = false, near = false;
  double near_x_m = 0, near_y_m = 0, near_distance_m = 0, near_azimuth_deg = 0;
  double near_z = 0, near_z_distant = 0, near_log_lr = 0, near_amplitude = 0, near_ms = 0;
};

struct PipelineCounters {
  long frames_in = 0, frames_solved = 0, frames_reference = 0, frames_invalid = 0, frames_failed = 0;
  long rebaselines = 0, events_started = 0;
  long frames_batched = 0;  // solved frames whose map came from a batch (CameraPipeline::Prefetch)
};

}  // namespace umbra
