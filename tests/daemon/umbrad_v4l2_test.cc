// The daemon's pipeline on a V4L2 camera that is unplugged mid-stream and
// comes back: RunCamera with the capture on the
// emulated device (tests/daemon/emulated_v4l2.h) fed with frames of the
// bundled static recording. Expected: camera_lost, then camera_found, then
// frames solved again against a rebuilt reference; no occluder event.
#include <atomic>
#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "cli/commands.h"
#include "daemon/config.h"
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

TEST(UmbradV4l2, UnplugAndReplugGiveCameraLostThenFoundAndFramesResume) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const fs::path dir = testing::ScratchDir("umbrad_v4l2");
  const fs::path model_path = dir / "demo.model";
  ASSERT_EQ(RunUmbra({"umbra", "build", (testing::SourceDir() / "scenes/demo/scene.yaml").string(), "-o",
                      model_path.string(), "-q"}),
            0);
  // The static recording's frames (256 x 256 8-bit grey), in turn.
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 30; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    frames.push_back(cv::imread((testing::SourceDir() / "recordings/demo/static" / name).string(),
                                cv::IMREAD_UNCHANGED));
    ASSERT_EQ(frames.back().type(), CV_8UC1) << name;
  }
  EmulatedV4l2Config device;
  device.formats = {{V4L2_PIX_FMT_GREY, {{256, 256}}, ""}};
  device.frame_rates = {25};
  device.controls = TypicalUvcControls();
  device.generator = [&frames](const EmulatedFrameInfo& info) {
    const cv::Mat& f = frames[info.index % frames.size()];
    std::vector<std::uint8_t> bytes(static_cast<size_t>(info.bytesperline) * info.height, 0);
    for (int v = 0; v < info.height; ++v)
      std::memcpy(bytes.data() + static_cast<size_t>(v) * info.bytesperline, f.ptr(v), info.width);
    return bytes;
  };
  EmulatedFrameBehaviour unplug;
  unplug.unplug = true;
  unplug.replug_after_opens = 2;
  device.script[25] = unplug;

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
  std::unique_ptr<FrameSource> source =
      OpenV4l2Source(camera, std::make_unique<EmulatedV4l2Device>(device));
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

}  // namespace
}  // namespace umbra
