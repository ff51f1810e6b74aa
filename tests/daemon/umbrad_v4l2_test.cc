// The daemon's pipeline on a V4L2 camera that is unplugged mid-stream and
// comes back: RunCamera with the capture on the
// emulated device (tests/daemon/emulated_v4l2.h) fed with frames of the
// bundled static recording. Expected: camera_lost, then camera_found, then
// frames solved again against a rebuilt reference; no occluder event.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "cli/commands.h"
#include "daemon/config.h"
#include "daemon/outputs.h"
#include "daemon/pipeline.h"
#include "daemon/source.h"
#include "io/model_file.h"
#include "tests/daemon/emulated_v4l2.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

// Records what the pipeline reports and stops the run after `frames` frames.
class CountingSink final : public EventSink {
 public:
  CountingSink(long frames, std::atomic<bool>* stop) : frames_(frames), stop_(stop) {}
  void OnEvent(const DaemonEvent& e) override {
    events.push_back(e);
    if (e.type == "camera_found") found_at = results.size();
  }
  void OnFrame(const FrameResult& r, const PipelineView&) override {
    results.push_back(r.kind);
    if (static_cast<long>(results.size()) >= frames_) *stop_ = true;
  }
  std::vector<DaemonEvent> events;
  std::vector<FrameResult::Kind> results;
  size_t found_at = 0;  // frames seen before camera_found

 private:
  long frames_;
  std::atomic<bool>* stop_;
};

// I = invalid, R = reference, S = solved, F = failed, one letter per frame.
std::string KindString(const std::vector<FrameResult::Kind>& kinds) {
  std::string s;
  for (FrameResult::Kind k : kinds) s += "IRSF"[static_cast<int>(k)];
  return s;
}

// The demo model: ctest's demo_model fixture's, else built once per test binary run.
fs::path DemoModel() {
  static const fs::path path = [] {
    if (fs::path prebuilt = testing::PrebuiltDemoModel(); !prebuilt.empty()) return prebuilt;
    const fs::path dir = testing::ScratchDir("umbrad_v4l2");
    const fs::path model_path = dir / "demo.model";
    EXPECT_EQ(RunUmbra({"umbra", "build", (testing::SourceDir() / "scenes/demo/scene.yaml").string(), "-o",
                        model_path.string(), "-q"}),
              0);
    return model_path;
  }();
  return path;
}

// A 256 x 256 GREY camera showing the static recording's frames in turn,
// unplugged instead of delivering each frame in `unplug_at` (open then fails
// twice before the device is back).
EmulatedV4l2Config StaticCamera(const std::vector<std::uint64_t>& unplug_at) {
  auto frames = std::make_shared<std::vector<cv::Mat>>();
  for (int i = 0; i < 30; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    frames->push_back(cv::imread((testing::SourceDir() / "recordings/demo/static" / name).string(),
                                 cv::IMREAD_UNCHANGED));
    EXPECT_EQ(frames->back().type(), CV_8UC1) << name;
  }
  EmulatedV4l2Config device;
  device.formats = {{V4L2_PIX_FMT_GREY, {{256, 256}}, ""}};
  device.frame_rates = {25};
  device.controls = TypicalUvcControls();
  device.generator = [frames](const EmulatedFrameInfo& info) {
    const cv::Mat& f = (*frames)[info.index % frames->size()];
    std::vector<std::uint8_t> bytes(static_cast<size_t>(info.bytesperline) * info.height, 0);
    for (int v = 0; v < info.height; ++v)
      std::memcpy(bytes.data() + static_cast<size_t>(v) * info.bytesperline, f.ptr(v), info.width);
    return bytes;
  };
  EmulatedFrameBehaviour unplug;
  unplug.unplug = true;
  unplug.replug_after_opens = 2;
  for (std::uint64_t n : unplug_at) device.script[n] = unplug;
  return device;
}

CameraConfig EmulatedCameraConfig() {
  CameraConfig camera;
  camera.name = "emulated";
  camera.source = "v4l2:/dev/video0";
  camera.fps = 25;
  camera.v4l2.width = 256;
  camera.v4l2.height = 256;
  camera.v4l2.format = "GREY";
  camera.v4l2.timeout_ms = 500;
  camera.v4l2.controls = {{"exposure_time_absolute", 0, 150}, {"gain", 0, 0}};
  camera.v4l2.reconnect_initial_s = 0.01;
  camera.v4l2.reconnect_max_s = 0.05;
  return camera;
}

// This process's resident size and heap in use, bytes (daemon/outputs.h ProcessMemory).
double ResidentBytes() {
  double resident_mb = 0, heap_mb = 0;
  ProcessMemory(&resident_mb, &heap_mb);
  return resident_mb * 1e6;
}
double HeapInUseBytes() {
  double resident_mb = 0, heap_mb = 0;
  ProcessMemory(&resident_mb, &heap_mb);
  return heap_mb * 1e6;
}

TEST(UmbradV4l2, UnplugAndReplugGiveCameraLostThenFoundAndFramesResume) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const fs::path model_path = DemoModel();
  const CameraConfig camera = EmulatedCameraConfig();
  std::unique_ptr<FrameSource> source =
      OpenV4l2Source(camera, std::make_unique<EmulatedV4l2Device>(StaticCamera({25})));
  std::atomic<bool> stop{false};
  CountingSink sink(60, &stop);
  ASSERT_EQ(RunCamera(camera, LoadModel(model_path.string()), source.get(), &sink, stop), 0);

  std::vector<std::string> types;
  for (const DaemonEvent& e : sink.events) types.push_back(e.type);
  ASSERT_EQ(types, (std::vector<std::string>{"camera_lost", "camera_found"}))
      << "a static scene: the loss and the return, nothing else";
  EXPECT_FALSE(sink.events[0].message.empty());
  EXPECT_EQ(source->reconnects(), 1);
  // After the return a new reference is built (10 frames), then frames are
  // solved again. (Live frames are skipped while the solve is busy, so the
  // device's frame numbers are not the pipeline's.)
  ASSERT_GE(sink.results.size(), 60u);
  const std::string kinds = KindString(sink.results);
  ASSERT_GT(sink.found_at, 0u);
  EXPECT_EQ(kinds.substr(sink.found_at, 11), "RRRRRRRRRRS") << kinds << " (camera_found after " << sink.found_at << ")";
  EXPECT_EQ(kinds.find_first_not_of("RS"), std::string::npos) << kinds;
  // The controls were applied again on the reopened device.
  const std::string describe = source->Describe();
  EXPECT_NE(describe.find("exposure_time_absolute"), std::string::npos) << describe;
}

// Unplug and replug, again and again (UMBRA_SOAK_CYCLES times, default 3;
// scripts/soak.sh runs 100): every camera_lost is followed by its
// camera_found, one reconnect per cycle, no other event, frames solved
// after the last return, and (from 20 cycles on) the heap in use at
// comparable moments does not grow from the first half to the second.
TEST(UmbradV4l2, RepeatedUnplugCyclesEachEndInCameraFound) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const char* env = std::getenv("UMBRA_SOAK_CYCLES");
  const int cycles = env ? std::max(1, std::atoi(env)) : 3;
  // Device frames between unplugs: the emulated device is not paced and the
  // pipeline takes the newest frame, so this leaves it time for a new
  // reference (10 frames) and frames solved after it in every cycle.
  constexpr int kPeriod = 5000;
  std::vector<std::uint64_t> unplug_at;
  for (int k = 0; k < cycles; ++k) unplug_at.push_back(25 + static_cast<std::uint64_t>(k) * kPeriod);
  const CameraConfig camera = EmulatedCameraConfig();
  EmulatedV4l2Config device = StaticCamera(unplug_at);
  device.max_log_entries = 1000;  // the device's own record of every ioctl is not the daemon's memory
  std::unique_ptr<FrameSource> source = OpenV4l2Source(camera, std::make_unique<EmulatedV4l2Device>(device));
  std::atomic<bool> stop{false};
  // Stops after the last camera_found and some solved frames after it.
  class CycleSink final : public EventSink {
   public:
    CycleSink(int cycles, std::atomic<bool>* stop) : cycles_(cycles), stop_(stop) {}
    void OnEvent(const DaemonEvent& e) override {
      types.push_back(e.type);
      // The heap at each loss after frames were solved on the cycle's own
      // reference: one state of the pipeline (reference folded), comparable
      // from cycle to cycle.
      if (e.type == "camera_lost" && solved_in_cycle.size() > static_cast<size_t>(found) &&
          solved_in_cycle[static_cast<size_t>(found)] > 0)
        heap_at_loss.push_back(HeapInUseBytes());
      if (e.type == "camera_found") {
        ++found;
        // Memory after the first return, half way (allocator pools warmed up) and at the end.
        if (found == 1 || found == std::max(1, cycles_ / 2) || found == cycles_) rss_at_found.push_back(ResidentBytes());
      }
    }
    void OnFrame(const FrameResult& r, const PipelineView&) override {
      if (r.kind != FrameResult::Kind::kSolved) return;
      if (solved_in_cycle.size() <= static_cast<size_t>(found)) solved_in_cycle.resize(static_cast<size_t>(found) + 1, 0);
      ++solved_in_cycle[static_cast<size_t>(found)];
      if (found == cycles_ && ++solved_after_last_ >= 5) *stop_ = true;
    }
    std::vector<int> solved_in_cycle;  // frames solved before the first return, after each
    std::vector<std::string> types;
    std::vector<double> rss_at_found, heap_at_loss;
    int found = 0;

   private:
    int cycles_;
    int solved_after_last_ = 0;
    std::atomic<bool>* stop_;
  } sink(cycles, &stop);
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(RunCamera(camera, LoadModel(DemoModel().string()), source.get(), &sink, stop), 0);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(static_cast<int>(sink.types.size()), 2 * cycles);
  for (int k = 0; k < cycles; ++k) {
    EXPECT_EQ(sink.types[2 * k], "camera_lost") << "cycle " << k;
    EXPECT_EQ(sink.types[2 * k + 1], "camera_found") << "cycle " << k;
  }
  EXPECT_EQ(source->reconnects(), cycles);
  // Frames were solved after the last return (the run stops on them); how
  // many cycles got a new reference and solved frames depends on the
  // machine's speed (the emulated device is not paced), so it is reported.
  ASSERT_EQ(static_cast<int>(sink.solved_in_cycle.size()), cycles + 1);
  EXPECT_GE(sink.solved_in_cycle.back(), 5);
  const auto cycles_solved = std::count_if(sink.solved_in_cycle.begin() + 1, sink.solved_in_cycle.end(),
                                           [](int n) { return n > 0; });
  ASSERT_GE(sink.rss_at_found.size(), 1u);
  const size_t half = sink.rss_at_found.size() > 2 ? 1 : 0;
  // Median heap at the comparable losses of the first and of the second half.
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const size_t losses = sink.heap_at_loss.size();
  const double heap_growth_mb =
      losses >= 4 ? (median({sink.heap_at_loss.begin() + static_cast<long>(losses / 2), sink.heap_at_loss.end()}) -
                     median({sink.heap_at_loss.begin(), sink.heap_at_loss.begin() + static_cast<long>(losses / 2)})) /
                        1e6
                  : 0.0;
  std::printf("%d unplug cycles in %.1f s (%ld of them with frames solved on a new reference): every camera_lost "
              "matched by a camera_found; heap in use at those cycles' losses: median %+.2f MB from the first half "
              "to the second (%zu losses); resident %.1f MB at the first return, %+.1f at half way, %+.1f at the "
              "last\n",
              cycles, seconds, static_cast<long>(cycles_solved), heap_growth_mb, losses,
              sink.rss_at_found.front() / 1e6, (sink.rss_at_found[half] - sink.rss_at_found.front()) / 1e6,
              (sink.rss_at_found.back() - sink.rss_at_found[half]) / 1e6);
  // The memory criterion is the soak's (scripts/soak.sh, 100 cycles); a few
  // cycles are too few to tell a leak from the allocator's working set.
  if (cycles >= 20) {
    EXPECT_GE(losses, 8u) << "too few comparable cycles to tell";
    EXPECT_LT(heap_growth_mb, 1.0) << "heap in use grows with the unplug cycles";
  }
}

}  // namespace
}  // namespace umbra
