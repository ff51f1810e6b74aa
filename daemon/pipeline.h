// umbrad's per-camera pipeline (docs/ARCHITECTURE.md walks one frame through
// it): from capture to an event line, a frame goes through these stages, in
// this order, each a type of its own under daemon/pipeline/:
//   capture       capture.h       a thread reads the FrameSource into a bounded queue of
//                                 SourceMessage: frames, CameraLost / CameraFound, SourceEnded
//   preprocess    preprocess.h    linearise, undistort, area-average to the model image, gather
//                                 the kept pixels; unusable frames are dropped with a reason
//   reference     reference.h     fixed, file, ema (frozen while anything is detected) or lag;
//                                 the first frames also estimate each pixel's noise, which
//                                 event-free frames keep updating
//   camera moved  camera_moved.h  every check_every frames the image's shift against the
//                                 reference; a move ends events and (camera_moved.resume)
//                                 rebuilds the reference on the new view, else
//                                 reference; beyond the threshold occluder events stop
//   gain          gain.h          g = median(y / y_ref); |g - 1| beyond rebaseline_fraction
//                                 is a light switch: events end, the reference restarts
//   solve         solve.h         dx = B^-1 A^T (y - g y_ref), reference-excluded pixels
//                                 folded out of the model once
//   residual      residual.h      does the map explain the change? If not: one
//                                 unexplained_change event, the frame's blobs withheld
//   filter        filter.h        the matched filter over the sphere and the temporal filter
//                                 (none, mean, Kalman) with its propagated variance
//   calibrate     calibrate.h     the per-map threshold measured on null maps: the reference's
//                                 leave-one-out maps, then the event-free frames' filtered maps
//   detect        detect.h        z = dx / sigma at that threshold, blobs on the sphere
//   track         track.h         blobs into start/update/end events with stable ids
//   sinks         sink.h          EventSink: event lines, a per-frame view, state changes;
//                 standard_sink.h the event log, hooks, maps and status.json
// CameraPipeline::Process walks one frame through preprocess .. track;
// RunCamera joins capture, the pipeline and a sink. Thread-compatible: one
// pipeline is driven from one thread.
#pragma once

#include <atomic>
#include <deque>
#include <memory>
#include <functional>
#include <string>
#include <vector>

#include "daemon/config.h"
#include "daemon/outputs.h"
#include "daemon/pipeline/calibrate.h"
#include "daemon/pipeline/camera_moved.h"
#include "daemon/pipeline/detect.h"
#include "daemon/pipeline/filter.h"
#include "daemon/pipeline/frame_result.h"
#include "daemon/pipeline/gain.h"
#include "daemon/pipeline/preprocess.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/residual.h"
#include "daemon/pipeline/sink.h"
#include "daemon/pipeline/solve.h"
#include "daemon/pipeline/standard_sink.h"
#include "daemon/pipeline/track.h"
#include "daemon/source.h"
#include "estimator/model.h"
#include "estimator/near_field.h"

namespace umbra {

// Loads camera.model if it is up to date with camera.scene (or no scene is
// given), else builds it from the scene (progress logged through
// `progress`) and saves it to camera.model, or to STATE/model.umbramdl when
// no model path is configured. Throws on failure, naming the file.
// With `albedo: {refresh: true}` the scene must be white (every surface's
// albedo 1, else a std::runtime_error naming them), and the refresh's
// STATE/albedo/albedo.model is loaded instead when it was made from this
// scene's white model (daemon/pipeline/albedo_refresh.h).
Model LoadOrBuildModel(const CameraConfig& camera, const std::string& state_dir,
                       const std::function<void(const std::string&)>& progress);
// The file LoadOrBuildModel loads or builds the scene's model into:
// camera.model, else STATE/model.umbramdl.
std::string SceneModelPath(const CameraConfig& camera, const std::string& state_dir);

// umbra's cache directory: $UMBRA_CACHE_DIR if set (empty = no cache),
// else systemd's $CACHE_DIRECTORY (the unit's CacheDirectory=), else
// $XDG_CACHE_HOME/umbra, else $HOME/.cache/umbra, else none ("").
std::string DefaultCacheDirectory();

class CameraPipeline {
 public:
  // The model is moved in; the noise propagation is precomputed here (about a
  // second), or read from noise_cache_dir when a start before saved it there
  // (FilterStage). Throws (naming the file) if policy file's reference cannot be loaded.
  CameraPipeline(const CameraConfig& camera, Model model, const std::string& noise_cache_dir = {});
  CameraPipeline(const CameraPipeline&) = delete;  // the solve stage points at model_
  CameraPipeline& operator=(const CameraPipeline&) = delete;

  FrameResult Process(const SourceFrame& frame);
  // The next frames, to be given to Process in this order next (a recording
  // replayed as fast as possible): preprocesses them now and, with a fixed
  // or file reference, solves their maps in one batch
  // (SolveDifferentialBatch). Process then uses each frame's batch map only
  // if its right-hand side turned out the same bits with the model
  // unchanged, so the results are the frame-by-frame path's; a frame that
  // does not come next, or a changed state (a rebaseline, a moved camera, a
  // noise refresh that clips differently), falls back to its own solve.
  void Prefetch(const std::vector<SourceFrame>& frames);
  // Ends every open event (shutdown, camera loss, reconfiguration).
  std::vector<TrackEvent> EndAll(long frame, double time_s);
  // Forgets the reference (camera found again, camera moved): the next frames rebuild it.
  void ResetReference();

  // The source's nominal frame rate (latency in seconds, the EMA's rate); default camera.fps, else 10.
  void set_fps(double fps) { if (fps > 0) fps_ = fps; }
  const Model& model() const { return model_; }
  const PipelineCounters& counters() const { return counters_; }
  bool events_open() const { return track_.active(); }
  bool camera_moved() const { return moved_.moved(); }  // no occluder events until ResetReference
  // The moves' shifts summed since start (native pixels): what the model's alignment is off by.
  double offset_x_px() const { return offset_x_px_; }
  double offset_y_px() const { return offset_y_px_; }
  // The shift threshold in use: the configured one, raised by the reference frames' own shift noise.
  double moved_threshold_px() const { return moved_.null().threshold_px > 0 ? moved_.null().threshold_px : camera_.moved_threshold_px; }
  double filter_latency_s() const { return filter_.latency_frames() / fps_; }
  double noise_sigma() const { return sigma_median_; }  // median per-pixel noise sigma (0 before the reference)
  // The configured and measured per-map false-alarm rates and the threshold in use.
  // With a coarse scale: the fine scale's status, with the configured rate
  // the whole (both scales') one, the measured rate the sum of the two
  // scales' (the union's bound) and the coarse threshold in coarse_threshold_z.
  CalibrationStatus calibration() const;
  // What a sink may see now (the capture side's counters left 0).
  PipelineView View() const;

 private:
  // A frame of Prefetch: its preprocessing and, if it was batched, its map.
  struct Prefetched {
    long index = 0;
    double timestamp_s = 0;
    bool usable = false;
    PreparedFrame prepared;
    std::string why_invalid;
    bool solved = false;
    BatchedSolve solve;
    bool gain_known = false;  // gain measured by SolveAhead against reference generation gain_generation
    std::uint64_t gain_generation = 0;
    GainResult gain;
    double undo_x_px = 0, undo_y_px = 0;  // the sub-pixel compensation it was prepared with
  };
  // Preprocess with the camera-moved check's sub-pixel compensation undone
  // (CameraMovedCheck::Undo); check_timestamp false: a frame prepared once
  // already (prefetched with another compensation) is prepared again.
  bool PrepareFrame(const SourceFrame& frame, PreparedFrame* out, std::string* why, bool check_timestamp = true);
  // Solves in one batch `first` (a right-hand side of the frame in hand, if
  // not null; its map into *first_out) and every prefetched frame whose
  // right-hand side is not the one its map was solved for (never solved, or
  // changed since: a noise refresh moved the clip). false: nothing solved.
  bool SolveAhead(const Eigen::VectorXf* first = nullptr, BatchedSolve* first_out = nullptr);
  // Whether frames can be solved ahead now (a reference that stays put, one channel, no irls).
  bool CanSolveAhead() const;

  FrameResult& Invalid(FrameResult& r, std::string why);
  // A frame while the reference is collected; completes it on the last one.
  void CollectReference(const SourceFrame& frame, const PreparedFrame& prepared, FrameResult& r);
  void FinishReference();
  // The map's variances from the reference stage's per-pixel noise now (and noise_sigma()).
  void RefreshVariances();
  // At reference completion (detection.tail_factors): tail_factor_ from the
  // reference's leave-one-out differences, then RefreshVariances.
  void MeasureTailFactorsOfReference();
  // At reference completion, with gain compensation and a fixed (or file)
  // reference: the reference frame's own map to the filters, for the maps
  // without the gain compensation (FilterStage::SetReferenceMap). A reference
  // that changes per frame (ema, lag) gets none: blobs are not tested so.
  void MapOfReference();
  // The coarse scale's part of a calibration log line (empty without one).
  std::string CoarseNote(const CalibrationStatus& cal) const;
  // The threshold's log line when the calibration's method changed (and every 1000 solved frames).
  void LogCalibration(long frame);
  // The residual test's outcome into r, and the unexplained episode's start and end.
  void NoteResidual(const ResidualCheck& check, const SourceFrame& frame, FrameResult& r);
  // near_field: the model of the camera's scene (constructor; off, with the
  // reason logged, without a scene, with another scene hash or a colour
  // model), its environment at each reference completion, and the fit of a
  // frame (Process: an accepted near change is taken out of what the
  // temporal filter integrates, and its blob leads the frame's blobs).
  struct NearChange {
    Eigen::MatrixXf dy;  // [kept_pixels x 1], folded pixels 0
    Eigen::MatrixXd dx;  // its distant map, [kept_texels x 1]
    Blob blob;           // the near blob
  };
  void SetUpNearField();
  void NearFieldOfReference();
  // Fits the frame if a blocked blob of seed_blobs (or a near occluder in
  // the last event_gap frames) seeds it; true if the fit is accepted as near
  // (*accepted filled). The fit is recorded in r either way.
  bool ApplyNearField(const SourceFrame& frame, const SolveOutcome& solved, const std::vector<std::uint8_t>& valid,
                      const std::vector<Blob>& seed_blobs, double threshold_z, FrameResult& r, NearChange* accepted);

  CameraConfig camera_;
  Model model_;
  double fps_ = 10;
  Preprocessor preprocess_;
  ReferenceStage reference_;
  CameraMovedCheck moved_;
  double offset_x_px_ = 0, offset_y_px_ = 0;  // the moves' shifts summed: how far the view is off the model's
  double last_offset_reminder_s_ = 0;          // frame time of the last "still moved" log line
  GainOptions gain_;
  SolveStage solve_;
  ResidualStage residual_;
  int explained_run_ = 0;        // solved frames since the last unexplained one
  int unexplained_run_ = 0;      // unexplained frames in a row
  bool unexplained_open_ = false;  // an unexplained change is going on (ends after events.event_gap explained frames)
  FilterStage filter_;
  CalibrationStage calibration_;
  DetectStage detect_;
  // detection.coarse_smoothing_deg > 0: the coarse scale's matched filter
  // and calibration (its own propagated variance, null maps, empirical null
  // and threshold, at half the configured rate; the fine scale has the
  // other half, so a noise-only map alarms at either with at most the
  // configured rate). Null when off.
  std::unique_ptr<FilterStage> coarse_filter_;
  std::unique_ptr<CalibrationStage> coarse_calibration_;
  static constexpr double kCoarseCutSigmas = 2;  // the coarse S's support (SphereSmoothing)
  TrackStage track_;
  double sigma_median_ = 0;
  std::unique_ptr<NearFieldModel> near_;  // null: near_field off
  bool near_environment_fixed_ = false;   // near_field.environment given: not re-estimated per reference
  Eigen::VectorXd near_weight_;           // per kept pixel 1 / Var(dy_i) (with its tail factor), 0 = unused
  static constexpr double kNearModelError = 0.2;  // relative error of a near change's prediction (ApplyNearField)
  long last_near_frame_ = -1000000;       // the last frame accepted as near, and its azimuth
  double last_near_azimuth_deg_ = 0;
  Eigen::VectorXd tail_factor_;  // per kept pixel, >= 1, for the map's variance (empty: none)
  // Only an excess beyond this many standard errors of the pooled mean square counts.
  static constexpr double kTailSignificance = 2.0;
  PipelineCounters counters_;
  std::string last_threshold_method_;  // the calibration's method last logged
  bool last_standardised_ = false;     // the empirical null applied at the last log
  std::deque<Prefetched> prefetched_;  // Prefetch's frames not yet processed, in order
  std::uint64_t reference_generation_ = 0;  // a new one whenever the reference is reset or completed
};

struct RunOptions {
  // Called once the model is ready and the first good frame arrived (sd_notify READY=1).
  std::function<void()> on_ready;
  // Called for every good frame (the watchdog) and with status text.
  std::function<void()> on_frame;
  std::function<void(const std::string&)> on_status;
  // A recording replayed as fast as possible (not live, not paced): frames
  // go to CameraPipeline::Prefetch this many at a time, their maps solved
  // in one batch. 1 = frame by frame (what a live camera always gets).
  int batch_frames = 16;
  // Where the noise propagation is cached between starts (empty: not cached).
  std::string noise_cache_dir = DefaultCacheDirectory();
};

// Runs one camera until the recording ends or `stop` is raised: a capture
// thread (daemon/pipeline/capture.h), the pipeline on the calling thread.
// CameraLost ends open events and emits camera_lost; CameraFound emits
// camera_found and rebuilds the reference. On return every started event
// has its end in the sink. Returns 0.
int RunCamera(const CameraConfig& camera, Model model, FrameSource* source, EventSink* sink,
              const std::atomic<bool>& stop, const RunOptions& options = {});

}  // namespace umbra
