// umbrad's outputs: the JSON Lines event log, the differential-map store with
// its retention, event hooks, the status snapshot, and two small helpers
// (latency percentiles, rate-limited warnings). All logging goes to the spdlog
// logger "umbrad" (created on stderr if the executable has not registered it).
//
// ---------------------------------------------------------------------------
// Event log schema (JSON Lines: one JSON object per line, UTF-8, '\n'-ended)
// ---------------------------------------------------------------------------
// field               type     present                    meaning
// type                string   always                     start | update | end | camera_lost |
//                                                          camera_found | rebaseline | camera_moved |
//                                                          unexplained_change
// id                  integer  start, update, end         occluder id, stable from start to end
// camera              string   always                     camera name from the config
// run                 string   when known                 this daemon run's id (random, one per
//                                                          camera start): tells restarts apart
// frame               integer  always (null = no frame)   frame index the event refers to
// time                string   always (null = unknown)    wall clock, ISO 8601 UTC with
//                                                          milliseconds: 2026-06-01T12:00:00.100Z
// monotonic_s         number   always                     monotonic clock (live) or the
//                                                          recording's timestamp, seconds
// azimuth_deg         number   start, update, end         blob centre, degrees; 0 = +X, 90 = +Y
//                                                          (counter-clockwise seen from above)
// elevation_deg       number   start, update, end         blob centre, degrees above the horizon
//                                                          (90 = zenith, +Z)
// extent_deg          number   start, update, end         blob angular diameter, degrees
// sign                string   start, update, end         "blocked" (light removed since the
//                                                          reference) | "revealed" (light added);
//                                                          null if undetermined
// score               number   start, update, end         detection score (noise-normalised) now
// scale_deg           number   start, update, end         distant: the sigma of the matched filter of the
//                                                          map the blob was found in (detection.smoothing_deg,
//                                                          or coarse_smoothing_deg: a large faint change);
//                                                          null when near
// kind                string   start, update, end         "near": an occluder standing on the ground a
//                                                          few metres away (estimator/near_field.h),
//                                                          "distant": a change of the environment
// distance_m          number   start, update, end         near: horizontal distance from the scene's
//                                                          origin, metres; null when distant
// position_m          [x, y]   start, update, end         near: ground position, metres; null when distant
// duration_s          number   end                        seconds from start to end
// peak_score          number   end                        highest score over the event
// peak_azimuth_deg    number   end                        blob centre at the peak score
// peak_elevation_deg  number   end                        blob centre at the peak score
// reason              string   end, when not the tracker  why the event ended: "restart" = its
//                              ending it                  start was left open by a daemon that
//                                                          stopped without ending it (a crash)
// score               number   unexplained_change         the region's residual excess, in standard
//                                                          deviations of the noise
// residual_ratio      number   unexplained_change         the region's mean r^2 / var (1 = noise)
// explained_fraction  number   unexplained_change         how much of the region's change the
//                                                          environment map explains (< max_explained)
// region_px           [numbers] unexplained_change        [u_min, v_min, u_max, v_max] native camera
//                                                          pixels of the strongest region (null = none)
// region_centroid_px  [numbers] unexplained_change        its residual-weighted centre [u, v]
// message             string   camera_lost, camera_found, human-readable reason
//                              rebaseline, camera_moved,
//                              unexplained_change
// Any number that is not finite is written as null (never NaN/Infinity).
// Consumers must ignore fields they do not know (new ones may be added).
// ---------------------------------------------------------------------------
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <sys/types.h>

#include "daemon/logging.h"

namespace spdlog {
class logger;
}

namespace umbra {

// One event as the daemon reports it (log line, hook environment, status).
struct DaemonEvent {
  std::string type;        // start | update | end | camera_lost | camera_found | rebaseline | camera_moved |
                           // unexplained_change
  long id = 0;             // occluder events: stable id; others 0
  std::string camera;      // camera name from the config
  long frame = -1;         // frame index (-1 = none)
  double wall_time = 0;    // seconds since the Unix epoch
  double monotonic_s = 0;  // seconds, monotonic clock (or the recording's timestamp)
  // Occluder events only (start/update/end). Directions follow
  // estimator/conventions.h; sign < 0 = blocked, > 0 = revealed, 0 = unknown.
  double azimuth_deg = 0, elevation_deg = 0, extent_deg = 0;
  int sign = 0;
  double score = 0;
  double scale_deg = 0;  // distant: the matched filter's sigma of the map the blob was found in
  // Near occluder (kind "near"): ground position and horizontal distance from the origin, metres.
  bool near = false;
  double distance_m = 0, position_x_m = 0, position_y_m = 0;
  // End only.
  double duration_s = 0, peak_score = 0;
  double peak_azimuth_deg = 0, peak_elevation_deg = 0;
  // unexplained_change only (daemon/pipeline/residual.h; its score is `score`):
  // the strongest unexplained image region's mean r^2 / var, the fraction of
  // the change the map explains there, and the region in native camera
  // pixels (inclusive box and chi2-weighted centroid; has_region false = none).
  double residual_ratio = 0, explained_fraction = 0;
  bool has_region = false;
  double region_u_min = 0, region_v_min = 0, region_u_max = 0, region_v_max = 0, region_u = 0, region_v = 0;
  std::string message;  // camera_lost/found/rebaseline/camera_moved/unexplained_change: human-readable reason
  std::string run;      // the daemon run's id ("" = not written)
  std::string reason;   // end only: why it ended when not by the tracker, e.g. "restart" ("" = not written)
};

// True for start/update/end (the types that carry an occluder).
bool IsOccluderEvent(const std::string& type);

// The event as one JSON line (no trailing newline) following the schema
// above: only the fields that apply to e.type (an unknown type gets the
// common fields, plus message when non-empty). Strings are escaped; invalid
// UTF-8 bytes become U+FFFD so the line is always valid JSON.
std::string EventToJson(const DaemonEvent& e);

// "2026-06-01T12:00:00.100Z" (UTC, milliseconds rounded to nearest). Returns
// "" for a non-finite time or one outside years 0..9999.
std::string IsoTimeUtc(double unix_seconds);
// Now, seconds since the Unix epoch (the system clock).
double NowUnix();

// A number as JSON: shortest text that reads back to the same double,
// "null" if not finite.
std::string JsonNumber(double v);
// A JSON string literal (with quotes), escaped as EventToJson does.
std::string JsonString(const std::string& s);

// What an existing event log says about one camera, for a daemon starting
// on it: the highest occluder id it used and the events it left open (a
// start, maybe updates, no end), each as its last start/update line read
// back (type, id, camera, run, frame, monotonic_s, directions, sign,
// score). Events are matched by (run, id). Only a regular file is read; a
// missing one gives an empty result; lines that are not ours are skipped.
struct EventLogHistory {
  long last_id = 0;
  std::vector<DaemonEvent> open;  // in the order they started
};
EventLogHistory ReadEventLogHistory(const std::string& path, const std::string& camera);

// A run id: 16 random hex digits. Thread-safe.
std::string NewRunId();

// Rate-limited warnings: at most one log line per `interval_s` per key.
// Thread-safe.
class RateLimitedLog {
 public:
  explicit RateLimitedLog(double interval_s = 10);
  // True if a line for `key` may be logged now; then *suppressed (if given)
  // receives how many calls were refused for this key since the last
  // allowed one, to be appended to the line ("(N similar suppressed)").
  bool ShouldLog(const std::string& key, long* suppressed);

 private:
  struct Entry {
    std::chrono::steady_clock::time_point last;
    long suppressed = 0;
  };
  double interval_s_;
  std::mutex mutex_;
  std::map<std::string, Entry> entries_;
};

// Append-only JSON Lines log. The file is opened with O_APPEND|O_CREAT (parent
// directories created) and never truncated; each line goes out with a single
// write(2) (no user-space buffering), optionally followed by fdatasync.
// Before each write the path is checked against the open file (device and
// inode), so a rotated/renamed/replaced file is reopened at the path.
// Any write or open failure (ENOSPC, EIO, EDQUOT, EACCES, ...) keeps the
// unwritten lines in a bounded in-memory queue, logs a rate-limited error and
// closes the file; every later Append first reopens and retries the queue in
// order, so nothing already reported is lost while space returns. When the
// queue is full the oldest queued line leaves it for the logger (logged in
// full at error level, so the journal keeps it) and is counted in dropped().
// A line cut short by a partial write is completed, never duplicated. On
// every open, a file whose last byte is not '\n' (a line torn by a crash,
// not ours to complete) is truncated back to its last '\n' first, logging
// how many bytes went.
// Never throws from Append. Thread-safe (one mutex).
class EventLog {
 public:
  static constexpr std::size_t kDefaultMaxPending = 100000;

  explicit EventLog(std::string path, bool sync = false, std::size_t max_pending = kDefaultMaxPending);
  ~EventLog();
  EventLog(const EventLog&) = delete;
  EventLog& operator=(const EventLog&) = delete;

  // Writes EventToJson(e) + '\n' after any queued lines. True if this line
  // (and so every queued one) reached the file; false if it was queued.
  bool Append(const DaemonEvent& e);
  // Same for a ready-made line (no newline; one is added).
  bool AppendLine(const std::string& line);
  // Retries the queue without adding a line (e.g. from a periodic timer).
  // True if the queue is empty afterwards.
  bool Flush();

  std::size_t pending() const;  // lines queued, not yet written
  long dropped() const;         // lines lost because the queue was full
  long written() const;         // lines written through since construction
  long torn_tails_dropped() const;  // torn last lines truncated at an open
  const std::string& path() const { return path_; }

 private:
  bool FlushLocked();   // requires mutex_
  bool EnsureOpenLocked();
  void CloseLocked();
  void ReportErrorLocked(const char* what, int err);
  void DropTornTail(int fd, off_t size);  // requires mutex_


  std::string path_;
  bool sync_;
  std::size_t max_pending_;
  mutable std::mutex mutex_;
  int fd_ = -1;
  dev_t dev_ = 0;
  ino_t ino_ = 0;
  std::deque<std::string> queue_;  // each ends with '\n'
  std::size_t front_written_ = 0;  // bytes of queue_.front() already in the file
  long dropped_ = 0;
  long written_ = 0;
  long torn_tails_dropped_ = 0;
  bool failing_ = false;  // an error was reported and not yet followed by a full flush
  RateLimitedLog rate_;
};

// Retention limits for MapStore.
struct RetentionOptions {
  long max_files = 1000;            // >= 1: files kept (the newest is always kept)
  long long max_bytes = 1LL << 30;  // >= 0: total bytes kept (the newest is always kept)
  // Empty if valid, else every violation, one per line.
  std::string Check() const;
};

// Differential map files the daemon writes, with retention that deletes ONLY
// files it wrote itself. The manifest DIR/.umbrad-manifest lists them, oldest
// first, one per line as "SIZE RELATIVE_PATH" (SIZE in bytes, the path
// relative to DIR, may contain spaces), under a "# umbrad manifest v1" line;
// it is rewritten atomically after every change. At construction the
// manifest is read back: entries whose files are gone, are not regular files
// or whose size changed are forgotten (never deleted); lines that are
// malformed or point outside DIR are ignored; retention is then enforced.
// Files in DIR that are not in the manifest are never touched.
// The constructor throws std::invalid_argument for bad options and
// std::runtime_error if DIR cannot be created; Add never throws (errors are
// logged, rate-limited). Thread-safe (one mutex).
class MapStore {
 public:
  static constexpr const char* kManifestName = ".umbrad-manifest";

  MapStore(std::string dir, RetentionOptions options);

  // Records a file just written (a path inside dir, absolute or relative to
  // the working directory, e.g. dir + "/000123.exr") and enforces retention,
  // deleting the oldest recorded files first. Re-adding a path updates its
  // size and makes it the newest. Paths outside dir, the manifest itself and
  // files that do not exist are refused with a warning.
  void Add(const std::string& path);

  long files() const;        // files recorded now
  long long bytes() const;   // their total size
  long deleted() const;      // files deleted by retention since construction
  const std::string& dir() const { return dir_; }
  std::string manifest_path() const;

 private:
  struct Entry {
    std::string relative;
    long long size = 0;
  };
  void LoadManifestLocked();
  void EnforceLocked();
  void SaveManifestLocked();
  // Relative path inside dir_ for `path`, or "" if it is not inside.
  std::string RelativeInside(const std::string& path) const;

  std::string dir_;
  std::string canonical_dir_;
  RetentionOptions options_;
  mutable std::mutex mutex_;
  std::deque<Entry> entries_;  // oldest first
  long long bytes_ = 0;
  long deleted_ = 0;
  bool manifest_dirty_ = false;
  RateLimitedLog rate_;
};

// Limits for HookRunner.
struct HookOptions {
  double timeout_s = 10;  // > 0: SIGTERM to the hook's process group after this, SIGKILL 2 s later
  int max_running = 4;    // >= 1: hooks running at once; further Run()s wait in a queue
  int max_queued = 1000;  // >= 0: hooks waiting for a slot; beyond that a Run() is dropped (counted, logged)
  // Empty if valid, else every violation, one per line.
  std::string Check() const;
};

// Runs event hooks: a command WITHOUT a shell (posix_spawnp; argv[0] is
// looked up in PATH), in its own process group, with the signal mask cleared
// and signal dispositions reset, stdin from /dev/null, stdout/stderr
// inherited, and the daemon's environment plus the event's fields:
//   UMBRA_EVENT_TYPE UMBRA_EVENT_ID UMBRA_CAMERA UMBRA_FRAME UMBRA_TIME
//   UMBRA_MONOTONIC_S UMBRA_AZIMUTH_DEG UMBRA_ELEVATION_DEG UMBRA_EXTENT_DEG
//   UMBRA_SIGN UMBRA_SCORE UMBRA_DURATION_S UMBRA_PEAK_SCORE UMBRA_MESSAGE
//   UMBRA_EVENT_JSON (the full log line)
// Every variable is always set; fields that do not apply to the event type
// (or are not finite) are empty strings. Numbers are written as in the JSON.
// Run() never blocks on the hook: a background thread reaps the children
// (waitpid on their pids only, never -1) and enforces the timeout. A Run()
// while max_running hooks run is queued (first in, first out) and started as
// soon as one ends; only when max_queued are already waiting is it dropped.
// The constructor throws std::invalid_argument for bad options. Run() never
// throws. Thread-safe.
class HookRunner {
 public:
  explicit HookRunner(HookOptions options = {});
  // Waits up to timeout_s for running hooks, then SIGKILLs their process
  // groups and reaps them.
  ~HookRunner();
  HookRunner(const HookRunner&) = delete;
  HookRunner& operator=(const HookRunner&) = delete;

  void Run(const std::vector<std::string>& argv, const DaemonEvent& e);

  // started: spawned; failed_to_start: spawn failed (e.g. no such program,
  // empty argv); timed_out: hit the timeout (SIGTERM sent); queued: had to
  // wait for a slot; dropped: refused because max_queued were waiting, or
  // still waiting at destruction; nonzero_exit: ended with a nonzero status
  // or a signal, not counting timed-out ones or those killed at destruction.
  struct Stats {
    long started = 0, failed_to_start = 0, timed_out = 0, dropped = 0, nonzero_exit = 0, queued = 0;
  };
  Stats stats() const;
  int running() const;
  int queued() const;  // waiting for a slot now
  // Returns when no hook is running or queued, or after max_seconds.
  void WaitIdle(double max_seconds);

  // The environment entries ("NAME=value") Run adds for `e`, in the order
  // listed above. Exposed for tests and documentation tools.
  static std::vector<std::string> EventEnvironment(const DaemonEvent& e);

 private:
  struct Child {
    pid_t pid = -1;
    std::string name;  // argv[0], for log lines
    std::chrono::steady_clock::time_point deadline;
    bool term_sent = false;
    std::chrono::steady_clock::time_point kill_at;
    bool kill_sent = false;
    bool shutdown_kill = false;  // SIGKILLed by the destructor: not counted as nonzero_exit
  };
  // A Run() waiting for a slot: everything needed to spawn it later.
  struct Pending {
    std::vector<std::string> argv;
    std::vector<std::string> environment;  // EventEnvironment(e)
    std::string event_type;                // for log lines
  };
  void ReaperLoop();
  void SpawnLocked(const Pending& p);  // requires mutex_; counts started / failed_to_start
  void StartQueuedLocked();            // requires mutex_: spawns queued hooks while slots are free

  HookOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;      // reaper: children added / stopping
  std::condition_variable idle_;      // WaitIdle: a child ended
  std::vector<Child> children_;
  std::deque<Pending> queue_;  // oldest first, at most options_.max_queued
  Stats stats_;
  bool stopping_ = false;
  RateLimitedLog rate_;
  std::thread reaper_;
};

// Status snapshot, e.g. STATE/status.json; written as one JSON object.
struct StatusSnapshot {
  std::string camera;
  std::string state;  // e.g. "starting", "running", "camera_lost", "camera_moved"
  double fps_in = 0, fps_solved = 0;
  long frames_in = 0, frames_solved = 0, frames_skipped = 0, frames_invalid = 0, frames_dropped = 0;
  long reconnects = 0, events = 0, open_events = 0;
  double solve_ms_p50 = 0, solve_ms_p99 = 0, frame_ms_p50 = 0, frame_ms_p99 = 0;
  double noise_sigma = 0, condition_estimate = 0, filter_latency_s = 0;
  // The detector's false-alarm promise: the per-map rate configured, the rate
  // measured on the null maps collected so far, the |z| threshold in use, how
  // it was set ("bonferroni", "gumbel", "empirical") and on how many maps;
  // null_z_sd: the sd of the maps' z about each texel's mean measured on
  // the event-free maps once the empirical null applies (maps are then
  // standardised by it), 1 before (docs/DETECTOR.md). With a coarse scale
  // (detection.coarse_smoothing_deg) the measured rate is the sum of the two
  // scales' and coarse_threshold_z its threshold (0: no coarse scale).
  double false_alarm_configured = 0, false_alarm_measured = 0, threshold_z = 0;
  std::string threshold_method;
  long null_maps = 0;
  double null_z_sd = 1;
  double coarse_threshold_z = 0;
  std::string last_event;  // a line from EventToJson (embedded as an object), or "" (null)
  // The MQTT publisher's {"connected":B,"queue_depth":N,"dropped":N} (embedded as "mqtt"), or "" (no key).
  std::string mqtt_json;
  // The whole process's memory (all cameras): resident set size, and the heap
  // in use (glibc mallinfo2: allocated chunks plus mmapped ones; what a leak
  // grows, where the resident size also moves with what the allocator keeps).
  double resident_mb = 0, heap_in_use_mb = 0;
  double updated_wall_time = 0;  // seconds since the Unix epoch
};

// This process's resident set size and heap in use, MB (0 where unknown).
void ProcessMemory(double* resident_mb, double* heap_in_use_mb);

// The snapshot as a JSON object (keys = the field names, plus "updated" as
// ISO 8601 UTC); non-finite numbers are null.
std::string StatusToJson(const StatusSnapshot& s);
// Writes StatusToJson(s) + '\n' to `path` atomically (PATH.tmp + rename;
// parent directories created). Never throws: a failure is logged
// (rate-limited) and the previous file stays.
void WriteStatusJson(const std::string& path, const StatusSnapshot& s);

// Percentiles over the last n samples (a ring buffer). Not thread-safe.
class LatencyWindow {
 public:
  explicit LatencyWindow(int n = 1000);  // n >= 1, else std::invalid_argument
  // Non-finite samples are ignored.
  void Add(double v);
  // p in [0, 100] (clamped), linear interpolation between order statistics
  // (numpy's default): for 1..100, p50 = 50.5 and p99 = 99.01. NaN if empty
  // or p is NaN.
  double Percentile(double p) const;
  long count() const;  // samples in the window (<= n)
  long total() const;  // samples added since construction

 private:
  std::vector<double> samples_;
  std::size_t capacity_;
  std::size_t next_ = 0;
  long total_ = 0;
};

}  // namespace umbra
