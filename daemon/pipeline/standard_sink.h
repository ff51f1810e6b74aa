// The sink the daemon and `umbra replay` use (daemon/pipeline/sink.h): the
// JSON Lines event log, hooks, map files with retention and a periodic
// status snapshot, under `dir` (events.jsonl, maps/, status.json). Every
// line carries this sink's run id; occluder ids continue after the highest
// one events.jsonl already holds for the camera, and events a previous run
// left open (a crash) get their end, reason "restart", at construction,
// before any new line. Called from the pipeline's thread only; not
// thread-safe.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "daemon/config.h"
#include "daemon/outputs.h"
#include "daemon/pipeline/sink.h"

namespace umbra {

class StandardSink final : public EventSink {
 public:
  StandardSink(const CameraConfig& camera, const std::string& dir);
  ~StandardSink() override;
  void OnEvent(const DaemonEvent& event) override;
  void OnFrame(const FrameResult& result, const PipelineView& view) override;
  void OnState(CameraState state, const PipelineView& view) override;

  double filter_latency_s = 0;  // as last reported by the pipeline
  CalibrationStatus calibration;  // the threshold's status as last reported by the pipeline
  // When set, status.json's "mqtt" object (StatusSnapshot::mqtt_json), asked at each status write.
  std::function<std::string()> mqtt_status;
  // When set, called with every frame's result (the pipeline's thread), after
  // filter_latency_s and calibration are updated: `umbra replay`'s scoring.
  std::function<void(const FrameResult&)> on_frame_result;
  const EventLog& event_log() const { return *log_; }
  long events_written() const { return events_written_; }  // events reported to OnEvent (not all may be in the file)
  // Retries the event log's queue; true if every line is in the file now.
  bool FinishEventLog();
  // Lines not in the file: still queued, or pushed out of the queue (only in the log).
  long event_lines_unwritten() const;
  const std::string& run_id() const { return run_id_; }
  // The last event exactly as it went to the event log (its run id, its id across restarts).
  const std::string& last_event_line() const { return last_event_; }
  long id_offset() const { return id_offset_; }  // added to the tracker's ids: they go on across restarts
  long restart_ends() const { return restart_ends_; }  // ends written for the previous run's open events

 private:
  // Writes status.json if status.interval_s passed since the last write, or `force`.
  void WriteStatus(const PipelineView& view, CameraState state, bool force);
  void WriteMap(const FrameResult& result, const PipelineView& view);

  CameraConfig camera_;
  std::string dir_;
  std::unique_ptr<EventLog> log_;
  std::unique_ptr<MapStore> maps_;
  std::unique_ptr<HookRunner> hooks_;
  LatencyWindow solve_ms_, frame_ms_;
  long events_written_ = 0, open_events_ = 0;
  std::string run_id_;
  long id_offset_ = 0;  // added to the tracker's ids
  long restart_ends_ = 0;
  std::string last_event_;
  double last_status_ = 0, fps_window_start_ = 0;
  long fps_frames_in_ = 0, fps_frames_solved_ = 0;
  double fps_in_ = 0, fps_solved_ = 0;
};

}  // namespace umbra
