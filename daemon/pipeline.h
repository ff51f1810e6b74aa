// umbrad's per-camera pipeline (docs/ARCHITECTURE.md walks one frame through it). For each frame:
//   preprocess   linearise, undistort, area-average to the model image, drop
//                saturated/dead pixels (io/image_io.h PrepareModelFrame);
//                invalid frames (undecodable, wrong size, non-finite, all
//                black, most pixels unusable, repeated timestamp) are dropped
//                with a rate-limited warning and counted, never fatal;
//   reference    fixed (mean of the first K frames), file, ema (frozen while
//                an event is open) or lag (frame t - k); the first K frames
//                also fit the per-pixel noise model var = a y + b;
//   gain         g = median(y / y_ref): the frame is compared with g y_ref,
//                so slow global drift and exposure changes cancel; |g - 1|
//                above rebaseline_fraction is a global light jump: open
//                events end, a `rebaseline` event is logged and the
//                reference starts again (Motion's lightswitch_percent);
//   solve        dx = B^-1 A^T (y - g y_ref) with the prefactored model,
//                bad pixels removed exactly (estimator/model.h);
//   integrate    a temporal filter over consecutive maps (mean or Kalman),
//                whose output variance is propagated from the pixel noise
//                (estimator/detector.h TexelNoise);
//   moved?       every check_every frames, the frame's shift against the
//                reference (phase correlation on the native grey image); a
//                shift beyond camera_moved.threshold_px means the model no
//                longer fits: a camera_moved event, and no occluder events
//                until the reference is rebuilt (restart after re-aligning);
//   detect       z = dx / sigma, thresholded at the configured per-frame
//                false-alarm probability, grouped into blobs on the sphere,
//                tracked into events with new/update/end semantics.
// Outputs (daemon/outputs.h) go through an EventSink. Thread-compatible: one
// pipeline is driven from one thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "daemon/config.h"
#include "daemon/outputs.h"
#include "daemon/source.h"
#include "estimator/detector.h"
#include "estimator/model.h"
#include "io/exr_io.h"

namespace umbra {

// Loads camera.model if it is up to date with camera.scene (or no scene is
// given), else builds it from the scene (progress logged through
// `progress`) and saves it to camera.model, or to STATE/model.umbramdl when
// no model path is configured. Throws on failure, naming the file.
Model LoadOrBuildModel(const CameraConfig& camera, const std::string& state_dir,
                       const std::function<void(const std::string&)>& progress);

// Everything the pipeline decides about one frame.
struct FrameResult {
  long index = 0;
  double timestamp_s = 0, wall_time = 0;
  enum class Kind { kInvalid, kReference, kSolved, kFailed } kind = Kind::kInvalid;
  std::string invalid_reason;  // kInvalid / kFailed
  double gain = 1;             // fitted g
  int excluded_pixels = 0;
  double solve_ms = 0, total_ms = 0;
  // The strongest blob of the filtered map (if any) and of the single-frame map (if any).
  std::optional<Blob> filtered_peak, single_peak;
  int blobs = 0;
  std::vector<TrackEvent> events;     // tracker output for this frame
  bool rebaselined = false;
  // Camera-moved check (every camera_moved.check_every frames): the image
  // shift against the reference by phase correlation, native pixels.
  bool shift_checked = false;
  double shift_x = 0, shift_y = 0;
  bool camera_moved = false;  // this frame found a shift beyond the threshold (occluder events stop)
  Eigen::VectorXd map;                // filtered dx (luminance) at kept texels (empty unless solved)
};

struct PipelineCounters {
  long frames_in = 0, frames_solved = 0, frames_reference = 0, frames_invalid = 0, frames_failed = 0;
  long rebaselines = 0, events_started = 0;
};

class CameraPipeline {
 public:
  // The model is moved in; TexelNoise is precomputed here (about a second).
  CameraPipeline(const CameraConfig& camera, Model model);
  ~CameraPipeline();

  FrameResult Process(const SourceFrame& frame);
  // Ends every open event (shutdown, camera loss, reconfiguration).
  std::vector<TrackEvent> EndAll(long frame, double time_s);
  // Forgets the reference (camera found again, camera moved): the next frames rebuild it.
  void ResetReference();

  // The source's nominal frame rate (latency in seconds, the EMA's rate); default camera.fps, else 10.
  void set_fps(double fps) { if (fps > 0) fps_ = fps; }
  const Model& model() const { return model_; }
  const PipelineCounters& counters() const { return counters_; }
  bool events_open() const;
  bool camera_moved() const;  // a shift beyond the threshold was seen: no occluder events until ResetReference
  double filter_latency_s() const;
  double noise_sigma() const;  // median per-pixel noise sigma of the model image (0 before the reference)
  // The kept-texel map -> full env grid luminance image (EnvImage with mask) for writing.
  EnvImage MapImage(const Eigen::VectorXd& kept) const;

 private:
  void FoldReferenceExclusions(const std::vector<std::uint8_t>& ref_valid);
  void RestoreSystems();
  struct State;
  CameraConfig camera_;
  Model model_;
  double fps_ = 10;
  std::unique_ptr<State> s_;
  PipelineCounters counters_;
};

// Receives what a running camera produces.
class EventSink {
 public:
  virtual ~EventSink() = default;
  virtual void OnEvent(const DaemonEvent& event) = 0;
  virtual void OnFrame(const FrameResult& result, const CameraPipeline& pipeline) {}
};

// The sink the daemon and `umbra replay` use: the JSON Lines event log,
// hooks, map files with retention and a periodic status snapshot, under
// `dir` (events.jsonl, maps/, status.json).
class StandardSink final : public EventSink {
 public:
  StandardSink(const CameraConfig& camera, const std::string& dir, bool keep_results);
  ~StandardSink() override;
  void OnEvent(const DaemonEvent& event) override;
  void OnFrame(const FrameResult& result, const CameraPipeline& pipeline) override;
  void WriteStatus(const CameraPipeline* pipeline, const std::string& state, bool force);
  // Counters the capture side adds (skipped frames, reconnects, source drops).
  std::atomic<long> frames_skipped{0}, reconnects{0}, frames_dropped{0};
  double filter_latency_s = 0;  // as last reported by the pipeline
  const std::vector<FrameResult>& results() const { return results_; }  // when keep_results
  const std::vector<DaemonEvent>& events() const { return events_; }
  const EventLog& event_log() const { return *log_; }
  long events_written() const { return events_written_; }

 private:
  CameraConfig camera_;
  std::string dir_;
  bool keep_results_;
  std::unique_ptr<EventLog> log_;
  std::unique_ptr<MapStore> maps_;
  std::unique_ptr<HookRunner> hooks_;
  LatencyWindow solve_ms_, frame_ms_;
  std::vector<FrameResult> results_;
  std::vector<DaemonEvent> events_;
  long events_written_ = 0, open_events_ = 0;
  std::string last_event_;
  double last_status_ = 0, fps_window_start_ = 0;
  long fps_frames_in_ = 0, fps_frames_solved_ = 0;
  double fps_in_ = 0, fps_solved_ = 0;
};

struct RunOptions {
  // Called once the model is ready and the first good frame arrived (sd_notify READY=1).
  std::function<void()> on_ready;
  // Called for every good frame (the watchdog) and with status text.
  std::function<void()> on_frame;
  std::function<void(const std::string&)> on_status;
};

// Runs one camera until the recording ends or `stop` is raised: a capture
// thread feeding a bounded queue (live sources skip frames when it is full,
// recordings replayed as fast as possible wait), the pipeline on the
// calling thread. Camera loss ends open events, emits camera_lost, reopens
// with back-off and emits camera_found. On return every started event has
// its end in the sink. A source that fails to open is retried with back-off
// until `stop`. Returns 0.
int RunCamera(const CameraConfig& camera, Model model, FrameSource* source, EventSink* sink,
              const std::atomic<bool>& stop, const RunOptions& options = {});

// DaemonEvent of a tracker event.
DaemonEvent ToDaemonEvent(const TrackEvent& e, const std::string& camera, double wall_time_of_frame);

}  // namespace umbra
