// End-to-end tests of umbrad's pipeline on the bundled demo recordings
// (rendered by the independent path tracer, 8-bit sRGB with shot and read
// noise: recordings/README.md), through `umbra replay` (in-process) and the
// `umbrad` binary (a subprocess, for signals).
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <fcntl.h>

#include <chrono>
#include <functional>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>

#include "cli/commands.h"
#include "cli/replay.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "tests/support/test_support.h"

extern char** environ;

namespace umbra {
namespace {

using testing::ReadText;

namespace fs = std::filesystem;

fs::path Demo(const std::string& rel) { return testing::SourceDir() / "recordings" / "demo" / rel; }

std::vector<YAML::Node> ReadJsonLines(const fs::path& path) {
  std::vector<YAML::Node> lines;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    lines.push_back(YAML::Load(line));  // JSON is YAML
  }
  return lines;
}

// Every `start` has an `end` with the same id, and nothing else is malformed.
void ExpectBalancedEvents(const std::vector<YAML::Node>& events) {
  std::map<long, int> open;
  for (const YAML::Node& e : events) {
    ASSERT_TRUE(e["type"]) << "an event line without a type";
    const std::string type = e["type"].as<std::string>();
    if (type == "start") ++open[e["id"].as<long>()];
    if (type == "end") --open[e["id"].as<long>()];
  }
  for (const auto& [id, n] : open) EXPECT_EQ(n, 0) << "event " << id << " has a start without an end";
}

class DemoReplay : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::string reason;
    const fs::path bunny = testing::AssetPath("bunny.ply", &reason);
    if (bunny.empty()) return;
    shared_ = testing::ScratchDir("umbrad_model");
    model_ = testing::PrebuiltDemoModel();  // ctest's demo_model fixture (read only)
    if (!model_.empty()) {
      built_ = true;
      return;
    }
    model_ = shared_ / "demo.model";
    built_ = RunUmbra({"umbra", "build", (testing::SourceDir() / "scenes/demo/scene.yaml").string(), "-o",
                       model_.string(), "-q"}) == 0;
  }
  void SetUp() override {
    UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
    ASSERT_TRUE(built_) << "building the demo model failed";
    ASSERT_TRUE(fs::exists(Demo("walk/recording.yaml"))) << "recordings/demo/walk is missing";
  }
  static ReplaySummary Replay(const std::string& recording, const fs::path& out, const std::string& filter = "",
                              const std::string& lambdas = "") {
    ReplayOptions o;
    o.model_or_config = model_.string();
    o.recording = recording;
    o.output_dir = out.string();
    o.filter = filter;
    o.lambdas = lambdas;
    return RunReplay(o);
  }
  static inline fs::path shared_, model_;
  static inline bool built_ = false;
};

// A replay as fast as possible solves its frames in batches
// (CameraPipeline::Prefetch); its events must be the frame-by-frame path's,
// the live camera's: same lines, every field but the clock and run id equal.
TEST_F(DemoReplay, BatchedReplayGivesTheFrameByFrameEvents) {
  std::vector<std::vector<YAML::Node>> runs;
  std::vector<ReplaySummary> summaries;
  for (int batch : {1, 16, 64}) {
    const fs::path out = testing::ScratchDir("umbrad_batch_" + std::to_string(batch));
    ReplayOptions o;
    o.model_or_config = model_.string();
    o.recording = Demo("walk").string();
    o.output_dir = out.string();
    o.batch_frames = batch;
    summaries.push_back(RunReplay(o));
    runs.push_back(ReadJsonLines(out / "events.jsonl"));
  }
  EXPECT_EQ(summaries[0].batched, 0);
  // Most frames of a fixed reference reuse their batch map (not all: a frame
  // with a newly saturated pixel, or whose clip changed with a noise
  // refresh, solves on its own).
  EXPECT_GE(summaries[2].batched, summaries[2].solved / 3) << summaries[2].batched << " of " << summaries[2].solved;
  ASSERT_GE(runs[0].size(), 10u);
  // Every field equal, numbers to 1e-6 relative (the batch's double solves
  // round differently from one frame's, about 1e-13 here); "run" is a new id per run.
  for (size_t r = 1; r < runs.size(); ++r) {
    ASSERT_EQ(runs[r].size(), runs[0].size()) << "run " << r;
    for (size_t i = 0; i < runs[0].size(); ++i) {
      const YAML::Node& want = runs[0][i];
      const YAML::Node& got = runs[r][i];
      ASSERT_EQ(got.size(), want.size()) << "run " << r << ", line " << i;
      for (const auto& kv : want) {
        const std::string key = kv.first.as<std::string>();
        if (key == "run") continue;
        ASSERT_TRUE(got[key]) << "run " << r << ", line " << i << " lacks " << key;
        if (!kv.second.IsScalar()) {
          EXPECT_EQ(YAML::Dump(got[key]), YAML::Dump(kv.second)) << "run " << r << ", line " << i << ", " << key;
          continue;
        }
        const std::string a = kv.second.as<std::string>(), b = got[key].as<std::string>();
        char* end_a = nullptr;
        char* end_b = nullptr;
        const double x = std::strtod(a.c_str(), &end_a), y = std::strtod(b.c_str(), &end_b);
        if (!a.empty() && *end_a == 0 && !b.empty() && *end_b == 0)
          EXPECT_LE(std::abs(x - y), 1e-6 * std::max(1.0, std::abs(x))) << "run " << r << ", line " << i << ", " << key;
        else
          EXPECT_EQ(b, a) << "run " << r << ", line " << i << ", " << key;
      }
    }
  }
}

// With temporal integration the walking occluder is
// tracked within 6 degrees on at least 90% of the frames where it is
// detectable; single-frame maps of the same 8-bit frames, at umbrad's
// lambdas, mostly are not.
TEST_F(DemoReplay, WalkingOccluderIsTrackedWithTemporalIntegration) {
  const fs::path out = testing::ScratchDir("umbrad_walk");
  const ReplaySummary s = Replay(Demo("walk").string(), out);
  EXPECT_EQ(s.frames, 175);
  EXPECT_EQ(s.invalid, 0);
  EXPECT_GE(s.detectable_frames, 40);
  EXPECT_GE(s.tracked_fraction, 0.9) << "tracked " << s.tracked_frames << " of " << s.detectable_frames;
  EXPECT_LT(s.single_localised_fraction, 0.5)
      << "single frames alone localised " << s.single_localised_frames << " of " << s.detectable_frames
      << ": then temporal integration would not be needed on this recording";
  EXPECT_GE(s.events, 1);
  EXPECT_EQ(s.false_alarm_events, 0);
  const auto events = ReadJsonLines(out / "events.jsonl");
  ExpectBalancedEvents(events);
  // The walker is one long "blocked" event; weaker, shorter ones may come
  // and go beside it while it is there (docs: model mismatch), never
  // without it (false_alarm_events above).
  double longest = 0;
  std::string longest_sign;
  for (const YAML::Node& e : events) {
    EXPECT_NE(e["type"].as<std::string>(), "camera_moved") << "the camera did not move in this recording";
    if (e["type"].as<std::string>() == "end" && e["duration_s"].as<double>() > longest) {
      longest = e["duration_s"].as<double>();
      longest_sign = e["sign"].as<std::string>();
    }
  }
  EXPECT_EQ(longest_sign, "blocked");
  EXPECT_GT(longest, 0.8 * s.detectable_frames / 25.0) << "the walker's event should span its walk";
  EXPECT_TRUE(fs::exists(out / "summary.md"));
  EXPECT_TRUE(fs::exists(out / "tracking.png"));
  EXPECT_TRUE(fs::exists(out / "frames.csv"));
}

// The same frames without temporal integration: at the fine scale alone
// (detection.coarse_smoothing_deg 0) the single-frame maps do not track the
// walker; the coarse scale's 20 deg matched filter sees more of each
// frame's change, without a false event.
TEST_F(DemoReplay, SingleFrameDetectionTracksOnlyWithTheCoarseScale) {
  const ReplaySummary both = Replay(Demo("walk").string(), testing::ScratchDir("umbrad_walk_none"), "none");
  const fs::path dir = testing::ScratchDir("umbrad_walk_none_fine");
  const fs::path config = dir / "fine.yaml";
  {
    std::ofstream f(config);
    f << "cameras:\n  - name: walk\n    model: " << model_.string() << "\n    source: " << Demo("walk").string()
      << "\n    detection: {coarse_smoothing_deg: 0}\n";
  }
  ReplayOptions o;
  o.model_or_config = config.string();
  o.recording = Demo("walk").string();
  o.output_dir = (dir / "out").string();
  o.filter = "none";
  const ReplaySummary fine = RunReplay(o);
  EXPECT_LT(fine.tracked_fraction, 0.5) << "tracked " << fine.tracked_frames << " of " << fine.detectable_frames;
  EXPECT_GT(both.tracked_fraction, fine.tracked_fraction + 0.2)
      << "tracked " << both.tracked_frames << " of " << both.detectable_frames << " with both scales";
  EXPECT_EQ(both.false_alarm_events, 0);
}

// The same frames at the scene's stronger lambdas (umbrad solves at weaker
// ones of its own, daemon/config.h): the spatial regularisation alone then
// localises most single frames, and the walker is still tracked.
TEST_F(DemoReplay, SceneLambdasLocaliseSingleFrames) {
  const fs::path out = testing::ScratchDir("umbrad_walk_scene_lambdas");
  const ReplaySummary s = Replay(Demo("walk").string(), out, "", "scene");
  EXPECT_GT(s.single_localised_fraction, 0.5)
      << "single frames localised " << s.single_localised_frames << " of " << s.detectable_frames;
  EXPECT_GE(s.tracked_fraction, 0.9) << "tracked " << s.tracked_frames << " of " << s.detectable_frames;
  EXPECT_EQ(s.false_alarm_events, 0);
  const std::string summary = ReadText(out / "summary.json");
  EXPECT_NE(summary.find("\"lambda_s\": 1,"), std::string::npos) << summary;
  EXPECT_THROW(Replay(Demo("walk").string(), out, "", "1,2,3"), std::invalid_argument);
  EXPECT_THROW(Replay(Demo("walk").string(), out, "", "0,0"), std::invalid_argument);
}

TEST_F(DemoReplay, StaticCompanionRaisesNoEvent) {
  const fs::path out = testing::ScratchDir("umbrad_static");
  const ReplaySummary s = Replay(Demo("static").string(), out);
  EXPECT_EQ(s.frames, 100);
  EXPECT_EQ(s.events, 0);
  EXPECT_EQ(ReadJsonLines(out / "events.jsonl").size(), 0u);
}

// Bad frames in the middle of a stream are dropped and counted; the rest is solved.
TEST_F(DemoReplay, BadFramesAreDroppedNotFatal) {
  const fs::path rec = testing::ScratchDir("umbrad_bad_frames");
  for (int i = 0; i < 16; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    fs::copy_file(Demo("walk") / name, rec / fmt::format("img{:03d}.png", i));
  }
  const cv::Mat first = cv::imread((rec / "img000.png").string(), cv::IMREAD_UNCHANGED);
  cv::imwrite((rec / "img012.png").string(), cv::Mat::zeros(first.size(), first.type()));  // all black
  std::ofstream(rec / "img013.png") << "not a png";                                        // corrupt
  cv::Mat small;
  cv::resize(first, small, cv::Size(first.cols / 2, first.rows));  // wrong aspect
  cv::imwrite((rec / "img014.png").string(), small);
  ReplayOptions o;
  o.model_or_config = model_.string();
  o.recording = rec.string();
  o.output_dir = (rec / "out").string();
  o.fps = 10;  // a plain folder of images has no frame rate of its own
  const ReplaySummary s = RunReplay(o);
  // The reader skips (and names) the corrupt file and the frame of another
  // size; the pipeline drops the black one.
  EXPECT_EQ(s.frames, 14);
  EXPECT_EQ(s.invalid, 1) << "the black frame";
  EXPECT_EQ(s.reference + s.solved, 13);
}

// The replay scores frames as they come (frames.csv a line at a time): a
// ground-truth file with a bad value ends the run with an error naming its
// file and line, and leaves neither frames.csv nor its temporary file.
TEST_F(DemoReplay, ABadTruthFileFailsTheReplayNamingItAndLeavesNoPartialCsv) {
  const fs::path rec = testing::ScratchDir("umbrad_bad_truth");
  fs::copy(Demo("walk"), rec / "walk", fs::copy_options::recursive);
  const fs::path bad = rec / "walk/truth/frame_00030.yaml";
  ASSERT_TRUE(fs::exists(bad));
  std::ifstream in(bad);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  const std::size_t at = text.find("azimuth_deg:");
  ASSERT_NE(at, std::string::npos) << text;
  text.replace(at, text.find('\n', at) - at, "azimuth_deg: .nan");
  std::ofstream(bad) << text;
  const fs::path out = rec / "out";
  try {
    Replay((rec / "walk").string(), out);
    FAIL() << "the replay took a NaN truth azimuth";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("frame_00030.yaml:"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("not a finite number"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out / "frames.csv"));
  EXPECT_FALSE(fs::exists(out / "frames.csv.tmp"));
  // The same recording with its truth intact scores every frame into frames.csv.
  fs::copy_file(Demo("walk/truth/frame_00030.yaml"), bad, fs::copy_options::overwrite_existing);
  const ReplaySummary s = Replay((rec / "walk").string(), out);
  std::ifstream csv(out / "frames.csv");
  long lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, s.frames + 1) << "a header and a line per frame";
  EXPECT_EQ(s.truth_frames, s.frames);
  EXPECT_FALSE(fs::exists(out / "frames.csv.tmp"));
}

// near_field (docs/NEAR_FIELD.md) on recordings/demo/near_sun, a person
// walking 2.0-2.2 m from the bunny across the low sun, with the surveyed sky
// (the park HDRI at 32 x 64, times 2.4 for the recording's exposure): the
// walker is reported as `kind: near` with a ground position, and its fitted
// frames' azimuth and distance follow the truth. Without near_field the
// same recording reports no near event.
TEST_F(DemoReplay, NearFieldReportsTheWalkerNearOnTheNearSunRecording) {
  ASSERT_TRUE(fs::exists(Demo("near_sun/recording.yaml"))) << "recordings/demo/near_sun is missing";
  const fs::path dir = testing::ScratchDir("umbrad_near_field");
  auto replay = [&](bool near, const fs::path& out) {
    const fs::path config = dir / (near ? "near.yaml" : "off.yaml");
    std::ofstream(config) << "state_dir: " << (dir / "state").string() << "\n"
                          << "defaults:\n  scene: " << (testing::SourceDir() / "scenes/demo/scene.yaml").string()
                          << "\n  model: " << model_.string() << "\n  maps: {write: none}\n"
                          << "  near_field: {enabled: " << (near ? "true" : "false") << ", environment: "
                          << Demo("truth_env.exr").string() << ", environment_scale: 2.4}\n"
                          << "cameras:\n  - name: near\n    source: " << Demo("near_sun").string() << "\n";
    ReplayOptions o;
    o.model_or_config = config.string();
    o.recording = Demo("near_sun").string();
    o.output_dir = out.string();
    return RunReplay(o);
  };
  const ReplaySummary s = replay(true, dir / "near");
  int near_starts = 0;
  for (const YAML::Node& e : ReadJsonLines(dir / "near" / "events.jsonl")) {
    if (e["type"].as<std::string>() != "start" && e["type"].as<std::string>() != "update") continue;
    ASSERT_TRUE(e["kind"]) << "an occluder line without kind";
    if (e["kind"].as<std::string>() != "near") {
      EXPECT_TRUE(e["distance_m"].IsNull());
      continue;
    }
    if (e["type"].as<std::string>() == "start") ++near_starts;
    ASSERT_TRUE(e["position_m"].IsSequence());
    ASSERT_EQ(e["position_m"].size(), 2u);
    const double x = e["position_m"][0].as<double>(), y = e["position_m"][1].as<double>();
    EXPECT_NEAR(std::hypot(x, y), e["distance_m"].as<double>(), 1e-6);
    EXPECT_GT(e["distance_m"].as<double>(), 1.0);  // the walker is 2.0-2.2 m away
    EXPECT_LT(e["distance_m"].as<double>(), 3.5);
  }
  EXPECT_GE(near_starts, 1);
  // Measured: 28 near frames of 45 fitted, median errors 1.3 deg and 21 %.
  EXPECT_GE(s.near_frames, 20);
  EXPECT_GE(s.near_truth_frames, 20);
  EXPECT_LT(s.median_near_azimuth_error_deg, 3.0);
  EXPECT_LT(s.median_near_distance_error_pct, 35.0);
  const ReplaySummary off = replay(false, dir / "off");
  EXPECT_EQ(off.near_frames, 0);
  for (const YAML::Node& e : ReadJsonLines(dir / "off" / "events.jsonl")) {
    if (e["kind"]) {
      EXPECT_EQ(e["kind"].as<std::string>(), "distant");
    }
  }
}

// The camera pose shifts by 2 pixels from frame 45 of the walk (written to `rec`).
// The first `frames` frames of `source`, those from shift_at on moved by
// shift_px to the right (resampled with `interpolation`).
void WriteShifted(const fs::path& source, const fs::path& rec, int frames, int shift_at, double shift_px,
                  int interpolation) {
  for (int i = 0; i < frames; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    cv::Mat image = cv::imread((source / name).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(image.empty()) << name;
    if (i >= shift_at) {
      const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, shift_px, 0, 1, 0);
      cv::Mat moved;
      cv::warpAffine(image, moved, shift, image.size(), interpolation, cv::BORDER_REPLICATE);
      image = moved;
    }
    cv::imwrite((rec / name).string(), image);
  }
}

void WriteShiftedWalk(const fs::path& walk, const fs::path& rec, int shift_at) {
  WriteShifted(walk, rec, 80, shift_at, 2.0, cv::INTER_LINEAR);  // 2 px to the right
}

// The first camera_moved event's frame (-1: none), and its message.
long FirstMove(const std::vector<YAML::Node>& events, std::string* message) {
  for (const YAML::Node& e : events)
    if (e["type"].as<std::string>() == "camera_moved") {
      *message = e["message"].as<std::string>();
      return e["frame"].as<long>();
    }
  return -1;
}

// camera_moved.resume false: camera_moved within a check interval, and no occluder event after it.
TEST_F(DemoReplay, ShiftedCameraRaisesCameraMovedAndStopsEventsWithoutResume) {
  const fs::path rec = testing::ScratchDir("umbrad_moved");
  constexpr int kShiftAt = 45;
  WriteShiftedWalk(Demo("walk"), rec, kShiftAt);
  const fs::path config = rec / "umbrad.yaml";
  std::ofstream(config) << "state_dir: " << (rec / "state").string() << "\ndefaults:\n  model: " << model_.string()
                        << "\n  fps: 25\n  camera_moved: {resume: false}\ncameras:\n  - name: replay\n    source: "
                        << rec.string() << "\n";
  ReplayOptions o;
  o.model_or_config = config.string();
  o.recording = rec.string();
  o.output_dir = (rec / "out").string();
  RunReplay(o);
  const auto events = ReadJsonLines(rec / "out" / "events.jsonl");
  std::string message;
  const long moved_at = FirstMove(events, &message);
  ASSERT_GE(moved_at, 0) << "no camera_moved event";
  EXPECT_GE(moved_at, kShiftAt);
  EXPECT_LE(moved_at, kShiftAt + 10) << "the default check runs every 10 frames";
  EXPECT_NE(message.find("until the camera is re-aligned"), std::string::npos) << message;
  for (const YAML::Node& e : events) {
    if (e["type"].as<std::string>() == "start" || e["type"].as<std::string>() == "update") {
      EXPECT_LT(e["frame"].as<long>(), moved_at) << "an occluder event after the camera moved";
    }
  }
  ExpectBalancedEvents(events);
}

// A camera that creeps by 0.3 px (a mount settling; resampled with Lanczos,
// close to an optical shift) from frame 40 of the static recording: below
// the move threshold, so no camera_moved, and its edges moving were read as
// light: 27-36 false events before. Registered (ECC) and undone, none; with
// camera_moved.compensate false the shift still starts events.
TEST_F(DemoReplay, SubPixelCameraShiftIsRegisteredAndUndone) {
  const fs::path rec = testing::ScratchDir("umbrad_subpixel");
  WriteShifted(Demo("static"), rec, 100, 40, 0.3, cv::INTER_LANCZOS4);
  auto starts = [&](bool compensate) {
    const fs::path config = rec / (compensate ? "on.yaml" : "off.yaml");
    std::ofstream(config) << "state_dir: " << (rec / "state").string() << "\ndefaults:\n  model: " << model_.string()
                          << "\n  fps: 25\n  camera_moved: {compensate: " << (compensate ? "true" : "false")
                          << "}\ncameras:\n  - name: replay\n    source: " << rec.string() << "\n";
    ReplayOptions o;
    o.model_or_config = config.string();
    o.recording = rec.string();
    o.output_dir = (rec / (compensate ? "out_on" : "out_off")).string();
    RunReplay(o);
    const auto events = ReadJsonLines(fs::path(o.output_dir) / "events.jsonl");
    int n = 0;
    for (const YAML::Node& e : events) {
      EXPECT_NE(e["type"].as<std::string>(), "camera_moved") << "0.3 px is below the move threshold";
      n += e["type"].as<std::string>() == "start";
    }
    ExpectBalancedEvents(events);
    return n;
  };
  EXPECT_EQ(starts(true), 0) << "the registered shift was not undone";
  EXPECT_GE(starts(false), 5) << "the shifted recording no longer shows the problem: the test proves nothing";
}

// By default a move ends the events, rebuilds the reference on the new view
// and detection resumes: the walker is reported again after the move.
TEST_F(DemoReplay, ShiftedCameraRaisesCameraMovedAndResumesOnTheNewView) {
  const fs::path rec = testing::ScratchDir("umbrad_moved_resume");
  constexpr int kShiftAt = 45;
  WriteShiftedWalk(Demo("walk"), rec, kShiftAt);
  ReplayOptions o;
  o.model_or_config = model_.string();
  o.recording = rec.string();
  o.output_dir = (rec / "out").string();
  o.fps = 25;
  RunReplay(o);
  const auto events = ReadJsonLines(rec / "out" / "events.jsonl");
  std::string message;
  const long moved_at = FirstMove(events, &message);
  ASSERT_GE(moved_at, 0) << "no camera_moved event";
  EXPECT_LE(moved_at, kShiftAt + 10);
  EXPECT_NE(message.find("detection resumes"), std::string::npos) << message;
  int moves = 0;
  long starts_after = 0;
  for (const YAML::Node& e : events) {
    moves += e["type"].as<std::string>() == "camera_moved";
    if (e["type"].as<std::string>() == "start" && e["frame"].as<long>() > moved_at) ++starts_after;
  }
  EXPECT_EQ(moves, 1) << "one move, not one per check against the new reference";
  EXPECT_GE(starts_after, 1) << "no occluder event after the reference was rebuilt: the daemon went blind";
  ExpectBalancedEvents(events);
}

// A light switched on (every frame 1.5 times brighter from frame 40, in
// linear light): a `rebaseline` event, not an occluder event; the reference
// is rebuilt and the rest of the static scene stays quiet.
TEST_F(DemoReplay, GlobalLightJumpRebaselinesInsteadOfAlarming) {
  const fs::path rec = testing::ScratchDir("umbrad_jump");
  auto to_linear = [](double e) { return e <= 0.04045 ? e / 12.92 : std::pow((e + 0.055) / 1.055, 2.4); };
  auto to_srgb = [](double l) { return l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1 / 2.4) - 0.055; };
  for (int i = 0; i < 80; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    cv::Mat image = cv::imread((Demo("static") / name).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(image.type(), CV_8UC1) << name;
    if (i >= 40)
      for (int v = 0; v < image.rows; ++v)
        for (int u = 0; u < image.cols; ++u) {
          const double l = std::min(1.0, 1.5 * to_linear(image.at<std::uint8_t>(v, u) / 255.0));
          image.at<std::uint8_t>(v, u) = static_cast<std::uint8_t>(std::lround(255 * to_srgb(l)));
        }
    cv::imwrite((rec / name).string(), image);
  }
  ReplayOptions o;
  o.model_or_config = model_.string();
  o.recording = rec.string();
  o.output_dir = (rec / "out").string();
  o.fps = 25;
  const ReplaySummary s = RunReplay(o);
  EXPECT_EQ(s.events, 0) << "the light jump raised occluder events";
  const auto events = ReadJsonLines(rec / "out" / "events.jsonl");
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0]["type"].as<std::string>(), "rebaseline");
  EXPECT_EQ(events[0]["frame"].as<long>(), 40);
  // 10 reference frames at the start, the jump frame (neither solved nor kept), 10 after it.
  EXPECT_EQ(s.reference, 21);
}

// On the 16-bit distant-occluder recording, `umbra
// diff` of frame 0 against each later frame puts its most negative texel
// within two texels of the occluder's true direction (from the recording's
// per-frame truth).
TEST_F(DemoReplay, DiffOfTheDistantRecordingFindsTheOccluder) {
  const fs::path out = testing::ScratchDir("umbrad_distant");
  for (int i = 1; i <= 4; ++i) {
    char name[32], truth_name[48];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    std::snprintf(truth_name, sizeof truth_name, "truth/frame_%05d.yaml", i);
    const fs::path diff = out / fmt::format("diff_{}.exr", i);
    ASSERT_EQ(RunUmbra({"umbra", "diff", model_.string(), (Demo("distant") / "frame_00000.png").string(),
                        (Demo("distant") / name).string(), "-o", diff.string()}),
              0);
    const EnvImage map = ReadExr(diff.string());
    int best = -1;
    for (int t = 0; t < map.height * map.width; ++t)
      if (map.Kept(t / map.width, t % map.width) &&
          (best < 0 || map.data[static_cast<size_t>(t) * map.channels] <
                           map.data[static_cast<size_t>(best) * map.channels]))
        best = t;
    ASSERT_GE(best, 0);
    const double az = 360.0 * (best % map.width + 0.5) / map.width;
    const double el = 90.0 - 180.0 * (best / map.width + 0.5) / map.height;
    const YAML::Node truth = YAML::LoadFile((Demo("distant") / truth_name).string())["occluder"];
    const double true_az = truth["azimuth_deg"].as<double>();
    const double true_el = truth["elevation_centre_deg"].as<double>();
    const double texel_deg = 360.0 / map.width;
    double daz = std::fmod(std::fabs(az - true_az), 360.0);
    daz = std::min(daz, 360.0 - daz);
    EXPECT_LE(daz, 2 * texel_deg) << "frame " << i << ": azimuth " << az << " vs " << true_az;
    EXPECT_LE(std::fabs(el - true_el), 2 * texel_deg + truth["height_deg"].as<double>() / 2)
        << "frame " << i << ": elevation " << el << " vs the occluder's " << true_el;
  }
}

// ---- the umbrad binary, as a subprocess

fs::path UmbradBinary() {
  const char* dir = std::getenv("UMBRA_BINARY_DIR");
  return fs::path(dir ? dir : ".") / "daemon" / "umbrad";
}

// Starts umbrad with `args`, stdout+stderr into `log`.
pid_t Spawn(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> all = {UmbradBinary().string()};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) return -1;
  testing::KillAtTestEnd(pid);
  return pid;
}

// Waits for the process; returns its exit status, or -1 if it is still running after
// `seconds` (times testing::TimeScale(): the sanitizer build runs slower).
int WaitExit(pid_t pid, double seconds) {
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds * testing::TimeScale());
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return -1;
}

bool WaitFor(const std::function<bool()>& condition, double seconds) {
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds * testing::TimeScale());
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return condition();
}

class UmbradProcess : public DemoReplay {
 protected:
  // A configuration replaying the walk as fast as it can, once; `model` replaces the demo model.
  fs::path WriteFastConfig(const fs::path& dir, const std::string& model = "") {
    const fs::path config = dir / "umbrad.yaml";
    std::ofstream(config) << "state_dir: " << (dir / "state").string() << "\n"
                          << "defaults:\n  model: " << (model.empty() ? model_.string() : model)
                          << "\n  realtime: false\n  loop: false\n"
                          << "cameras:\n  - name: demo\n    source: " << Demo("walk").string() << "\n";
    return config;
  }
  // A configuration replaying the walk in real time (9 s), looping if asked.
  fs::path WriteConfig(const fs::path& dir, bool loop) {
    const fs::path config = dir / "umbrad.yaml";
    std::ofstream(config) << "state_dir: " << (dir / "state").string() << "\n"
                          << "defaults:\n  model: " << model_.string() << "\n  realtime: true\n"
                          << "  loop: " << (loop ? "true" : "false") << "\n  status: {interval_s: 0.5}\n"
                          << "cameras:\n  - name: demo\n    source: " << Demo("walk").string() << "\n";
    return config;
  }
};

// SIGTERM in the middle of a replay leaves a valid
// event log whose every start has an end, and exits 0.
TEST_F(UmbradProcess, SigtermMidEventClosesEveryEvent) {
  const fs::path dir = testing::ScratchDir("umbrad_sigterm");
  const fs::path config = WriteConfig(dir, false);
  const fs::path events = dir / "state" / "demo" / "events.jsonl";
  const pid_t pid = Spawn({"--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  const bool started = WaitFor([&] { return ReadText(events).find("\"start\"") != std::string::npos; }, 60);
  kill(pid, SIGTERM);
  const int rc = WaitExit(pid, 30);
  ASSERT_TRUE(started) << "no event started within 60 s; log:\n" << ReadText(dir / "log.txt");
  EXPECT_EQ(rc, 0) << ReadText(dir / "log.txt");
  const std::string text = ReadText(events);
  EXPECT_EQ(text.back(), '\n') << "the log ends in a partial line";
  const auto lines = ReadJsonLines(events);
  ExpectBalancedEvents(lines);
  EXPECT_EQ(lines.back()["type"].as<std::string>(), "end");
}

// SIGHUP with a broken configuration keeps the daemon
// running on the old one; a valid one is taken up.
TEST_F(UmbradProcess, SighupWithBrokenConfigKeepsRunning) {
  const fs::path dir = testing::ScratchDir("umbrad_sighup");
  const fs::path config = WriteConfig(dir, true);
  const fs::path status = dir / "state" / "demo" / "status.json";
  const pid_t pid = Spawn({"--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  ASSERT_TRUE(WaitFor([&] { return fs::exists(status); }, 60)) << ReadText(dir / "log.txt");
  const std::string good = ReadText(config);
  std::ofstream(config) << good << "    detection: {false_alarm: 7}\n";  // out of range
  kill(pid, SIGHUP);
  std::this_thread::sleep_for(std::chrono::seconds(2));
  EXPECT_EQ(WaitExit(pid, 0.1), -1) << "umbrad exited after SIGHUP with a broken configuration";
  const std::string log = ReadText(dir / "log.txt");
  EXPECT_NE(log.find("refused"), std::string::npos) << log;
  EXPECT_NE(log.find("false_alarm"), std::string::npos) << "the message names the bad key:\n" << log;
  // Frames keep flowing: the status file keeps being rewritten.
  const auto before = fs::last_write_time(status);
  EXPECT_TRUE(WaitFor([&] { return fs::last_write_time(status) != before; }, 5));
  kill(pid, SIGTERM);
  EXPECT_EQ(WaitExit(pid, 30), 0);
  ExpectBalancedEvents(ReadJsonLines(dir / "state" / "demo" / "events.jsonl"));
}

// A SIGTERM early in the start-up (during parsing, the configuration or the
// model load) is a clean stop: exit 0, within about half a second once
// the process is loaded (the limit allows for a loaded test machine, where
// loading alone takes a second or more).
TEST_F(UmbradProcess, SigtermRightAfterStartIsACleanStop) {
  for (const double delay_s : {0.01, 0.05, 0.3}) {
    const fs::path dir = testing::ScratchDir("umbrad_early_term");
    const fs::path config = WriteConfig(dir, true);
    const pid_t pid = Spawn({"--config", config.string()}, dir / "log.txt");
    ASSERT_GT(pid, 0);
    std::this_thread::sleep_for(std::chrono::duration<double>(delay_s));
    ASSERT_EQ(kill(pid, SIGTERM), 0);
    const auto sent = std::chrono::steady_clock::now();
    const int rc = WaitExit(pid, 30);
    const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
    EXPECT_EQ(rc, 0) << "SIGTERM " << delay_s << " s after the start; log:\n" << ReadText(dir / "log.txt");
    EXPECT_LT(took_s, 3.0) << "SIGTERM " << delay_s << " s after the start took " << took_s << " s; log:\n"
                           << ReadText(dir / "log.txt");
    const fs::path events = dir / "state" / "demo" / "events.jsonl";
    if (fs::exists(events)) {
      const std::string text = ReadText(events);
      EXPECT_TRUE(text.empty() || text.back() == '\n');
    }
  }
}

// Ids never repeat for a camera across restarts, every line names its run,
// and a start a crashed daemon left open is ended (reason restart) before
// anything new.
TEST_F(UmbradProcess, RestartAfterSigkillEndsTheOpenEventAndKeepsIdsUnique) {
  const fs::path dir = testing::ScratchDir("umbrad_restart");
  const fs::path events = dir / "state" / "demo" / "events.jsonl";
  const pid_t first = Spawn({"--config", WriteConfig(dir, false).string()}, dir / "log1.txt");
  ASSERT_GT(first, 0);
  const bool started = WaitFor([&] { return ReadText(events).find("\"start\"") != std::string::npos; }, 60);
  kill(first, SIGKILL);
  WaitExit(first, 30);
  ASSERT_TRUE(started) << ReadText(dir / "log1.txt");
  std::vector<YAML::Node> before = ReadJsonLines(events);
  std::map<long, int> open;
  std::set<long> old_ids;
  std::set<std::string> old_runs;
  for (const YAML::Node& e : before) {
    ASSERT_TRUE(e["run"]) << "a line without its run id";
    old_runs.insert(e["run"].as<std::string>());
    const std::string type = e["type"].as<std::string>();
    if (type == "start") ++open[e["id"].as<long>()], old_ids.insert(e["id"].as<long>());
    if (type == "end") --open[e["id"].as<long>()];
  }
  std::set<long> left_open;
  for (const auto& [id, n] : open)
    if (n > 0) left_open.insert(id);
  ASSERT_FALSE(left_open.empty()) << "the SIGKILL came after every event had ended";

  const pid_t second = Spawn({"--config", WriteFastConfig(dir).string()}, dir / "log2.txt");
  ASSERT_GT(second, 0);
  ASSERT_EQ(WaitExit(second, 300), 0) << ReadText(dir / "log2.txt");
  const std::vector<YAML::Node> all = ReadJsonLines(events);
  ASSERT_GT(all.size(), before.size());
  ExpectBalancedEvents(all);
  std::size_t i = before.size();
  for (; i < all.size() && all[i]["reason"]; ++i) {
    EXPECT_EQ(all[i]["type"].as<std::string>(), "end");
    EXPECT_EQ(all[i]["reason"].as<std::string>(), "restart");
    EXPECT_EQ(left_open.erase(all[i]["id"].as<long>()), 1u) << "an end for an event that was not open";
  }
  EXPECT_TRUE(left_open.empty()) << left_open.size() << " open event(s) got no restart end before the new lines";
  std::set<std::string> new_runs;
  long new_starts = 0;
  for (std::size_t j = before.size(); j < all.size(); ++j) {
    ASSERT_TRUE(all[j]["run"]);
    new_runs.insert(all[j]["run"].as<std::string>());
    if (all[j]["type"].as<std::string>() == "start") {
      ++new_starts;
      EXPECT_EQ(old_ids.count(all[j]["id"].as<long>()), 0u) << "id " << all[j]["id"] << " used by both runs";
    }
  }
  EXPECT_GT(new_starts, 0) << "the second run started no event";
  ASSERT_EQ(new_runs.size(), 1u);
  EXPECT_EQ(old_runs.count(*new_runs.begin()), 0u) << "the second run reused the first one's run id";
}

// Event lines that cannot be written are not reported as written, and the
// daemon's exit says so.
TEST_F(UmbradProcess, UnwritableEventLogExitsNonzeroAndCountsTheLostLines) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "skipped: no /dev/full";
  const fs::path dir = testing::ScratchDir("umbrad_full");
  fs::create_directories(dir / "state" / "demo");
  fs::create_symlink("/dev/full", dir / "state" / "demo" / "events.jsonl");  // every write: ENOSPC
  const pid_t pid = Spawn({"--config", WriteFastConfig(dir).string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  const int rc = WaitExit(pid, 300);
  const std::string log = ReadText(dir / "log.txt");
  EXPECT_NE(rc, 0) << log;
  EXPECT_NE(rc, -1) << log;
  EXPECT_NE(log.find("never reached"), std::string::npos) << log;
  EXPECT_EQ(log.find("events written"), std::string::npos) << log;
  EXPECT_EQ(log.find("event line(s) written to"), std::string::npos) << log;
}

// SIGHUP with a configuration that validates but names a missing model: the
// model is loaded before the old pipeline stops, so the running one stays.
TEST_F(UmbradProcess, SighupWithMissingModelKeepsTheRunningPipeline) {
  const fs::path dir = testing::ScratchDir("umbrad_sighup_model");
  const fs::path config = WriteConfig(dir, true);
  const fs::path status = dir / "state" / "demo" / "status.json";
  const pid_t pid = Spawn({"--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  ASSERT_TRUE(WaitFor([&] { return fs::exists(status); }, 60)) << ReadText(dir / "log.txt");
  std::string text = ReadText(config);
  const std::string missing = (dir / "nonexistent" / "x.model").string();
  text.replace(text.find(model_.string()), model_.string().size(), missing);
  std::ofstream(config) << text;
  kill(pid, SIGHUP);
  ASSERT_TRUE(WaitFor([&] { return ReadText(dir / "log.txt").find("refused") != std::string::npos; }, 30))
      << ReadText(dir / "log.txt");
  EXPECT_EQ(WaitExit(pid, 0.1), -1) << "umbrad exited after SIGHUP with a missing model";
  const std::string log = ReadText(dir / "log.txt");
  EXPECT_NE(log.find("x.model"), std::string::npos) << "the message names the model:\n" << log;
  EXPECT_FALSE(fs::exists(dir / "nonexistent")) << "a reload created the missing model's directory";
  // Frames keep flowing: the status file keeps being rewritten.
  const auto before = fs::last_write_time(status);
  EXPECT_TRUE(WaitFor([&] { return fs::last_write_time(status) != before; }, 5));
  kill(pid, SIGTERM);
  EXPECT_EQ(WaitExit(pid, 30), 0) << ReadText(dir / "log.txt");
  ExpectBalancedEvents(ReadJsonLines(dir / "state" / "demo" / "events.jsonl"));
}

TEST_F(UmbradProcess, CheckConfigNamesTheBadKeyAndExits2) {
  const fs::path dir = testing::ScratchDir("umbrad_check");
  const fs::path config = dir / "bad.yaml";
  std::ofstream(config) << "cameras:\n  - name: demo\n    source: x\n    model: m\n    refrence: {policy: ema}\n";
  const pid_t pid = Spawn({"--check-config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  EXPECT_EQ(WaitExit(pid, 30), 2);
  const std::string log = ReadText(dir / "log.txt");
  EXPECT_NE(log.find("bad.yaml:5"), std::string::npos) << log;
  EXPECT_NE(log.find("refrence"), std::string::npos) << log;
}

}  // namespace
}  // namespace umbra
