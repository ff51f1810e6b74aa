// daemon/config.h: the daemon configuration file. A full example, per-camera
// deep merge over defaults, strictness (every error names FILE:LINE: KEY),
// path resolution, DescribeConfig round trips, ConfigForReplay and the
// shipped example systemd/umbrad.example.yaml.
#include "daemon/config.h"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

bool Contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// The controls as (name, value) pairs, in order, for comparisons.
std::vector<std::pair<std::string, long long>> Controls(const CameraConfig& c) {
  std::vector<std::pair<std::string, long long>> out;
  for (const V4l2Control& control : c.v4l2.controls) out.emplace_back(control.name, control.value);
  return out;
}

class Config : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("config"); }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Write(const std::string& text, const std::string& name = "umbrad.yaml") {
    const fs::path path = dir_ / name;
    fs::create_directories(path.parent_path());
    std::ofstream(path) << text;
    return path.string();
  }
  DaemonConfig Load(const std::string& text) { return LoadDaemonConfig(Write(text)); }
  // The error loading `text` gives (a failure if it loads).
  ConfigError ErrorOf(const std::string& text) {
    try {
      LoadDaemonConfig(Write(text));
    } catch (const ConfigError& e) {
      return e;
    }
    ADD_FAILURE() << "no error for:\n" << text;
    return ConfigError("", 0, "", "");
  }

  fs::path dir_;
};

// Lines are numbered in the comments: the error tests below rely on them.
const char* const kFull =
    "state_dir: /var/lib/umbrad-test\n"                                      // 1
    "log_level: debug\n"                                                     // 2
    "defaults:\n"                                                            // 3
    "  scene: scenes/demo/scene.yaml\n"                                      // 4
    "  model: /var/cache/umbrad/demo.model\n"                                // 5
    "  source: v4l2:/dev/video0\n"                                           // 6
    "  fps: 15\n"                                                            // 7
    "  realtime: true\n"                                                     // 8
    "  loop: true\n"                                                         // 9
    "  v4l2: {width: 1280, height: 720, format: YUYV, buffers: 6, timeout_s: 1.5, manual_exposure: false,\n"
    "         controls: {exposure_absolute: 200, gain: 0, \"0x009A0902\": 3}}\n"  // 11
    "  reconnect: {initial_s: 0.25, max_s: 60}\n"                            // 12
    "  reference: {policy: lag, frames: 20, file: ref.png, time_constant_s: 120, lag_frames: 45}\n"
    "  gain: {compensate: false, rebaseline_fraction: 0.4}\n"                // 14
    "  filter: {kind: mean, window: 12, process_noise: 0.01}\n"              // 15
    "  detection: {false_alarm: 1.0e-4, min_texels: 3}\n"                    // 16
    "  events: {min_frames: 5, event_gap: 7, gate_deg: 30}\n"                // 17
    "  maps: {write: every, every: 20, max_files: 500, max_bytes: 5000000000}\n"
    "  hooks: {on_start: [/usr/bin/notify, --x], on_end: [/usr/bin/notify, --end], on_camera_lost: [/bin/lost],\n"
    "          on_camera_found: [/bin/found, \"a b\"], timeout_s: 3}\n"      // 20
    "  status: {interval_s: 2}\n"                                            // 21
    "  queue: {max_frames: 8}\n"                                             // 22
    "  camera_moved: {check_every: 25, threshold_px: 0.5, compensate: false}\n"  // 23
    "cameras:\n"                                                             // 24
    "  - name: front\n"                                                      // 25
    "  - name: back_2\n"                                                     // 26
    "    source: v4l2:/dev/video2\n"                                         // 27
    "    reference: {policy: ema}\n";                                        // 28

TEST_F(Config, FullExampleParses) {
  const DaemonConfig config = Load(kFull);
  EXPECT_EQ(config.state_dir, "/var/lib/umbrad-test");
  EXPECT_EQ(config.log_level, LogLevel::kDebug);
  ASSERT_EQ(config.cameras.size(), 2u);
  const CameraConfig& c = config.cameras[0];
  EXPECT_EQ(c.name, "front");
  EXPECT_EQ(c.state_dir, "/var/lib/umbrad-test/front");
  EXPECT_EQ(c.scene, (dir_ / "scenes/demo/scene.yaml").string());
  EXPECT_EQ(c.model, "/var/cache/umbrad/demo.model");
  EXPECT_EQ(c.source, "v4l2:/dev/video0");
  EXPECT_TRUE(c.is_v4l2());
  EXPECT_EQ(c.v4l2_path(), "/dev/video0");
  EXPECT_EQ(c.fps, 15);
  EXPECT_TRUE(c.realtime);
  EXPECT_TRUE(c.loop);
  EXPECT_EQ(c.v4l2.width, 1280);
  EXPECT_EQ(c.v4l2.height, 720);
  EXPECT_EQ(c.v4l2.format, "YUYV");
  EXPECT_EQ(c.v4l2.buffers, 6);
  EXPECT_EQ(c.v4l2.timeout_ms, 1500);
  EXPECT_FALSE(c.v4l2.manual_exposure);
  const std::vector<std::pair<std::string, long long>> controls = {
      {"exposure_absolute", 200}, {"gain", 0}, {"0x009a0902", 3}};
  EXPECT_EQ(Controls(c), controls);
  EXPECT_EQ(c.v4l2.controls[2].id, 0x009a0902u);  // a numeric id is parsed once, here
  EXPECT_EQ(c.v4l2.controls[0].id, 0u);
  EXPECT_EQ(c.v4l2.reconnect_initial_s, 0.25);
  EXPECT_EQ(c.v4l2.reconnect_max_s, 60);
  EXPECT_EQ(c.reference, ReferencePolicy::kLag);
  EXPECT_EQ(c.reference_frames, 20);
  EXPECT_EQ(c.reference_file, (dir_ / "ref.png").string());
  EXPECT_EQ(c.reference_time_constant_s, 120);
  EXPECT_EQ(c.reference_lag_frames, 45);
  EXPECT_FALSE(c.gain_compensate);
  EXPECT_EQ(c.rebaseline_fraction, 0.4);
  EXPECT_EQ(c.filter.kind, FilterOptions::Kind::kMean);
  EXPECT_EQ(c.filter.window, 12);
  EXPECT_EQ(c.filter.process_noise, 0.01);
  EXPECT_EQ(c.detection.false_alarm, 1e-4);
  EXPECT_EQ(c.detection.min_texels, 3);
  EXPECT_EQ(c.events.min_frames, 5);
  EXPECT_EQ(c.events.event_gap, 7);
  EXPECT_EQ(c.events.gate_deg, 30);
  EXPECT_EQ(c.maps_write, MapsWrite::kEvery);
  EXPECT_EQ(c.maps_every, 20);
  EXPECT_EQ(c.maps_max_files, 500);
  EXPECT_EQ(c.maps_max_bytes, 5000000000LL);
  EXPECT_EQ(c.hook_on_start, (std::vector<std::string>{"/usr/bin/notify", "--x"}));
  EXPECT_EQ(c.hook_on_end, (std::vector<std::string>{"/usr/bin/notify", "--end"}));
  EXPECT_EQ(c.hook_on_camera_lost, (std::vector<std::string>{"/bin/lost"}));
  EXPECT_EQ(c.hook_on_camera_found, (std::vector<std::string>{"/bin/found", "a b"}));
  EXPECT_EQ(c.hook_timeout_s, 3);
  EXPECT_EQ(c.status_interval_s, 2);
  EXPECT_EQ(c.queue_max_frames, 8);
  EXPECT_EQ(c.moved_check_every, 25);
  EXPECT_EQ(c.moved_threshold_px, 0.5);
  EXPECT_FALSE(c.moved_compensate);

  const CameraConfig& back = config.cameras[1];
  EXPECT_EQ(back.name, "back_2");
  EXPECT_EQ(back.v4l2_path(), "/dev/video2");
  EXPECT_EQ(back.reference, ReferencePolicy::kEma);
  EXPECT_EQ(back.reference_frames, 20);  // the rest of reference: from defaults
  EXPECT_EQ(back.reference_file, (dir_ / "ref.png").string());
  EXPECT_EQ(back.detection.false_alarm, 1e-4);
}

TEST_F(Config, BuiltInDefaultsApplyWhenNothingIsGiven) {
  const DaemonConfig config = Load("cameras:\n  - name: a\n    scene: s.yaml\n    source: rec\n");
  ASSERT_EQ(config.cameras.size(), 1u);
  const CameraConfig& c = config.cameras[0];
  const CameraConfig defaults;
  EXPECT_EQ(config.log_level, LogLevel::kInfo);
  EXPECT_FALSE(c.is_v4l2());
  EXPECT_EQ(c.v4l2_path(), "");
  EXPECT_EQ(c.source, (dir_ / "rec").string());
  EXPECT_EQ(c.model, "");
  EXPECT_EQ(c.detection.false_alarm, defaults.detection.false_alarm);
  EXPECT_EQ(c.reference, ReferencePolicy::kFixed);
  EXPECT_EQ(c.reference_frames, 10);
  EXPECT_EQ(c.maps_max_bytes, 1LL << 30);
  EXPECT_TRUE(c.v4l2.controls.empty());
  EXPECT_TRUE(c.hook_on_start.empty());
  EXPECT_TRUE(c.moved_compensate);
  EXPECT_EQ(c.coarse_smoothing_deg, 20);  // two scales unless turned off (config.h)
  EXPECT_FALSE(c.coarse_revealed);
  EXPECT_EQ(c.queue_max_frames, 16);  // the reference's completion absorbed at 25 fps (config.h)
  // The daemon's own lambdas (config.h), not the scene's.
  EXPECT_EQ(c.lambda_s, 1e-2);
  EXPECT_EQ(c.lambda_r, 1e-4);
}

TEST_F(Config, CameraOverridesOneNestedKeyAndKeepsTheOtherDefaults) {
  const DaemonConfig config = Load(
      "defaults:\n"
      "  scene: /s.yaml\n"
      "  detection: {false_alarm: 1.0e-3, min_texels: 4}\n"
      "  v4l2: {width: 800, controls: {gain: 5, exposure_absolute: 100}}\n"
      "  hooks: {on_start: [/bin/a, x], timeout_s: 4}\n"
      "  regularization: {lambda_s: 0.5}\n"
      "cameras:\n"
      "  - name: one\n"
      "    source: v4l2:/dev/video0\n"
      "    detection: {false_alarm: 1.0e-4}\n"
      "    regularization: {lambda_r: 1.0e-3}\n"
      "    v4l2: {height: 600, controls: {exposure_absolute: 300, brightness: 7}}\n"
      "    hooks: {on_start: []}\n"
      "  - name: two\n"
      "    source: v4l2:/dev/video1\n");
  ASSERT_EQ(config.cameras.size(), 2u);
  const CameraConfig& one = config.cameras[0];
  EXPECT_EQ(one.detection.false_alarm, 1e-4);
  EXPECT_EQ(one.detection.min_texels, 4);  // kept from defaults
  EXPECT_EQ(one.v4l2.width, 800);
  EXPECT_EQ(one.v4l2.height, 600);
  // Controls merge by name: defaults' order, overridden values, additions last.
  const std::vector<std::pair<std::string, long long>> merged = {
      {"gain", 5}, {"exposure_absolute", 300}, {"brightness", 7}};
  EXPECT_EQ(Controls(one), merged);
  EXPECT_TRUE(one.hook_on_start.empty());  // a list is replaced whole: [] removes the hook
  EXPECT_EQ(one.hook_timeout_s, 4);
  EXPECT_EQ(one.lambda_s, 0.5);
  EXPECT_EQ(one.lambda_r, 1e-3);

  const CameraConfig& two = config.cameras[1];
  EXPECT_EQ(two.detection.false_alarm, 1e-3);
  EXPECT_EQ(two.detection.min_texels, 4);
  EXPECT_EQ(two.v4l2.height, 480);
  const std::vector<std::pair<std::string, long long>> plain = {{"gain", 5}, {"exposure_absolute", 100}};
  EXPECT_EQ(Controls(two), plain);
  EXPECT_EQ(two.hook_on_start, (std::vector<std::string>{"/bin/a", "x"}));
  EXPECT_EQ(two.lambda_s, 0.5);
  EXPECT_EQ(two.lambda_r, 1e-4);  // the built-in default
}

TEST_F(Config, UnknownKeysNameFileLineKeyAndTheAllowedOnes) {
  const std::string file = (dir_ / "umbrad.yaml").string();
  {
    const ConfigError e = ErrorOf("cameras:\n  - {name: a, scene: s.yaml, source: r}\nstat_dir: /x\n");
    EXPECT_EQ(e.line(), 3) << e.what();
    EXPECT_EQ(e.key(), "stat_dir") << e.what();
    EXPECT_TRUE(Contains(e.what(), file + ":3: stat_dir: unknown key 'stat_dir'")) << e.what();
    EXPECT_TRUE(Contains(e.what(), "allowed: state_dir, log_level, defaults, cameras")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("defaults:\n  scene: s.yaml\n  detecton: {false_alarm: 0.1}\n"
                                  "cameras:\n  - {name: a, source: r}\n");
    EXPECT_EQ(e.line(), 3) << e.what();
    EXPECT_EQ(e.key(), "defaults.detecton") << e.what();
    EXPECT_TRUE(Contains(e.what(), "allowed: scene, model, source, fps,")) << e.what();
    EXPECT_TRUE(Contains(e.what(), "detection")) << e.what();
  }
  {
    const std::string text = std::string(kFull) + "  - name: third\n    source: v4l2:/dev/video3\n"
                                                  "    refrence: {policy: ema}\n";  // lines 29-31
    const ConfigError e = ErrorOf(text);
    EXPECT_EQ(e.line(), 31) << e.what();
    EXPECT_EQ(e.key(), "cameras[2].refrence") << e.what();
    EXPECT_TRUE(Contains(e.what(), file + ":31: cameras[2].refrence: unknown key")) << e.what();
    EXPECT_TRUE(Contains(e.what(), "allowed: name, scene, model, source,")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("cameras:\n  - name: a\n    scene: s.yaml\n    source: r\n"
                                  "    detection:\n      false_alarms: 0.01\n");
    EXPECT_EQ(e.line(), 6) << e.what();
    EXPECT_EQ(e.key(), "cameras[0].detection.false_alarms") << e.what();
    EXPECT_TRUE(Contains(e.what(), "(allowed: false_alarm, min_texels, smoothing_deg, coarse_smoothing_deg, "
                                   "coarse_revealed, robust, robust_sigma, calibrate, min_fit_samples, "
                                   "max_below_bonferroni, null_guard_frames, tail_factors, empirical_null, "
                                   "empirical_null_window)"))
        << e.what();
  }
}

TEST_F(Config, WrongTypesAreRefused) {
  const std::string camera = "cameras:\n  - name: a\n    scene: s.yaml\n    source: r\n";
  {
    const ConfigError e = ErrorOf(camera + "    fps: fast\n");
    EXPECT_EQ(e.key(), "cameras[0].fps") << e.what();
    EXPECT_EQ(e.line(), 5) << e.what();
    EXPECT_TRUE(Contains(e.what(), "expected a number, got 'fast'")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    realtime: 3\n");
    EXPECT_EQ(e.key(), "cameras[0].realtime") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "expected true or false")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    fps: \"15\"\n");  // quoted = a string
    EXPECT_EQ(e.key(), "cameras[0].fps") << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    hooks: {on_start: /bin/notify}\n");
    EXPECT_EQ(e.key(), "cameras[0].hooks.on_start") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "expected a list")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    reference: {frames: 2.5}\n");
    EXPECT_EQ(e.key(), "cameras[0].reference.frames") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "expected an integer")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    reference: {policy: rolling}\n");
    EXPECT_EQ(e.key(), "cameras[0].reference.policy") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "fixed, file, ema, lag")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    v4l2: {controls: {Exposure: 3}}\n");
    EXPECT_EQ(e.key(), "cameras[0].v4l2.controls.Exposure") << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    v4l2: {controls: {gain: high}}\n");
    EXPECT_EQ(e.key(), "cameras[0].v4l2.controls.gain") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "expected an integer")) << e.what();
  }
  {
    const ConfigError e = ErrorOf(camera + "    detection: 0.1\n");
    EXPECT_EQ(e.key(), "cameras[0].detection") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "expected a map with keys false_alarm, min_texels")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("log_level: loud\n" + camera);
    EXPECT_EQ(e.key(), "log_level") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "trace, debug, info, warn, error")) << e.what();
  }
}

// A carriage return at the very end of the file stayed in the plain scalar
// ("r\r": a source no one meant) and DescribeConfig's text lost it on the way
// back (the config fuzz target). Control characters are refused, naming the key.
TEST_F(Config, ControlCharactersInStringsAreRefused) {
  const ConfigError e = ErrorOf("cameras:\n  - name: a\n    scene: s.yaml\n    source: ../r\r");
  EXPECT_EQ(e.key(), "cameras[0].source") << e.what();
  EXPECT_TRUE(Contains(e.what(), "control character 0x0D")) << e.what();
  const ConfigError quoted = ErrorOf("cameras:\n  - {name: \"a\\x1b[31m\", scene: s.yaml, source: r}\n");
  EXPECT_EQ(quoted.key(), "cameras[0].name") << quoted.what();
}

TEST_F(Config, OutOfRangeValuesAreRefused) {
  const std::string camera = "cameras:\n  - name: a\n    scene: s.yaml\n    source: r\n";
  struct Case {
    std::string extra, key, detail;
  };
  const std::vector<Case> cases = {
      {"    detection: {false_alarm: 1.5}\n", "cameras[0].detection.false_alarm", "(0, 1)"},
      {"    detection: {false_alarm: 0}\n", "cameras[0].detection.false_alarm", "(0, 1)"},
      {"    reference: {frames: 0}\n", "cameras[0].reference.frames", ">= 1"},
      {"    filter: {window: 0}\n", "cameras[0].filter.window", ">= 1"},
      {"    filter: {process_noise: -1}\n", "cameras[0].filter.process_noise", "> 0"},
      {"    events: {gate_deg: 200}\n", "cameras[0].events.gate_deg", "(0, 180]"},
      {"    events: {event_gap: -1}\n", "cameras[0].events.event_gap", ">= 1"},
      {"    v4l2: {buffers: 64}\n", "cameras[0].v4l2.buffers", "[1, 32]"},
      {"    v4l2: {format: YUYV422}\n", "cameras[0].v4l2.format", "auto, GREY, Y16, YUYV, MJPG"},
      {"    v4l2: {format: NV12}\n", "cameras[0].v4l2.format", "auto, GREY, Y16, YUYV, MJPG"},
      {"    v4l2: {timeout_s: 0.0001}\n", "cameras[0].v4l2.timeout_s", "milliseconds"},
      {"    filter: {window: 100001}\n", "cameras[0].filter.window", "<= 100000"},
      {"    v4l2: {controls: {\"0xZZ\": 1}}\n", "cameras[0].v4l2.controls.0xZZ", "hex"},
      {"    fps: -1\n", "cameras[0].fps", ">= 0"},
      {"    regularization: {lambda_s: -1}\n", "cameras[0].regularization.lambda_s", ">= 0"},
      {"    regularization: {lambda_s: 0, lambda_r: 0}\n", "cameras[0].regularization", "singular"},
      {"    queue: {max_frames: 0}\n", "cameras[0].queue.max_frames", ">= 1"},
      {"    unexplained: {max_explained: 1.5}\n", "cameras[0].unexplained.max_explained", "(0, 1]"},
      {"    unexplained: {min_score: 0}\n", "cameras[0].unexplained.min_score", "> 0"},
      {"    unexplained: {min_region_pixels: 0}\n", "cameras[0].unexplained.min_region_pixels", ">= 1"},
      {"    unexplained: {region_size: 3}\n", "cameras[0].unexplained.region_size", "unknown"},
      {"    maps: {max_bytes: 0}\n", "cameras[0].maps.max_bytes", ">= 1"},
      {"    reconnect: {initial_s: 5, max_s: 1}\n", "cameras[0].reconnect.max_s", ">= reconnect.initial_s"},
      {"    noise: {forgetting: 1.5}\n", "cameras[0].noise.forgetting", "(0, 1]"},
      {"    noise: {forgetting: 0}\n", "cameras[0].noise.forgetting", "> 0"},
      {"    noise: {prior_frames: -1}\n", "cameras[0].noise.prior_frames", ">= 0"},
      {"    noise: {clip_sigma: 0}\n", "cameras[0].noise.clip_sigma", "> 0"},
      {"    noise: {refresh_every: 0}\n", "cameras[0].noise.refresh_every", ">= 1"},
      {"    detection: {robust: huber}\n", "cameras[0].detection.robust", "none, clip, irls"},
      {"    detection: {robust_sigma: 0}\n", "cameras[0].detection.robust_sigma", "> 0"},
      {"    detection: {min_fit_samples: 1}\n", "cameras[0].detection.min_fit_samples", ">= 2"},
      {"    detection: {null_guard_frames: -1}\n", "cameras[0].detection.null_guard_frames", ">= 0"},
      {"    detection: {coarse_smoothing_deg: 50}\n", "cameras[0].detection.coarse_smoothing_deg", "[0, 45]"},
      {"    detection: {coarse_smoothing_deg: 4}\n", "cameras[0].detection.coarse_smoothing_deg",
       "must exceed detection.smoothing_deg (5)"},
      // the default coarse scale (20) below a fine one given alone: the fine key is named
      {"    detection: {smoothing_deg: 25}\n", "cameras[0].detection.smoothing_deg", "or be 0 (no coarse scale)"},
  };
  for (const Case& c : cases) {
    const ConfigError e = ErrorOf(camera + c.extra);
    EXPECT_EQ(e.key(), c.key) << c.extra << e.what();
    EXPECT_TRUE(Contains(e.detail(), c.detail)) << c.extra << e.what();
    EXPECT_GT(e.line(), 0) << e.what();
  }
}

// event_gap 0 (end an event on the first frame without a match... which is
// every frame after its start) is what the tracker refuses at run time; the
// loader refuses it first, naming the line and the key.
TEST_F(Config, EventGapZeroIsRefusedAtLoad) {
  const ConfigError e = ErrorOf("defaults:\n  events: {event_gap: 0}\ncameras:\n  - {name: a, scene: s.yaml, source: r}\n");
  EXPECT_EQ(e.key(), "defaults.events.event_gap") << e.what();
  EXPECT_EQ(e.line(), 2) << e.what();
  EXPECT_TRUE(Contains(e.detail(), ">= 1")) << e.what();
  EXPECT_TRUE(Contains(e.detail(), "got '0'")) << e.what();
  // 1 is the smallest gap that runs, and the tracker takes it.
  const DaemonConfig one = Load("cameras:\n  - {name: a, scene: s.yaml, source: r, events: {event_gap: 1}}\n");
  EXPECT_EQ(one.cameras[0].events.event_gap, 1);
  EXPECT_TRUE(one.cameras[0].events.Check().empty());
}

// Whatever loads passes the embedded option structs' own checks (the ones
// the pipeline runs at start-up), and every closed set is an enum.
TEST_F(Config, LoadedOptionsPassTheirOwnChecks) {
  const DaemonConfig config = Load(kFull);
  for (const CameraConfig& c : config.cameras) {
    EXPECT_TRUE(c.filter.Check().empty()) << c.name;
    EXPECT_TRUE(c.detection.Check().empty()) << c.name;
    EXPECT_TRUE(c.events.Check().empty()) << c.name;
    EXPECT_TRUE(c.v4l2_options().Check().empty()) << c.name;
    EXPECT_EQ(c.v4l2_options().device, c.v4l2_path());
    EXPECT_EQ(c.v4l2_options().fps, c.fps);
  }
  const ConfigError e = ErrorOf("cameras:\n  - {name: a, scene: s.yaml, source: r, maps: {write: some}}\n");
  EXPECT_EQ(e.key(), "cameras[0].maps.write") << e.what();
  EXPECT_TRUE(Contains(e.detail(), "none, all, every, events")) << e.what();
  FilterOptions::Kind kind = FilterOptions::Kind::kNone;
  EXPECT_TRUE(ParseFilterKind("mean", &kind));
  EXPECT_EQ(kind, FilterOptions::Kind::kMean);
  EXPECT_FALSE(ParseFilterKind("Kalman", &kind));
  EXPECT_STREQ(FilterKindName(FilterOptions::Kind::kKalman), "kalman");
  EXPECT_STREQ(MapsWriteName(MapsWrite::kEvents), "events");
  EXPECT_STREQ(LogLevelName(LogLevel::kWarn), "warn");
}

TEST_F(Config, DuplicateCameraNamesAndDevicesAreRefused) {
  const ConfigError names = ErrorOf(
      "defaults: {scene: s.yaml}\n"
      "cameras:\n"
      "  - {name: front, source: v4l2:/dev/video0}\n"
      "  - {name: front, source: v4l2:/dev/video1}\n");
  EXPECT_EQ(names.key(), "cameras[1].name") << names.what();
  EXPECT_EQ(names.line(), 4) << names.what();
  EXPECT_TRUE(Contains(names.detail(), "duplicate camera name 'front' (also cameras[0], line 3)")) << names.what();

  const ConfigError devices = ErrorOf(
      "defaults: {scene: s.yaml, source: v4l2:/dev/video0}\n"
      "cameras:\n"
      "  - {name: front}\n"
      "  - {name: back}\n");
  EXPECT_EQ(devices.key(), "cameras[1].source") << devices.what();
  EXPECT_TRUE(Contains(devices.detail(), "/dev/video0")) << devices.what();

  const ConfigError bad_name = ErrorOf("cameras:\n  - {name: front door, scene: s.yaml, source: r}\n");
  EXPECT_EQ(bad_name.key(), "cameras[0].name") << bad_name.what();

  // A recording may feed several cameras.
  EXPECT_EQ(Load("defaults: {scene: s.yaml, source: rec}\ncameras:\n  - {name: a}\n  - {name: b}\n").cameras.size(),
            2u);
}

TEST_F(Config, MissingRequiredPiecesAreNamed) {
  {
    const ConfigError e = ErrorOf("defaults: {scene: s.yaml}\n");
    EXPECT_EQ(e.key(), "cameras") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "required key is missing")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("defaults: {scene: s.yaml}\ncameras: []\n");
    EXPECT_EQ(e.key(), "cameras") << e.what();
    EXPECT_EQ(e.line(), 2) << e.what();
    EXPECT_TRUE(Contains(e.detail(), "at least one camera")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("");
    EXPECT_TRUE(Contains(e.detail(), "empty")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("cameras:\n  - {scene: s.yaml, source: r}\n");
    EXPECT_EQ(e.key(), "cameras[0].name") << e.what();
  }
  {
    const ConfigError e = ErrorOf("cameras:\n  - {name: a, scene: s.yaml}\n");
    EXPECT_EQ(e.key(), "cameras[0].source") << e.what();
    EXPECT_EQ(e.line(), 2) << e.what();
  }
  {
    const ConfigError e = ErrorOf("defaults: {source: r}\ncameras:\n  - {name: a}\n");
    EXPECT_EQ(e.key(), "cameras[0].scene") << e.what();
    EXPECT_TRUE(Contains(e.detail(), "model")) << e.what();
  }
  {
    const ConfigError e = ErrorOf("defaults: {scene: s.yaml, reference: {policy: file}}\n"
                                  "cameras:\n  - {name: a, source: r}\n");
    EXPECT_EQ(e.key(), "cameras[0].reference.file") << e.what();
    EXPECT_EQ(e.line(), 3) << e.what();
  }
  // Model alone, or scene and model together, are both fine.
  EXPECT_EQ(Load("cameras:\n  - {name: a, model: m.model, source: r}\n").cameras[0].model,
            (dir_ / "m.model").string());
  const CameraConfig both = Load("cameras:\n  - {name: a, scene: s.yaml, model: m.model, source: r}\n").cameras[0];
  EXPECT_EQ(both.scene, (dir_ / "s.yaml").string());
  EXPECT_EQ(both.model, (dir_ / "m.model").string());
  {
    const ConfigError e = ErrorOf("cameras:\n  - {name: a, scene: s.yaml, source: \"v4l2:video0\"}\n");
    EXPECT_EQ(e.key(), "cameras[0].source") << e.what();
  }
  {
    try {
      LoadDaemonConfig((dir_ / "absent.yaml").string());
      FAIL() << "no error";
    } catch (const ConfigError& e) {
      EXPECT_TRUE(Contains(e.what(), "absent.yaml")) << e.what();
    }
  }
}

TEST_F(Config, RelativePathsResolveAgainstTheConfigDirectory) {
  const std::string path = Write(
      "state_dir: state\n"
      "defaults:\n"
      "  scene: ../scenes/demo/scene.yaml\n"
      "  reference: {policy: file, file: refs/front.png}\n"
      "cameras:\n"
      "  - name: front\n"
      "    source: recordings/walk\n"
      "    model: /abs/demo.model\n",
      "etc/umbrad.yaml");
  const DaemonConfig config = LoadDaemonConfig(path);
  const fs::path etc = dir_ / "etc";
  const CameraConfig& c = config.cameras[0];
  EXPECT_EQ(config.state_dir, (etc / "state").string());
  EXPECT_EQ(c.state_dir, (etc / "state" / "front").string());
  EXPECT_EQ(c.scene, (dir_ / "scenes/demo/scene.yaml").string());
  EXPECT_EQ(c.reference_file, (etc / "refs/front.png").string());
  EXPECT_EQ(c.source, (etc / "recordings/walk").string());
  EXPECT_EQ(c.model, "/abs/demo.model");

  // A config named relative to the working directory resolves the same way.
  const fs::path cwd = fs::current_path();
  fs::current_path(dir_);
  const DaemonConfig relative = LoadDaemonConfig("etc/umbrad.yaml");
  fs::current_path(cwd);
  EXPECT_EQ(relative.cameras[0].scene, c.scene);
  EXPECT_EQ(relative.file, "etc/umbrad.yaml");
}

TEST_F(Config, StateDirDefaultsToSystemdsStateDirectory) {
  const char* saved = std::getenv("STATE_DIRECTORY");
  const std::string saved_value = saved ? saved : "";
  setenv("STATE_DIRECTORY", "/var/lib/umbrad:/var/lib/other", 1);
  const DaemonConfig systemd = Load("cameras:\n  - {name: a, scene: s.yaml, source: r}\n");
  EXPECT_EQ(systemd.state_dir, "/var/lib/umbrad");
  EXPECT_EQ(systemd.cameras[0].state_dir, "/var/lib/umbrad/a");
  unsetenv("STATE_DIRECTORY");
  const DaemonConfig plain = Load("cameras:\n  - {name: a, scene: s.yaml, source: r}\n");
  EXPECT_EQ(plain.state_dir, (fs::current_path() / "umbrad-state").string());
  if (saved) setenv("STATE_DIRECTORY", saved_value.c_str(), 1);
}

// The per-pixel noise keys: defaults as the estimator's, given values reach
// the options the pipeline hands to PixelNoise, and DescribeConfig keeps them.
TEST_F(Config, NoiseKeysReachThePipelineOptionsAndRoundTrip) {
  const std::string camera = "cameras:\n  - name: a\n    scene: s.yaml\n    source: r\n";
  const CameraConfig defaults = Load(camera).cameras[0];
  EXPECT_EQ(defaults.noise.prior_frames, PixelNoiseOptions{}.prior_frames);
  EXPECT_EQ(defaults.noise.forgetting, PixelNoiseOptions{}.forgetting);
  EXPECT_EQ(defaults.noise_refresh_every, 10);
  const DaemonConfig given =
      Load(camera + "    noise: {prior_frames: 0, forgetting: 0.9, clip_sigma: 4, refresh_every: 3}\n");
  const CameraConfig& c = given.cameras[0];
  EXPECT_EQ(c.noise.prior_frames, 0);
  EXPECT_EQ(c.noise.forgetting, 0.9);
  EXPECT_EQ(c.noise.clip_sigma, 4);
  EXPECT_EQ(c.noise_refresh_every, 3);
  const CameraConfig again = LoadDaemonConfig(Write(DescribeConfig(given), "again.yaml")).cameras[0];
  EXPECT_EQ(again.noise.prior_frames, 0);
  EXPECT_EQ(again.noise.forgetting, 0.9);
  EXPECT_EQ(again.noise.clip_sigma, 4);
  EXPECT_EQ(again.noise_refresh_every, 3);
  // The detection keys of the threshold's calibration and the robust step, the same way.
  EXPECT_EQ(defaults.robust, RobustMode::kClip);
  EXPECT_TRUE(defaults.calibrate);
  EXPECT_EQ(defaults.calibration.false_alarm, defaults.detection.false_alarm);
  EXPECT_EQ(defaults.calibration.min_fit_samples, 5);  // the reference's leave-one-out maps suffice
  EXPECT_EQ(defaults.calibration.max_below_bonferroni, 0);  // Bonferroni is the floor
  const DaemonConfig detection = Load(camera + "    detection: {false_alarm: 0.01, robust: irls, robust_sigma: 3, "
                                               "calibrate: false, min_fit_samples: 50, max_below_bonferroni: 0, "
                                               "null_guard_frames: 7, tail_factors: false, empirical_null: false, "
                                               "empirical_null_window: 120}\n");
  for (const CameraConfig& d : {detection.cameras[0],
                                LoadDaemonConfig(Write(DescribeConfig(detection), "again2.yaml")).cameras[0]}) {
    EXPECT_EQ(d.robust, RobustMode::kIrls);
    EXPECT_EQ(d.robust_sigma, 3);
    EXPECT_FALSE(d.calibrate);
    EXPECT_EQ(d.calibration.false_alarm, 0.01);
    EXPECT_EQ(d.calibration.min_fit_samples, 50);
    EXPECT_EQ(d.calibration.max_below_bonferroni, 0);
    EXPECT_EQ(d.null_guard_frames, 7);
    EXPECT_FALSE(d.tail_factors);
    EXPECT_FALSE(d.empirical_null.enabled);
    EXPECT_EQ(d.empirical_null.window, 120);
  }
  EXPECT_TRUE(defaults.tail_factors);
  EXPECT_TRUE(defaults.empirical_null.enabled);
  EXPECT_EQ(defaults.empirical_null.window, 500);
  // A window shorter than the maps the null needs before it applies is refused, naming the key.
  try {
    Load(camera + "    detection: {empirical_null_window: 10}\n");
    ADD_FAILURE() << "a 10-map window was accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "cameras[0].detection.empirical_null_window") << e.what();
  }
}

TEST_F(Config, NearFieldKeysRoundTripAndAreChecked) {
  const std::string camera = "cameras:\n  - name: a\n    source: /dev/null\n    model: m.model\n";
  const CameraConfig defaults = Load(camera).cameras[0];
  EXPECT_FALSE(defaults.near_field.enabled);  // experimental (docs/NEAR_FIELD.md)
  EXPECT_EQ(defaults.events.near_gate_m, 1.0);
  const DaemonConfig near = Load(camera + "    near_field: {enabled: true, height_m: 1.6, radius_m: 0.2, min_distance_m: 1.5, "
                                          "max_distance_m: 8, min_log_lr: 20, min_amplitude: 0.8, max_amplitude: 1.2}\n"
                                          "    events: {near_gate_m: 0.5}\n");
  for (const CameraConfig& d : {near.cameras[0], LoadDaemonConfig(Write(DescribeConfig(near), "near.yaml")).cameras[0]}) {
    EXPECT_TRUE(d.near_field.enabled);
    EXPECT_EQ(d.near_field.model.height_m, 1.6);
    EXPECT_EQ(d.near_field.model.radius_m, 0.2);
    EXPECT_EQ(d.near_field.model.min_distance_m, 1.5);
    EXPECT_EQ(d.near_field.model.max_distance_m, 8);
    EXPECT_EQ(d.near_field.min_log_lr, 20);
    EXPECT_EQ(d.near_field.model.min_amplitude, 0.8);
    EXPECT_EQ(d.near_field.model.max_amplitude, 1.2);
    EXPECT_EQ(d.events.near_gate_m, 0.5);
  }
  // Ranges: a capsule wider than tall, a search range the wrong way round, an unknown key.
  EXPECT_THROW(Load(camera + "    near_field: {radius_m: 1.0}\n"), ConfigError);
  EXPECT_THROW(Load(camera + "    near_field: {min_distance_m: 5, max_distance_m: 2}\n"), ConfigError);
  EXPECT_THROW(Load(camera + "    near_field: {spread: 1}\n"), ConfigError);
  // A surveyed sky that does not exist is named; its scale must be positive.
  const ConfigError missing = ErrorOf(camera + "    near_field: {environment: no_such_sky.exr}\n");
  EXPECT_NE(std::string(missing.what()).find("no_such_sky.exr"), std::string::npos) << missing.what();
  EXPECT_THROW(Load(camera + "    near_field: {environment_scale: 0}\n"), ConfigError);
}

TEST_F(Config, AlbedoRefreshKeysRoundTripAndAreChecked) {
  const std::string camera = "cameras:\n  - name: a\n    source: /dev/null\n    scene: s.yaml\n";
  const CameraConfig defaults = Load(camera).cameras[0];
  EXPECT_FALSE(defaults.albedo.refresh);
  EXPECT_EQ(defaults.albedo.frames, 4);
  const DaemonConfig on = Load(camera + "    albedo: {refresh: true, frames: 6, sample_every_s: 30, quiet_frames: 50, "
                                        "min_diversity: 0.1, every_s: 7200, iterations: 4, mean_albedo: 0.4, "
                                        "min_improvement: 0.05}\n");
  for (const CameraConfig& d : {on.cameras[0], LoadDaemonConfig(Write(DescribeConfig(on), "albedo.yaml")).cameras[0]}) {
    EXPECT_TRUE(d.albedo.refresh);
    EXPECT_EQ(d.albedo.frames, 6);
    EXPECT_EQ(d.albedo.sample_every_s, 30);
    EXPECT_EQ(d.albedo.quiet_frames, 50);
    EXPECT_EQ(d.albedo.min_diversity, 0.1);
    EXPECT_EQ(d.albedo.every_s, 7200);
    EXPECT_EQ(d.albedo.iterations, 4);
    EXPECT_EQ(d.albedo.mean_albedo, 0.4);
    EXPECT_EQ(d.albedo.min_improvement, 0.05);
  }
  for (const char* bad : {"{frames: 1}", "{sample_every_s: 0}", "{quiet_frames: 0}", "{min_diversity: 1.5}",
                          "{every_s: -1}", "{iterations: 0}", "{mean_albedo: 0}", "{mean_albedo: 1.2}",
                          "{min_improvement: 1}", "{refresh: yes_please}", "{period: 3}"})
    EXPECT_THROW(Load(camera + "    albedo: " + bad + "\n"), ConfigError) << bad;
  // The refresh scales a white scene's model: a model alone is refused, naming the key.
  const ConfigError no_scene =
      ErrorOf("cameras:\n  - name: a\n    source: /dev/null\n    model: m.model\n    albedo: {refresh: true}\n");
  EXPECT_EQ(no_scene.key(), "cameras[0].albedo.refresh") << no_scene.what();
}

TEST_F(Config, CoarseScaleKeysReachTheCameraAndRoundTrip) {
  const DaemonConfig c = Load("cameras:\n  - name: a\n    scene: s.yaml\n    source: r\n"
                              "    detection: {smoothing_deg: 3, coarse_smoothing_deg: 15, coarse_revealed: true}\n"
                              "  - name: b\n    scene: s.yaml\n    source: r\n"
                              "    detection: {smoothing_deg: 30, coarse_smoothing_deg: 0}\n");
  ASSERT_EQ(c.cameras.size(), 2u);
  EXPECT_EQ(c.cameras[0].coarse_smoothing_deg, 15);
  EXPECT_TRUE(c.cameras[0].coarse_revealed);
  EXPECT_EQ(c.cameras[1].coarse_smoothing_deg, 0);  // off: any fine smoothing is allowed
  const DaemonConfig again = LoadDaemonConfig(Write(DescribeConfig(c), "coarse/described.yaml"));
  EXPECT_EQ(again.cameras[0].coarse_smoothing_deg, 15);
  EXPECT_TRUE(again.cameras[0].coarse_revealed);
  EXPECT_EQ(again.cameras[1].coarse_smoothing_deg, 0);
}

TEST_F(Config, DescribeConfigRoundTrips) {
  const DaemonConfig first = Load(kFull);
  const std::string text = DescribeConfig(first);
  // Every key is spelled out, including the ones left at their defaults.
  for (const char* key : {"state_dir:", "log_level: debug", "name: back_2", "lag_frames: 45", "false_alarm: 1e-04",
                          "max_bytes: 5000000000", "on_camera_found: [\"/bin/found\", \"a b\"]", "0x009a0902: 3",
                          "policy: ema", "threshold_px: 0.5"})
    EXPECT_TRUE(Contains(text, key)) << key << "\n" << text;
  EXPECT_FALSE(Contains(text, "defaults:")) << text;

  // Loaded from another directory: paths are absolute, so nothing moves.
  const std::string again_path = Write(text, "elsewhere/described.yaml");
  const DaemonConfig second = LoadDaemonConfig(again_path);
  ASSERT_EQ(second.cameras.size(), first.cameras.size());
  EXPECT_EQ(second.state_dir, first.state_dir);
  EXPECT_EQ(second.log_level, first.log_level);
  for (std::size_t i = 0; i < first.cameras.size(); ++i) {
    const CameraConfig& a = first.cameras[i];
    const CameraConfig& b = second.cameras[i];
    EXPECT_EQ(a.name, b.name);
    EXPECT_EQ(a.scene, b.scene);
    EXPECT_EQ(a.model, b.model);
    EXPECT_EQ(a.source, b.source);
    EXPECT_EQ(a.state_dir, b.state_dir);
    EXPECT_EQ(Controls(a), Controls(b));
    EXPECT_EQ(a.v4l2.format, b.v4l2.format);
    EXPECT_EQ(a.reference, b.reference);
    EXPECT_EQ(a.reference_file, b.reference_file);
    EXPECT_EQ(a.detection.false_alarm, b.detection.false_alarm);  // exact: the shortest round-trip text
    EXPECT_EQ(a.filter.process_noise, b.filter.process_noise);
    EXPECT_EQ(a.maps_max_bytes, b.maps_max_bytes);
    EXPECT_EQ(a.hook_on_camera_found, b.hook_on_camera_found);
    EXPECT_EQ(a.moved_threshold_px, b.moved_threshold_px);
    EXPECT_EQ(a.moved_compensate, b.moved_compensate);
    EXPECT_EQ(a.coarse_smoothing_deg, b.coarse_smoothing_deg);
    EXPECT_EQ(a.coarse_revealed, b.coarse_revealed);
  }
  // And the description of the reloaded config is the same text (apart from the header comment naming the file).
  auto body = [](const std::string& s) { return s.substr(s.find('\n') + 1); };
  EXPECT_EQ(body(DescribeConfig(second)), body(text));

  // Defaults-only cameras (no controls, no hooks, no model) round-trip too.
  const DaemonConfig minimal = Load("cameras:\n  - {name: a, scene: s.yaml, source: r}\n");
  const std::string minimal_text = DescribeConfig(minimal);
  const DaemonConfig minimal_again = LoadDaemonConfig(Write(minimal_text, "elsewhere/minimal.yaml"));
  EXPECT_EQ(body(DescribeConfig(minimal_again)), body(minimal_text));
  EXPECT_TRUE(minimal_again.cameras[0].model.empty());
  EXPECT_TRUE(minimal_again.cameras[0].v4l2.controls.empty());
}

TEST_F(Config, ConfigForReplayPicksSceneOrModelByExtension) {
  const DaemonConfig scene = ConfigForReplay("/usr/local/etc/umbrad/scene.yaml", "/data/rec");
  ASSERT_EQ(scene.cameras.size(), 1u);
  EXPECT_EQ(scene.cameras[0].name, "replay");
  EXPECT_EQ(scene.cameras[0].scene, "/usr/local/etc/umbrad/scene.yaml");
  EXPECT_EQ(scene.cameras[0].model, "");
  EXPECT_EQ(scene.cameras[0].source, "/data/rec");
  EXPECT_FALSE(scene.cameras[0].is_v4l2());
  EXPECT_EQ(scene.cameras[0].detection.false_alarm, CameraConfig().detection.false_alarm);
  EXPECT_EQ(scene.cameras[0].state_dir, (fs::path(scene.state_dir) / "replay").string());

  EXPECT_EQ(ConfigForReplay("/x/Scene.YML", "/r").cameras[0].scene, "/x/Scene.YML");
  const DaemonConfig model = ConfigForReplay("/var/cache/demo.model", "v4l2:/dev/video0");
  EXPECT_EQ(model.cameras[0].model, "/var/cache/demo.model");
  EXPECT_EQ(model.cameras[0].scene, "");
  EXPECT_EQ(model.cameras[0].v4l2_path(), "/dev/video0");

  const DaemonConfig relative = ConfigForReplay("scene.yaml", "rec");
  EXPECT_EQ(relative.cameras[0].scene, (fs::current_path() / "scene.yaml").string());
  EXPECT_EQ(relative.cameras[0].source, (fs::current_path() / "rec").string());
  // Its description loads as a daemon config.
  const DaemonConfig reloaded = LoadDaemonConfig(Write(DescribeConfig(model), "replay.yaml"));
  EXPECT_EQ(reloaded.cameras[0].model, "/var/cache/demo.model");
}

TEST(ConfigExample, ShippedExampleParses) {
  const fs::path example = testing::SourceDir() / "systemd" / "umbrad.example.yaml";
  DaemonConfig config;
  ASSERT_NO_THROW(config = LoadDaemonConfig(example.string()));
  ASSERT_EQ(config.cameras.size(), 1u);
  const CameraConfig& c = config.cameras[0];
  EXPECT_TRUE(c.is_v4l2());
  EXPECT_EQ(c.scene, "/usr/local/etc/umbrad/scene.yaml");
  EXPECT_EQ(c.v4l2_path(), "/dev/video0");
  EXPECT_TRUE(c.v4l2.manual_exposure);
  ASSERT_FALSE(c.v4l2.controls.empty());
  EXPECT_EQ(c.v4l2.controls[0].name, "exposure_time_absolute");
  EXPECT_EQ(c.reference, ReferencePolicy::kFixed);
  // No state_dir: under systemd $STATE_DIRECTORY decides.
  EXPECT_TRUE(fs::path(config.state_dir).is_absolute()) << config.state_dir;
  // What --check-config prints for it loads again.
  const fs::path dir = testing::ScratchDir("config_example");
  std::ofstream(dir / "effective.yaml") << DescribeConfig(config);
  EXPECT_EQ(Controls(LoadDaemonConfig((dir / "effective.yaml").string()).cameras[0]), Controls(c));
  fs::remove_all(dir);
}

// http: (the web view) and IP camera sources: URLs are kept as they are (not
// resolved as paths), credentials_file and password_file must exist, and
// DescribeConfig keeps them.
TEST_F(Config, HttpSectionAndIpSources) {
  Write("viewer:pw\n", "web.passwd");
  Write("u:p\n", "cam.cred");
  const DaemonConfig config = Load(
      "http: {listen: 0.0.0.0:8080, password_file: web.passwd}\n"
      "cameras:\n  - {name: a, scene: s.yaml, source: \"rtsp://cam.local:554/s\", credentials_file: cam.cred}\n"
      "  - {name: b, scene: s.yaml, source: \"http://cam/mjpg\"}\n");
  EXPECT_TRUE(config.http.enabled);
  EXPECT_EQ(config.http.host, "0.0.0.0");
  EXPECT_EQ(config.http.port, 8080);
  EXPECT_EQ(config.http.password_file, (dir_ / "web.passwd").string());
  EXPECT_EQ(config.cameras[0].source, "rtsp://cam.local:554/s");
  EXPECT_TRUE(config.cameras[0].is_ip());
  EXPECT_FALSE(config.cameras[0].is_v4l2());
  EXPECT_EQ(config.cameras[0].credentials_file, (dir_ / "cam.cred").string());
  EXPECT_EQ(config.cameras[1].source, "http://cam/mjpg");
  EXPECT_TRUE(config.cameras[1].credentials_file.empty());
  const DaemonConfig again = LoadDaemonConfig(Write(DescribeConfig(config), "again.yaml"));
  EXPECT_EQ(again.http.port, 8080);
  EXPECT_EQ(again.http.password_file, config.http.password_file);
  EXPECT_EQ(again.cameras[0].credentials_file, config.cameras[0].credentials_file);
  EXPECT_EQ(again.cameras[0].source, config.cameras[0].source);
  // Defaults: loopback, no authentication; absent section = no web view.
  const DaemonConfig plain = Load("http: {}\ncameras:\n  - {name: a, scene: s.yaml, source: r}\n");
  EXPECT_EQ(plain.http.host, "127.0.0.1");
  EXPECT_EQ(plain.http.port, 8478);
  EXPECT_TRUE(plain.http.password_file.empty());
  EXPECT_FALSE(Load("cameras:\n  - {name: a, scene: s.yaml, source: r}\n").http.enabled);
  EXPECT_TRUE(Contains(ErrorOf("http: {listen: nope}\ncameras:\n  - {name: a, scene: s.yaml, source: r}\n").what(),
                       "http.listen"));
  EXPECT_TRUE(Contains(ErrorOf("http: {password_file: missing}\ncameras:\n  - {name: a, scene: s.yaml, source: r}\n").what(),
                       "no such file"));
  EXPECT_TRUE(Contains(
      ErrorOf("cameras:\n  - {name: a, scene: s.yaml, source: \"rtsp://c/s\", credentials_file: missing}\n").what(),
      "credentials_file"));
}

}  // namespace
}  // namespace umbra
