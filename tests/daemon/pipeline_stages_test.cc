// The stages of umbrad's per-frame walk (daemon/pipeline.h) on small
// synthetic inputs, each through its own API: the reference policies
// (fixed, file, ema frozen while anything is detected, lag k), the gain,
// the gated tracker, the camera-moved check, and the typed camera-state
// messages the capture side sends (CameraLost, CameraFound, SourceEnded).
#include <atomic>
#include <cmath>
#include <deque>
#include <string>
#include <variant>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/pipeline/camera_moved.h"
#include "daemon/pipeline/capture.h"
#include "daemon/pipeline/gain.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/track.h"
#include "estimator/random.h"

namespace umbra {
namespace {

constexpr int kPixels = 6;

// A one-channel frame of kPixels pixels, all `value`, pixel i offset by i.
Eigen::MatrixXf Frame(float value) {
  Eigen::MatrixXf y(kPixels, 1);
  for (int i = 0; i < kPixels; ++i) y(i, 0) = value + static_cast<float>(i);
  return y;
}

std::vector<std::uint8_t> AllValid() { return std::vector<std::uint8_t>(kPixels, 1); }

ReferenceOptions Options(ReferencePolicy policy, int frames) {
  ReferenceOptions o;
  o.policy = policy;
  o.frames = frames;
  return o;
}

TEST(ReferenceStage, FixedIsTheMeanOfTheCollectedFramesAndNeverMoves) {
  ReferenceStage stage(Options(ReferencePolicy::kFixed, 3), kPixels);
  EXPECT_FALSE(stage.ready());
  EXPECT_FALSE(stage.Collect(Frame(10), AllValid(), 10));
  EXPECT_FALSE(stage.Collect(Frame(20), AllValid(), 10));
  std::vector<std::uint8_t> one_bad = AllValid();
  one_bad[4] = 0;
  EXPECT_TRUE(stage.Collect(Frame(60), one_bad, 10));  // the third frame completes it
  ASSERT_TRUE(stage.ready());
  EXPECT_EQ(stage.collected(), 3);
  for (int i = 0; i < kPixels; ++i) EXPECT_FLOAT_EQ(stage.reference()(i, 0), 30 + i) << i;
  // A pixel invalid in any collected frame is invalid in the reference.
  EXPECT_EQ(stage.reference_valid()[4], 0);
  EXPECT_EQ(stage.reference_valid()[3], 1);
  EXPECT_TRUE(stage.pixel_noise().initialised());
  // Quiet frames do not move it.
  for (int t = 0; t < 5; ++t) stage.Update(Frame(100), AllValid(), /*detecting=*/false);
  EXPECT_FLOAT_EQ(stage.reference()(0, 0), 30);
  stage.Reset();
  EXPECT_FALSE(stage.ready());
  EXPECT_EQ(stage.collected(), 0);
}

// Each pixel gets its own variance from the reference frames (gain
// compensated: a frame-wide flicker adds nothing), and only event-free frames
// (detecting false) update it.
TEST(ReferenceStage, PerPixelNoiseFromTheReferenceFramesAndEventFreeFrames) {
  constexpr int kBig = 400;
  ReferenceOptions o = Options(ReferencePolicy::kFixed, 8);
  o.noise.prior_frames = 0;  // the raw per-pixel estimate
  ReferenceStage stage(o, kBig);
  Random rng(3, 1);
  auto frame = [&](double gain, double noisy_sigma) {
    Eigen::MatrixXf y(kBig, 1);
    for (int i = 0; i < kBig; ++i)
      y(i, 0) = static_cast<float>(gain * (1.0 + (i < kBig / 2 ? noisy_sigma : 0.01) * rng.Gaussian()));
    return y;
  };
  const std::vector<std::uint8_t> valid(kBig, 1);
  for (int k = 0; k < 8; ++k) stage.Collect(frame(1 + 0.05 * (k % 2), 0.06), valid, 10);
  ASSERT_TRUE(stage.ready());
  const Eigen::VectorXd var = stage.PixelVariance();
  double noisy = 0, quiet = 0;
  for (int i = 0; i < kBig; ++i) (i < kBig / 2 ? noisy : quiet) += var[i] / (kBig / 2);
  // 36x the variance where the noise is 6x: a global a y + b fit cannot tell these
  // pixels apart (all have y = 1); the 5% flicker (var 2.5e-3) is not in either.
  EXPECT_NEAR(noisy / 3.6e-3, 1, 0.3);
  EXPECT_NEAR(quiet / 1e-4, 1, 0.3);
  // Frames with something detected leave the estimate alone; event-free ones update it.
  EXPECT_FALSE(stage.Update(frame(1, 0.2), valid, /*detecting=*/true));
  EXPECT_EQ(stage.noise_updates(), 0);
  EXPECT_EQ(stage.PixelVariance(), var);
  EXPECT_TRUE(stage.Update(frame(1, 0.2), valid, /*detecting=*/false));
  EXPECT_EQ(stage.noise_updates(), 1);
  EXPECT_GT(stage.PixelVariance()[0] + stage.PixelVariance()[1], var[0] + var[1]);
  stage.Reset();
  EXPECT_FALSE(stage.pixel_noise().initialised());
  EXPECT_TRUE(stage.collected_frames().empty());
}

TEST(ReferenceStage, AtLeastTwoFramesAreCollected) {
  ReferenceStage stage(Options(ReferencePolicy::kFixed, 1), kPixels);
  EXPECT_FALSE(stage.Collect(Frame(1), AllValid(), 10));  // the noise model needs two
  EXPECT_TRUE(stage.Collect(Frame(3), AllValid(), 10));
  EXPECT_FLOAT_EQ(stage.reference()(0, 0), 2);
}

TEST(ReferenceStage, FileIsTheGivenFrameAndTheCollectedFramesOnlyFitTheNoise) {
  const Eigen::MatrixXf file = Frame(500);
  std::vector<std::uint8_t> file_valid = AllValid();
  file_valid[1] = 0;
  ReferenceStage stage(Options(ReferencePolicy::kFile, 2), kPixels, file, file_valid);
  EXPECT_FALSE(stage.Collect(Frame(10), AllValid(), 10));
  EXPECT_TRUE(stage.Collect(Frame(12), AllValid(), 10));
  for (int i = 0; i < kPixels; ++i) EXPECT_FLOAT_EQ(stage.reference()(i, 0), 500 + i) << i;
  EXPECT_EQ(stage.reference_valid(), file_valid);
  EXPECT_EQ(stage.base_valid(), file_valid);
  EXPECT_EQ(stage.pixel_noise().reference_frames(), 2);  // the collected frames went to the noise model
  stage.Update(Frame(0), AllValid(), false);
  EXPECT_FLOAT_EQ(stage.reference()(0, 0), 500);
}

TEST(ReferenceStage, EmaBlendsQuietFramesAndIsFrozenWhileAnythingIsDetected) {
  ReferenceOptions o = Options(ReferencePolicy::kEma, 2);
  o.time_constant_s = 2;
  ReferenceStage stage(o, kPixels);
  stage.Collect(Frame(100), AllValid(), 5);
  ASSERT_TRUE(stage.Collect(Frame(100), AllValid(), 5));
  const double alpha = 1 - std::exp(-1.0 / (5 * 2.0));
  EXPECT_DOUBLE_EQ(stage.ema_alpha(), alpha);

  // While an event is open (or a blob is seen) the reference does not follow the occluder.
  for (int t = 0; t < 20; ++t) stage.Update(Frame(0), AllValid(), /*detecting=*/true);
  for (int i = 0; i < kPixels; ++i) EXPECT_FLOAT_EQ(stage.reference()(i, 0), 100 + i) << i;

  // A quiet frame: y_ref <- (1 - alpha) y_ref + alpha y, where y is valid.
  std::vector<std::uint8_t> valid = AllValid();
  valid[2] = 0;
  stage.Update(Frame(200), valid, /*detecting=*/false);
  const float a = static_cast<float>(alpha);
  EXPECT_FLOAT_EQ(stage.reference()(0, 0), (1 - a) * 100 + a * 200);
  EXPECT_FLOAT_EQ(stage.reference()(2, 0), 102);  // invalid in that frame: unchanged
  stage.Update(Frame(200), AllValid(), false);
  EXPECT_GT(stage.reference()(0, 0), (1 - a) * 100 + a * 200);  // keeps drifting towards the scene
  EXPECT_LT(stage.reference()(0, 0), 200);
}

TEST(ReferenceStage, LagComparesWithTheFrameKFramesBack) {
  ReferenceOptions o = Options(ReferencePolicy::kLag, 2);
  o.lag_frames = 3;
  ReferenceStage stage(o, kPixels);
  stage.Collect(Frame(0), AllValid(), 10);
  ASSERT_TRUE(stage.Collect(Frame(2), AllValid(), 10));
  EXPECT_FLOAT_EQ(stage.reference()(0, 0), 1);  // the mean until a frame was seen after it
  // Solved frames t = 0, 1, 2, ... with value 1000 + t; detection does not freeze lag.
  for (int t = 0; t < 8; ++t) {
    if (t >= 3) {
      // Frame t is compared with frame t - 3.
      EXPECT_FLOAT_EQ(stage.reference()(0, 0), 1000 + (t - 3)) << t;
    } else if (t > 0) {
      EXPECT_FLOAT_EQ(stage.reference()(0, 0), 1000) << t;  // the oldest frame while fewer than k are held
    }
    stage.Update(Frame(1000 + t), AllValid(), /*detecting=*/t % 2 == 0);
  }
  // The valid pixels travel with their frame.
  ReferenceStage again(o, kPixels);
  again.Collect(Frame(0), AllValid(), 10);
  again.Collect(Frame(0), AllValid(), 10);
  for (int t = 0; t < 5; ++t) {
    std::vector<std::uint8_t> valid = AllValid();
    valid[5] = t == 4 ? 0 : 1;
    again.Update(Frame(t), valid, false);
  }
  // Holds 2, 3, 4: the reference of the next frame is 2; two frames later it is 4 (invalid at pixel 5).
  EXPECT_EQ(again.reference_valid()[5], 1);
  again.Update(Frame(5), AllValid(), false);
  again.Update(Frame(6), AllValid(), false);
  EXPECT_FLOAT_EQ(again.reference()(0, 0), 4);
  EXPECT_EQ(again.reference_valid()[5], 0);
  // Reset forgets the held frames.
  again.Reset();
  again.Collect(Frame(50), AllValid(), 10);
  ASSERT_TRUE(again.Collect(Frame(50), AllValid(), 10));
  EXPECT_FLOAT_EQ(again.reference()(0, 0), 50);
}

TEST(Gain, MedianRatioAndTheRebaselineThreshold) {
  Eigen::MatrixXf ref(40, 1), y(40, 1);
  for (int i = 0; i < 40; ++i) {
    ref(i, 0) = 1 + i;
    y(i, 0) = 1.1f * ref(i, 0);
  }
  y(3, 0) = 100;  // one outlier does not move a median
  const std::vector<std::uint8_t> valid(40, 1);
  GainOptions options;
  GainResult g = MeasureGain(y, ref, valid, options);
  EXPECT_NEAR(g.gain, 1.1, 1e-6);
  EXPECT_FALSE(g.rebaseline);
  EXPECT_FLOAT_EQ(g.applied, static_cast<float>(g.gain));
  options.compensate = false;
  EXPECT_FLOAT_EQ(MeasureGain(y, ref, valid, options).applied, 1.0f);
  const GainResult jump = MeasureGain(2 * y, ref, valid, options);
  EXPECT_TRUE(jump.rebaseline);
  // Ten usable pixels or fewer: no estimate, g = 1.
  std::vector<std::uint8_t> few(40, 0);
  for (int i = 0; i < 10; ++i) few[i] = 1;
  EXPECT_EQ(MeasureGain(2 * y, ref, few, options).gain, 1);
}

Blob BlobAt(double azimuth_deg) {
  Blob b;
  b.azimuth_deg = azimuth_deg;
  b.elevation_deg = 0;
  b.sign = -1;
  b.score = 10;
  b.texels = 3;
  return b;
}

TEST(TrackStage, NoOccluderEventsWhileTheCameraIsMoved) {
  TrackerOptions options;
  options.min_frames = 1;
  TrackStage gated(options), open(options);
  for (long t = 0; t < 3; ++t) {
    EXPECT_TRUE(gated.Update(t, 0.1 * t, {BlobAt(90)}, /*occluder_events_allowed=*/false).empty());
    EXPECT_FALSE(open.Update(t, 0.1 * t, {BlobAt(90)}, true).empty());
  }
  EXPECT_FALSE(gated.active());
  EXPECT_TRUE(open.active());
  const std::vector<TrackEvent> ended = open.EndAll(3, 0.3);
  ASSERT_EQ(ended.size(), 1u);
  const DaemonEvent line = ToDaemonEvent(ended[0], "front", 1000.5);
  EXPECT_EQ(line.type, "end");
  EXPECT_EQ(line.camera, "front");
  EXPECT_EQ(line.wall_time, 1000.5);
  EXPECT_DOUBLE_EQ(line.azimuth_deg, 90);
}

// A smooth random view (fixed seed), moved by whole pixels: phase
// correlation measures such a view's shift to a fraction of a pixel.
cv::Mat Texture(int shift_x_px) {
  cv::RNG rng(11);
  cv::Mat noise(64, 64, CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0, 1);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 2.5);
  cv::normalize(smooth, smooth, 30, 225, cv::NORM_MINMAX);
  cv::Mat moved;
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, shift_x_px, 0, 1, 0);
  cv::warpAffine(smooth, moved, m, smooth.size(), cv::INTER_NEAREST, cv::BORDER_REFLECT);
  cv::Mat image;
  moved.convertTo(image, CV_8U);
  return image;
}

TEST(CameraMovedCheck, AShiftBeyondTheThresholdIsReportedOnceOnTheCheckCadence) {
  CameraMovedCheck check(CameraMovedOptions{3, 1.0});
  check.Collect(Texture(0));
  check.Collect(Texture(0));
  check.Finish();
  EXPECT_TRUE(check.Check(Texture(0), "cam", 0).checked);  // frames 0, 3, 6, ... after the reference
  EXPECT_FALSE(check.Check(Texture(5), "cam", 1).checked);
  EXPECT_FALSE(check.Check(Texture(5), "cam", 2).checked);
  const ShiftCheck moved = check.Check(Texture(5), "cam", 3);
  ASSERT_TRUE(moved.checked);
  EXPECT_TRUE(moved.moved_now);
  EXPECT_NEAR(std::hypot(moved.shift_x_px, moved.shift_y_px), 5, 0.5);
  EXPECT_TRUE(check.moved());
  check.Check(Texture(5), "cam", 4);
  check.Check(Texture(5), "cam", 5);
  EXPECT_FALSE(check.Check(Texture(5), "cam", 6).moved_now);  // reported once
  check.Reset();
  EXPECT_FALSE(check.moved());
  EXPECT_FALSE(check.Check(Texture(5), "cam", 7).checked);  // no reference: nothing to compare with
}

// A source scripted frame by frame: each entry is a status Next returns.
class ScriptedSource final : public FrameSource {
 public:
  ScriptedSource(std::deque<SourceStatus> script, bool reconnects) : script_(std::move(script)), reconnects_(reconnects) {}
  SourceStatus Next(SourceFrame* frame, const std::atomic<bool>&) override {
    if (script_.empty()) return SourceStatus::kEnd;
    const SourceStatus s = script_.front();
    script_.pop_front();
    if (s == SourceStatus::kFrame) {
      frame->index = next_index_++;
      frame->dropped_before = frame->index == 2 ? 4 : 0;
    }
    return s;
  }
  bool Reconnect(const std::atomic<bool>&) override { return reconnects_; }
  std::string Describe() const override { return "scripted"; }
  bool live() const override { return false; }
  double fps() const override { return 10; }

 private:
  std::deque<SourceStatus> script_;
  bool reconnects_;
  long next_index_ = 0;
};

// The queue's messages as text: F<index>, lost, found, end.
std::vector<std::string> Drain(FrameQueue* queue) {
  std::vector<std::string> out;
  SourceMessage m;
  while (queue->Pop(&m, 10)) {
    if (const auto* f = std::get_if<SourceFrame>(&m)) out.push_back("F" + std::to_string(f->index));
    if (const auto* lost = std::get_if<CameraLost>(&m)) out.push_back(lost->wall_time > 0 ? "lost" : "lost-untimed");
    if (const auto* found = std::get_if<CameraFound>(&m)) out.push_back(found->wall_time > 0 ? "found" : "found-untimed");
    if (std::holds_alternative<SourceEnded>(m)) out.push_back("end");
  }
  return out;
}

TEST(CameraStateMessages, LossAndReturnTravelInOrderWithTheFrames) {
  using S = SourceStatus;
  ScriptedSource source({S::kFrame, S::kRetry, S::kFrame, S::kLost, S::kFrame, S::kFrame, S::kEnd}, true);
  FrameQueue queue(16);
  CaptureCounters counters;
  std::atomic<bool> stop{false};
  RunCapture(&source, &queue, &counters, stop, "cam");
  EXPECT_EQ(Drain(&queue), (std::vector<std::string>{"F0", "F1", "lost", "found", "F2", "F3", "end"}));
  EXPECT_EQ(counters.reconnects.load(), 1);
  EXPECT_EQ(counters.frames_dropped.load(), 4);
  EXPECT_EQ(counters.frames_skipped.load(), 0);
}

TEST(CameraStateMessages, ASourceThatCannotBeReopenedEndsAfterTheLoss) {
  using S = SourceStatus;
  ScriptedSource source({S::kFrame, S::kLost, S::kFrame}, false);
  FrameQueue queue(16);
  CaptureCounters counters;
  std::atomic<bool> stop{false};
  RunCapture(&source, &queue, &counters, stop, "cam");
  EXPECT_EQ(Drain(&queue), (std::vector<std::string>{"F0", "lost", "end"}));
  EXPECT_EQ(counters.reconnects.load(), 0);
}

TEST(CameraStateMessages, AFullQueueSkipsLiveFramesButNeverStateMessages) {
  FrameQueue queue(2);
  std::atomic<bool> stop{false};
  SourceFrame a, b, c;
  a.index = 0;
  b.index = 1;
  c.index = 2;
  EXPECT_TRUE(queue.PushFrame(std::move(a), true, stop));
  EXPECT_TRUE(queue.PushFrame(std::move(b), true, stop));
  EXPECT_FALSE(queue.PushFrame(std::move(c), true, stop));  // live and full: skipped
  queue.PushState(CameraLost{1.0});
  queue.PushState(SourceEnded{});
  EXPECT_EQ(Drain(&queue), (std::vector<std::string>{"F0", "F1", "lost", "end"}));
}

}  // namespace
}  // namespace umbra
