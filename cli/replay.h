// `umbra replay CONFIG_OR_SCENE RECORDING --out DIR`: umbrad's pipeline
// (daemon/pipeline.h) run once over a recording as a command, so replays are
// scriptable. DIR receives what the daemon writes (events.jsonl, maps/,
// status.json) plus frames.csv (one line per frame), summary.json,
// summary.md and tracking.png (event azimuths over time, against the
// ground truth when the recording has it).
//
// Tracking is scored against the recording's per-frame ground truth
// (recordings/README.md): a frame is "detectable" when the occluder is
// present and has been for at least min_frames frames plus the filter's
// latency (the detector cannot confirm it sooner); it is "tracked" when an
// open event's azimuth at that frame is within `tolerance_deg` of the truth.
// Events on frames without an occluder count as false alarms.
#pragma once

#include <string>
#include <vector>

#include "daemon/config.h"

namespace umbra {

struct ReplayOptions {
  std::string model_or_config;  // scene (.yaml with `camera:`), model file, or umbrad config (with `cameras:`)
  std::string recording;
  std::string output_dir;
  std::string camera;           // with a config: which camera (default: the first)
  std::string filter;           // override filter.kind ("" = as configured)
  // Override regularization: "scene" = the scene's (model's) lambdas, or
  // "LS,LR"; "" = as configured (the daemon's default, config.h).
  std::string lambdas;
  double tolerance_deg = 6;
  double fps = 0;               // override the recording's frame rate (needed for plain image folders)
  bool realtime = false;
  int batch_frames = 16;         // frames solved per batch when not --realtime (1 = frame by frame)
  bool quiet = false;
};

struct ReplaySummary {
  long frames = 0, solved = 0, invalid = 0, reference = 0;
  long batched = 0;  // solved frames whose map came from a batch (ReplayOptions::batch_frames)
  long events = 0;  // started events
  long event_frames = 0;   // frames with an open event
  long truth_frames = 0;   // frames with ground truth
  long present_frames = 0, detectable_frames = 0, tracked_frames = 0, false_alarm_frames = 0, absent_frames = 0;
  long false_alarm_events = 0;  // events that started on a frame without an occluder
  double tracked_fraction = 0;     // tracked / detectable (0 if none)
  double median_error_deg = 0;     // azimuth error over detectable frames with an event
  // The same measure for the single-frame (unfiltered) maps' strongest blob: how well one frame alone localises.
  long single_localised_frames = 0;
  double single_localised_fraction = 0;
  double filter_latency_s = 0;
  // The detection threshold at the end (daemon/pipeline/calibrate.h): the
  // configured per-map false-alarm rate, the rate measured on the null maps,
  // the |z| threshold in use, how it was obtained and over how many null maps.
  double false_alarm_configured = 0, false_alarm_measured = 0, threshold_z = 0;
  std::string threshold_method;
  int null_maps = 0;
  double null_z_sd = 1;  // the empirical null's sd of z (1: not applied; daemon/outputs.h StatusSnapshot)
  double coarse_threshold_z = 0;  // the coarse scale's threshold (0: none; daemon/outputs.h StatusSnapshot)
  double solve_ms_p50 = 0, solve_ms_p99 = 0, frame_ms_p50 = 0, frame_ms_p99 = 0;
  double seconds = 0, fps = 0;  // wall time of the replay and frames per second
  // near_field: frames taken as near, those with a truth position (a
  // walking occluder), and their median distance error (percent of the
  // true horizontal distance from the origin) and azimuth error.
  long near_frames = 0, near_truth_frames = 0;
  double median_near_distance_error_pct = 0, median_near_azimuth_error_deg = 0;
};

// Runs the replay and writes DIR. Throws on a bad model, config or recording.
ReplaySummary RunReplay(const ReplayOptions& options);

}  // namespace umbra
