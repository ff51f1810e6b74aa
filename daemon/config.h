// The daemon configuration: one YAML file for every camera umbrad watches,
// strictly checked (io/strict_yaml.h). `defaults:` holds shared settings and
// each entry of `cameras:` may override any of them, key by key: a camera's
// `detection: {false_alarm: 1e-4}` replaces that one key and keeps the other
// detection defaults (lists such as hook commands are replaced whole;
// v4l2.controls merge by control name). Relative paths (state_dir, scene,
// model, reference.file, a source that is not v4l2:) resolve against the
// config file's directory; the loaded config holds absolute paths. Files are
// not opened here: a missing scene is reported when the pipeline loads it.
//
// Every closed set (log_level, reference.policy, filter.kind, maps.write) is
// an enum here, parsed once; the option structs the pipeline hands to the
// estimator and to V4L2 capture (FilterOptions, DetectionOptions,
// TrackerOptions, V4l2Options) are embedded as they are, and their Check()
// runs at load, so `umbrad --check-config` accepts exactly what runs.
//
// Every error is a ConfigError "FILE:LINE: KEY: what is wrong" with dotted
// keys such as `cameras[0].reference.policy` or `defaults.detection.false_alarm`;
// the first error is thrown. The schema (every key optional unless marked):
//
//   state_dir: /var/lib/umbrad    # top level only; default $STATE_DIRECTORY (systemd; its first entry)
//                                 # else ./umbrad-state (of the working directory); per camera NAME/
//   log_level: info               # trace|debug|info|warn|error
//   defaults:
//     scene: scene.yaml           # scene and/or model; at least one after merging. With both,
//     model: demo.model           #   model is the cache to load, or to build from the scene into
//     source: v4l2:/dev/video0    # v4l2:DEVICE | rtsp://... | http(s)://... (MJPEG; daemon/ip_source.h) |
//                                 #   recording dir | recording.yaml | image dir | video file
//     credentials_file: cam.cred  # IP sources: one line user:password put into the URL at open time
//                                 #   (never logged); must exist; "" = none
//     fps: 0                      # >= 0; recordings: override the recorded rate (0 = as recorded);
//                                 #   v4l2: requested rate (0 = the driver's)
//     realtime: false             # recordings: pace at fps (true) or run as fast as possible
//     loop: false                 # recordings: start over at the end
//     v4l2:
//       width: 640                # [1, 65536] pixels
//       height: 480
//       format: auto              # auto | GREY | Y16 | YUYV | MJPG (the formats umbrad decodes)
//       buffers: 4                # [1, 32] mmap buffers
//       timeout_s: 2              # > 0: no frame for this long = camera lost
//       manual_exposure: true     # turn auto exposure/gain/white balance off before `controls`
//       controls: {exposure_absolute: 200, gain: 0, "0x009a0902": 1}   # name ([a-z0-9_]+) or
//                                 #   numeric id (0x hex) -> integer; applied in file order
//     reconnect: {initial_s: 0.5, max_s: 30}   # back-off between reopen attempts, 0 < initial_s <= max_s
//     reference:
//       policy: fixed             # fixed (mean of the first `frames`) | file | ema | lag
//       frames: 10                # >= 1
//       file: ref.png             # required by policy file
//       time_constant_s: 60       # > 0 (ema)
//       lag_frames: 30            # >= 1 (lag: compare with the frame this many frames back)
//     gain: {compensate: true, rebaseline_fraction: 0.25}   # > 0: |gain - 1| above it = global
//                                 #   light jump (lights switched): re-baseline the reference
//     filter: {kind: kalman, window: 8, process_noise: 0.05}   # none|mean|kalman; window in [1, 100000];
//                                 #   process_noise > 0
//     detection: {false_alarm: 1.0e-3, min_texels: 1, smoothing_deg: 5}   # false_alarm in (0, 1) per map;
//                                   # min_texels >= 1; smoothing_deg in [0, 45]: Gaussian sigma of the
//                                   # matched filter over the sphere before thresholding (0 = none)
//     detection: {coarse_smoothing_deg: 20, coarse_revealed: false}
//                                   # coarse_smoothing_deg: 0 = off, else in (smoothing_deg, 45]: a
//                                   # second map smoothed at this sigma is thresholded too (its own
//                                   # variance, null and threshold), so a large faint change is seen;
//                                   # the configured false_alarm is split evenly between the two
//                                   # scales; coarse_revealed: its revealed blobs too (false: blocked only)
//     detection: {robust: clip, robust_sigma: 4}   # none|clip|irls: the solve's robust step
//                                   # (daemon/pipeline/solve.h; clip costs O(pixels), irls about 2
//                                   # solves per pass); robust_sigma > 0: where it starts, in sigma
//     detection: {calibrate: true, min_fit_samples: 5, max_below_bonferroni: 0, null_guard_frames: 25}
//                                   # calibrate: measure the per-map threshold on null maps (the
//                                   # reference's leave-one-out maps, then event-free frames;
//                                   # estimator/null_calibration.h) instead of Bonferroni alone;
//                                   # min_fit_samples >= 2 maps before the extreme-value fit (5: the
//                                   # reference's own leave-one-out maps suffice - with fewer, a
//                                   # camera whose every frame alarms never gets an event-free map
//                                   # to learn from); max_below_bonferroni >= 0 (z): how far below
//                                   # the Bonferroni threshold the measured one may go (0: Bonferroni
//                                   # is the floor; below it recordings/demo/walk gained side events); null_guard_frames >= 0: a
//                                   # live frame is a null map only with no event open this many
//                                   # frames before and after it
//     detection: {empirical_null: true, empirical_null_window: 500}
//                                   # per texel, the mean and sd of z over the null maps (the
//                                   # live event-free ones) standardise every live map once 20
//                                   # are in (daemon/pipeline/calibrate.h): the model's variance
//                                   # is then only the prior; window >= 20 maps of memory
//     detection: {tail_factors: true}  # scale each pixel's variance in the map's propagated variance
//                                   # by the mean square of the reference's leave-one-out differences
//                                   # over its robust variance (3x3, >= 1; daemon/pipeline/reference.h
//                                   # MeasureTailFactors): heavy-tailed noise then gets the map
//                                   # variance it has
//     noise: {prior_frames: 4, forgetting: 0.99, clip_sigma: 3, refresh_every: 10}
//                                 # the per-pixel noise (estimator/pixel_noise.h), from the reference
//                                 #   frames' luminance: prior_frames >= 0 pseudo-frames of the global
//                                 #   var = a y + b fit in each pixel's estimate; forgetting in (0, 1]
//                                 #   the weight of the past per event-free frame (no event open, no
//                                 #   blob; memory about 1 / (1 - forgetting) frames); clip_sigma > 0
//                                 #   winsorises an update at that many sigma; refresh_every >= 1:
//                                 #   event-free frames between re-propagations of the variances to
//                                 #   the map (each about a third of a frame's solve)
//     events: {min_frames: 3, event_gap: 5, gate_deg: 25, near_gate_m: 1}   # min_frames >= 1, event_gap >= 1
//                                 #   (frames without a match that end an event), gate_deg in (0, 180],
//                                 #   near_gate_m > 0: two near blobs this close on the ground match
//     maps: {write: events, every: 10, max_files: 2000, max_bytes: 1073741824}
//                                 # none|all|every|events; every, max_files, max_bytes >= 1
//     hooks: {on_start: [/usr/bin/notify, --x], on_end: [], on_camera_lost: [], on_camera_found: [],
//             timeout_s: 10}      # argv lists ([] = none); timeout_s > 0
//     status: {interval_s: 5}     # > 0
//     queue: {max_frames: 16}     # >= 1; when full, frames are skipped (counted). 16: the
//                                 # reference's completion (fold, tail factors, null maps: about
//                                 # 0.2 s, more with several cameras on 2 cores) is then absorbed
//                                 # at 25 fps instead of skipping frames; 4 skipped 1-5 frames a
//                                 # camera with four cameras (docs/THROUGHPUT.md)
//     camera_moved: {check_every: 10, threshold_px: 1.0, resume: true}   # check_every >= 1 frames;
//                                 #   threshold_px > 0; resume: after a move, rebuild the reference on
//                                 #   the new view and detect again (false: no occluder events until a
//                                 #   restart); either way the move is reported and logged again every
//                                 #   10 minutes while the view is off the model's
//     camera_moved: {compensate: true}  # a shift below threshold_px is registered (ECC) at each check
//                                 #   and undone on every frame until the next one
//                                 #   (daemon/pipeline/camera_moved.h); false: frames as they come
//     unexplained: {enabled: true, max_explained: 0.5, region_level: 10, min_region_pixels: 4, min_score: 10,
//                   min_frames: 2}   # min_frames >= 1: unexplained frames in a row before the event
//                                 # the residual test (daemon/pipeline/residual.h): an image region
//                                 #   (min_region_pixels >= 1 pixels at r^2 / var >= region_level > 0,
//                                 #   its excess >= min_score > 0 standard deviations) where the map
//                                 #   explains less than max_explained in (0, 1] of the change is one
//                                 #   unexplained_change event, not environment blobs
//     near_field: {enabled: false, height_m: 1.75, radius_m: 0.225, min_distance_m: 1, max_distance_m: 10,
//                  min_log_lr: 10, min_amplitude: 0.7, max_amplitude: 1.4, environment: sky.exr,
//                  environment_scale: 1}
//                                 # near occluders (estimator/near_field.h, docs/NEAR_FIELD.md): on a
//                                 #   frame with a blocked blob, a capsule (a person: height_m, radius_m)
//                                 #   standing on the ground min_distance_m..max_distance_m from the
//                                 #   origin is fitted; if it beats the best distant explanation by a
//                                 #   log likelihood ratio >= min_log_lr and scores at least the map's
//                                 #   threshold, the frame reports one `kind: near` blob with its
//                                 #   position, and only the distant blobs the near change leaves.
//                                 #   Needs the camera's scene (its geometry) and a one-channel model.
//                                 #   environment (optional): an EXR of the sky at the model's env size,
//                                 #   in the model's units, times environment_scale, used instead of the
//                                 #   reference's absolute estimate. Experimental, off by default
//                                 #   (docs/NEAR_FIELD.md: what it does not meet yet)
//     albedo: {refresh: false, frames: 4, sample_every_s: 600, quiet_frames: 25, min_diversity: 0.05,
//              every_s: 21600, iterations: 30, mean_albedo: 0.5, min_improvement: 0.01}
//                                 # the albedo refresh (daemon/pipeline/albedo_refresh.h, docs/ALBEDO.md):
//                                 #   needs `scene:` with one uniform grey albedo on every surface. Event-free
//                                 #   frames (no event open or blob in the last quiet_frames >= 1 frames),
//                                 #   one per sample_every_s > 0 of the source's time, go into a ring of
//                                 #   frames >= 2 kept as different in lighting as it can be; once its
//                                 #   lighting diversity reaches min_diversity in [0, 1] and every_s > 0
//                                 #   (wall clock) passed since the last refresh, a low-priority thread
//                                 #   runs `umbra albedo`'s alternation (at most iterations >= 1
//                                 #   updates, the mean albedo convention mean_albedo in (0, 1]) from
//                                 #   the current albedo; the
//                                 #   result is kept if the ring's relative residual drops by at least
//                                 #   min_improvement in [0, 1), saved as NAME/albedo/albedo.model, and
//                                 #   the camera restarts on it once no event is open
//   cameras:                      # required, non-empty
//     - name: front               # required, unique, [A-Za-z0-9_-]+
//       source: v4l2:/dev/video0  # after merging every camera needs a source; two cameras may
//                                 #   not share one V4L2 device
//       reference: {policy: ema}  # any defaults key
//       mqtt: {publish_maps: true}  # (also in defaults) overrides the top-level mqtt.publish_maps;
//                                 #   needs the top-level mqtt: section
//   mqtt:                         # top level only; absent = no MQTT at all (docs/MONITORING.md)
//     host: localhost             # the broker
//     port: 1883                  # [1, 65535]
//     client_id: umbrad           # non-empty
//     username: umbrad            # optional; password_file (optional) holds its password, first line
//     password_file: /etc/umbrad/mqtt.password   # must exist; read at start, never logged
//     tls: {ca_file: ca.pem, cert_file: c.pem, key_file: c.key}   # optional; ca_file required in it,
//                                 #   cert_file and key_file together; every file must exist
//     topic_prefix: umbra         # PREFIX/available, PREFIX/CAMERA/{events,state,diff}; no + # or spaces
//     qos: 1                      # 0 | 1 | 2: the events' QoS (state and discovery use 1)
//     retain_state: true          # PREFIX/CAMERA/state is retained
//     publish_maps: false         # the latest differential preview PNG on PREFIX/CAMERA/diff (<= 1/s)
//     discovery_prefix: ""        # "" = no Home Assistant discovery; "homeassistant" to publish it
//     queue_max: 10000            # >= 1 event lines kept while the broker is unreachable
//   metrics: {listen: 127.0.0.1:9478}   # top level only; absent = no HTTP server. HOST:PORT, port
//                                 #   [0, 65535] (0 = any free port, logged): GET /metrics (Prometheus)
//   http: {listen: 127.0.0.1:8478, password_file: ""}   # top level only; absent = no web view
//                                 #   (docs/WEB.md). listen as metrics.listen (the same address = one
//                                 #   server for both); password_file: user:password lines = HTTP
//                                 #   basic auth, must exist; "" = none
//
// Thread-compatible; LoadDaemonConfig reads $STATE_DIRECTORY.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "daemon/v4l2_capture.h"
#include "estimator/detector.h"
#include "estimator/near_field.h"
#include "estimator/null_calibration.h"
#include "estimator/pixel_noise.h"
#include "io/config_error.h"

namespace umbra {

enum class ReferencePolicy { kFixed, kFile, kEma, kLag };
enum class MapsWrite { kNone, kAll, kEvery, kEvents };  // which filtered maps are written (see `maps:`)
enum class LogLevel { kTrace, kDebug, kInfo, kWarn, kError };
// The solve's robust step (daemon/pipeline/solve.h): none, clip (winsorise
// isolated outliers, O(pixels)) or irls (estimator/robust.h RobustSolve).
enum class RobustMode { kNone, kClip, kIrls };

// The spelling in the file: "fixed", "file", "ema", "lag"; "none", "all",
// "every", "events"; "none", "mean", "kalman"; "trace" ... "error".
const char* ReferencePolicyName(ReferencePolicy policy);
const char* MapsWriteName(MapsWrite write);
const char* FilterKindName(FilterOptions::Kind kind);
const char* LogLevelName(LogLevel level);
const char* RobustModeName(RobustMode mode);  // "none", "clip", "irls"
// The filter kind spelled `name` ("none", "mean", "kalman"); false for anything else.
bool ParseFilterKind(const std::string& name, FilterOptions::Kind* kind);

// `unexplained:` the test of the solve's residual (daemon/pipeline/residual.h).
struct UnexplainedOptions {
  bool enabled = true;
  double max_explained = 0.5;  // a region is unexplained if the map explains less than this fraction of dy there, (0, 1]
  // r^2 / var (and its 3x3 mean) that marks a pixel of a region, > 0: under
  // Gaussian noise a 3x3 mean of 10 has p ~ 1e-11 per window; a box in view
  // reaches hundreds.
  double region_level = 10;
  int min_region_pixels = 4;  // pixels at region_level of their own in a region, >= 1
  // The region's excess (chi2 - n) / sqrt(n (kurtosis - 1)) at least this, > 0:
  // on 200 noise-only 512-spp path-traced frames the strongest noise regions
  // reached 7; a 15 cm box in view scored 175.
  double min_score = 10;
  // Unexplained frames in a row before the event, >= 1 (their blobs are withheld from the first):
  // a change in the scene lasts; on null200 one noise cluster (score 11.5) did not come back.
  int min_frames = 2;
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// `near_field:` near occluders (estimator/near_field.h).
struct NearFieldConfig {
  // Off by default: on the bundled walk it does not yet meet its targets
  // and costs about a second per fitted frame (docs/NEAR_FIELD.md).
  bool enabled = false;
  NearFieldOptions model;
  // The near explanation must beat the distant one by this log likelihood
  // ratio, > 0 (docs/NEAR_FIELD.md has what composited distant occluders reach).
  double min_log_lr = 10;
  // The environment behind the occluder: empty = the reference's absolute
  // estimate (at each reference completion); else an EXR at the model's env
  // resolution in the model's units (radiance that produces this image
  // value), times environment_scale (> 0): a survey of the site's sky.
  std::string environment;
  double environment_scale = 1;
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// `albedo:` the daemon's albedo refresh (daemon/pipeline/albedo_refresh.h).
struct AlbedoRefreshOptions {
  bool refresh = false;
  int frames = 4;                 // the ring's size, >= 2
  double sample_every_s = 600;    // source time between two sampled frames, > 0
  int quiet_frames = 25;          // no event open and no blob this many frames before a sample or the swap, >= 1
  double min_diversity = 0.05;    // the ring's LightingDiversity before a refresh, [0, 1]
  double every_s = 21600;         // wall-clock time between refreshes, > 0 (remembered across restarts)
  int iterations = 30;            // at most this many albedo updates per refresh (a change below 1e-3 stops it), >= 1
  double mean_albedo = 0.5;       // the scale convention, (0, 1]
  double min_improvement = 0.01;  // the relative residual must drop by this fraction, [0, 1)
  std::vector<std::string> Check() const;  // every violation; empty = fine
};

// One camera's settings after merging defaults; units in the names. See the schema above.
struct CameraConfig {
  std::string name;
  std::string scene;   // absolute path or empty
  std::string model;   // absolute path or empty (at least one of scene / model is set)
  std::string source;  // "v4l2:DEVICE", an rtsp:// / http(s):// URL, or an absolute path
  std::string credentials_file;  // IP sources: absolute path of the user:password file, or empty
  std::string state_dir;  // DaemonConfig::state_dir / name
  double fps = 0;
  bool realtime = false, loop = false;
  // The V4L2 capture settings (`v4l2:` and `reconnect:`). `device` and
  // `fps` stay empty here: they come from `source` and `fps` (v4l2_options()).
  V4l2Options v4l2;
  ReferencePolicy reference = ReferencePolicy::kFixed;
  int reference_frames = 10;
  std::string reference_file;  // absolute path; set when reference == kFile
  double reference_time_constant_s = 60;
  int reference_lag_frames = 30;
  bool gain_compensate = true;
  double rebaseline_fraction = 0.25;
  FilterOptions filter;        // `filter:` (kalman, window 8, process_noise 0.05)
  DetectionOptions detection;  // `detection:` false_alarm (per map) and min_texels; eight_connected is not configurable
  double smoothing_deg = 5;    // `detection.smoothing_deg`: the matched filter's sigma, degrees
  // `detection.coarse_smoothing_deg`: a second, coarser matched filter (0 =
  // off). A large occluder changes many texels a little: at 5 deg no texel
  // of distant_walk_wide's path-traced maps reached the threshold, at 20 deg
  // the change stood at z 7-14 (docs/DETECTOR.md "Two scales").
  double coarse_smoothing_deg = 20;
  // `detection.coarse_revealed`: the coarse scale reports revealed blobs too
  // (false: blocked only; docs/DETECTOR.md "Two scales").
  bool coarse_revealed = false;
  RobustMode robust = RobustMode::kClip;  // `detection.robust`
  double robust_sigma = 4;     // `detection.robust_sigma`: clip / Huber point, in sigma of dy
  bool calibrate = true;       // `detection.calibrate`: the threshold measured on null maps
  bool tail_factors = true;    // `detection.tail_factors`: measured mean-square factors in the propagated variance
  // `detection.min_fit_samples`, `detection.max_below_bonferroni` (defaults
  // 5 and 0, see the schema); its false_alarm is detection.false_alarm (set
  // at load), the rest the estimator's defaults.
  NullCalibrationOptions calibration = [] {
    NullCalibrationOptions o;
    o.min_fit_samples = 5;
    o.max_below_bonferroni = 0;
    return o;
  }();
  int null_guard_frames = 25;  // `detection.null_guard_frames`
  EmpiricalNullOptions empirical_null;  // `detection.empirical_null`, `detection.empirical_null_window`
  UnexplainedOptions unexplained;  // `unexplained:`
  NearFieldConfig near_field;      // `near_field:`
  AlbedoRefreshOptions albedo;     // `albedo:`
  PixelNoiseOptions noise;     // `noise:` prior_frames, forgetting, clip_sigma
  int noise_refresh_every = 10;  // `noise.refresh_every`: event-free frames between variance re-propagations, >= 1
  // The solve's lambdas (`regularization: {lambda_s, lambda_r}`), used
  // instead of the scene's: B is re-formed and factored at start-up
  // (WithRegularization, about 0.1 s; the model file stays as built). The
  // daemon regularises less than a single map needs (the scene's default,
  // lambda_s 1, lambda_r 1e-2) because its matched filter and temporal
  // filter do the smoothing: on recordings/demo/walk these lambdas localise
  // the walker with a median error of 1.3 deg against 2.4 at the scene's,
  // and the scene's let a revealed side event last 4.9 s (README.md).
  // A negative value (not accepted in a file; `umbra replay --lambdas
  // scene`) keeps the model's.
  double lambda_s = 1e-2, lambda_r = 1e-4;
  TrackerOptions events;       // `events:` min_frames, event_gap, gate_deg
  MapsWrite maps_write = MapsWrite::kEvents;
  int maps_every = 10;
  long maps_max_files = 2000;
  long long maps_max_bytes = 1LL << 30;
  std::vector<std::string> hook_on_start, hook_on_end, hook_on_camera_lost, hook_on_camera_found;  // argv; empty = none
  double hook_timeout_s = 10;
  double status_interval_s = 5;
  int queue_max_frames = 16;
  int moved_check_every = 10;
  double moved_threshold_px = 1.0;
  bool moved_resume = true;  // `camera_moved.resume`
  bool moved_compensate = true;  // `camera_moved.compensate`: sub-pixel shifts registered and undone
  // `mqtt.publish_maps` after merging the top-level value with defaults' and this camera's.
  bool mqtt_publish_maps = false;

  bool is_v4l2() const;            // source starts with "v4l2:"
  bool is_ip() const;              // source starts with rtsp://, http:// or https://
  std::string v4l2_path() const;   // "v4l2:/dev/video0" -> "/dev/video0"; "" when not is_v4l2()
  // What V4l2Capture is given: `v4l2` with device = v4l2_path() and fps = fps.
  V4l2Options v4l2_options() const;
};

// The top-level `mqtt:` section (see the schema); paths absolute.
struct MqttConfig {
  bool enabled = false;  // the section is present
  std::string host = "localhost";
  int port = 1883;
  std::string client_id = "umbrad";
  std::string username, password_file;  // empty = none
  std::string tls_ca_file, tls_cert_file, tls_key_file;  // empty = no TLS (ca_file set when TLS is on)
  std::string topic_prefix = "umbra";
  int qos = 1;
  bool retain_state = true;
  bool publish_maps = false;
  std::string discovery_prefix;  // empty = no Home Assistant discovery
  int queue_max = 10000;
};

// The top-level `metrics:` section.
struct MetricsConfig {
  bool enabled = false;  // the section is present
  std::string host = "127.0.0.1";
  int port = 9478;  // 0 = any free port
};

// The top-level `http:` section: the web view (daemon/web_view.h).
struct HttpConfig {
  bool enabled = false;  // the section is present
  std::string host = "127.0.0.1";
  int port = 8478;  // 0 = any free port
  std::string password_file;  // absolute; empty = no authentication
};

struct DaemonConfig {
  std::string file;       // the config file as given; empty for ConfigForReplay
  std::string state_dir;  // absolute
  LogLevel log_level = LogLevel::kInfo;
  std::vector<CameraConfig> cameras;  // non-empty, names unique, in file order
  MqttConfig mqtt;
  MetricsConfig metrics;
  HttpConfig http;
};

// Reads and validates the configuration, including every embedded option
// struct's Check(). Throws ConfigError.
DaemonConfig LoadDaemonConfig(const std::string& path);

// The effective configuration as YAML text: every key of every camera after
// merging and defaults (no `defaults:` section), absolute paths, for the
// start-up log and --check-config. Loading the text again gives the same values.
std::string DescribeConfig(const DaemonConfig& config);

// A one-camera configuration (name "replay") from a scene or model file and a
// source, all else default, for `umbra replay SCENE RECORDING`. A path ending
// in .yaml or .yml (any case) is a scene, anything else a model. Relative paths
// resolve against the working directory; the state directory is the default.
DaemonConfig ConfigForReplay(const std::string& scene_or_model, const std::string& source);

}  // namespace umbra
