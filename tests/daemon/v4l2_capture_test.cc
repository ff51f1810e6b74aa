// V4l2Capture against the emulated device (tests/daemon/emulated_v4l2.h):
// negotiation, decoding of every supported pixel format, per-frame events,
// controls and their order, unplug/reconnect, stop and timeout.
#include "daemon/v4l2_capture.h"

#include <gtest/gtest.h>
#include <linux/videodev2.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "tests/daemon/emulated_v4l2.h"

namespace umbra {
namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

std::size_t CountContaining(const std::vector<std::string>& lines, const std::string& needle) {
  return static_cast<std::size_t>(std::count_if(
      lines.begin(), lines.end(), [&](const std::string& l) { return l.find(needle) != std::string::npos; }));
}

// Index of the first line containing needle, or -1.
int IndexOf(const std::vector<std::string>& lines, const std::string& needle, int from = 0) {
  for (int i = from; i < static_cast<int>(lines.size()); ++i)
    if (lines[static_cast<size_t>(i)].find(needle) != std::string::npos) return i;
  return -1;
}

EmulatedV4l2Config Config(std::uint32_t fourcc, int width, int height) {
  EmulatedV4l2Config config;
  config.formats = {{fourcc, {{width, height}}, ""}};
  return config;
}

V4l2Options Options() {
  V4l2Options options;
  options.device = "/dev/video0";
  options.timeout_ms = 2000;
  options.reconnect_initial_s = 0.001;
  options.reconnect_max_s = 0.004;
  return options;
}

// The "v4l2" logger with a ring buffer in place of stderr, so tests can check
// what was logged (and print it when a test fails).
class V4l2CaptureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    spdlog::drop("v4l2");
    ring_ = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(1000);
    auto logger = std::make_shared<spdlog::logger>("v4l2", ring_);
    logger->set_level(spdlog::level::info);
    spdlog::register_logger(logger);
  }
  void TearDown() override {
    if (HasFailure() || std::getenv("V4L2_TEST_LOG"))
      for (const std::string& line : ring_->last_formatted()) std::fprintf(stderr, "log: %s", line.c_str());
    spdlog::drop("v4l2");
  }
  std::vector<std::string> Logged() const { return ring_->last_formatted(); }

  // Builds the emulated device and a capture on it; emu_ stays valid while capture_ lives.
  void Make(EmulatedV4l2Config config, V4l2Options options) {
    auto device = std::make_unique<EmulatedV4l2Device>(std::move(config));
    emu_ = device.get();
    capture_ = std::make_unique<V4l2Capture>(std::move(options), std::move(device));
  }
  CaptureResult Read(CapturedFrame* frame) { return capture_->Read(frame, no_stop_); }

  std::shared_ptr<spdlog::sinks::ringbuffer_sink_mt> ring_;
  EmulatedV4l2Device* emu_ = nullptr;
  std::unique_ptr<V4l2Capture> capture_;
  std::atomic<bool> no_stop_{false};
};

// --- negotiation ---

TEST_F(V4l2CaptureTest, UsesTheSizeTheDriverSnapsTo) {
  EmulatedV4l2Config config;
  config.formats = {{V4L2_PIX_FMT_GREY, {{320, 240}, {1280, 720}}, ""}};
  V4l2Options options = Options();
  options.width = 640;
  options.height = 480;
  Make(config, options);
  capture_->Open();
  // Nearest by |dw| + |dh|: 320x240 (560) beats 1280x720 (880).
  EXPECT_EQ(capture_->width(), 320);
  EXPECT_EQ(capture_->height(), 240);
  EXPECT_EQ(capture_->fourcc(), "GREY");
  EXPECT_NE(capture_->Describe().find("/dev/video0: GREY 320x240"), std::string::npos) << capture_->Describe();
  EXPECT_EQ(CountContaining(emu_->ioctl_log(), "S_FMT GREY 640x480 -> GREY 320x240"), 1u);
  EXPECT_EQ(CountContaining(Logged(), "asked for 640x480, the driver set 320x240"), 1u);

  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  ASSERT_EQ(frame.image.type(), CV_8UC1);
  EXPECT_EQ(frame.image.cols, 320);
  EXPECT_EQ(frame.image.rows, 240);
  // Default content of frame 0: (x + 2y) mod 256.
  EXPECT_EQ(frame.image.at<std::uint8_t>(0, 0), 0);
  EXPECT_EQ(frame.image.at<std::uint8_t>(10, 7), 27);
  EXPECT_EQ(frame.image.at<std::uint8_t>(239, 319), (319 + 2 * 239) % 256);
}

TEST_F(V4l2CaptureTest, AutoPrefersGreyThenY16ThenYuyvThenMjpg) {
  EmulatedV4l2Config config;
  config.formats = {
      {V4L2_PIX_FMT_MJPEG, {{64, 48}}, ""}, {V4L2_PIX_FMT_YUYV, {{64, 48}}, ""}, {V4L2_PIX_FMT_GREY, {{64, 48}}, ""}};
  Make(config, Options());
  capture_->Open();
  EXPECT_EQ(capture_->fourcc(), "GREY");

  config.formats = {{V4L2_PIX_FMT_MJPEG, {{64, 48}}, ""}, {V4L2_PIX_FMT_YUYV, {{64, 48}}, ""}};
  Make(config, Options());
  capture_->Open();
  EXPECT_EQ(capture_->fourcc(), "YUYV");
}

TEST_F(V4l2CaptureTest, FormatTheDeviceLacksIsAnErrorNamingTheDevice) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_YUYV, 64, 48);
  V4l2Options options = Options();
  options.format = "Y16";
  Make(config, options);
  try {
    capture_->Open();
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/video0: does not offer format Y16; it offers YUYV"), std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(capture_->is_open());
  EXPECT_EQ(emu_->open_fds(), 0);
}

TEST_F(V4l2CaptureTest, NoDecodableFormatIsAnError) {
  Make(Config(V4L2_PIX_FMT_RGB24, 64, 48), Options());
  try {
    capture_->Open();
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/video0: offers none of the formats we decode"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("RGB3"), std::string::npos) << e.what();
  }
  EXPECT_EQ(emu_->open_fds(), 0);
}

TEST_F(V4l2CaptureTest, RequestedBufferCountIsWhatTheDriverGrants) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.min_buffers = 2;
  config.max_buffers = 3;
  V4l2Options options = Options();
  options.buffers = 8;
  Make(config, options);
  capture_->Open();
  EXPECT_EQ(capture_->buffer_count(), 3);
  EXPECT_EQ(emu_->live_mappings(), 3);
  options.buffers = 1;
  Make(config, options);
  capture_->Open();
  EXPECT_EQ(capture_->buffer_count(), 2);
}

TEST_F(V4l2CaptureTest, FrameRateIsSetAndReadBack) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.frame_rates = {30, 15};
  V4l2Options options = Options();
  options.fps = 14;  // snaps to 15
  Make(config, options);
  capture_->Open();
  EXPECT_DOUBLE_EQ(capture_->fps(), 15.0);
  CapturedFrame a, b;
  ASSERT_EQ(Read(&a), CaptureResult::kFrame);
  ASSERT_EQ(Read(&b), CaptureResult::kFrame);
  EXPECT_NEAR(a.timestamp_s, 1000.0, 1e-6);
  EXPECT_NEAR(b.timestamp_s - a.timestamp_s, 1.0 / 15, 2e-6);

  // fps = 0: the driver's default, no S_PARM.
  Make(config, Options());
  capture_->Open();
  EXPECT_DOUBLE_EQ(capture_->fps(), 30.0);
  EXPECT_EQ(CountContaining(emu_->ioctl_log(), "S_PARM"), 0u);
}

TEST_F(V4l2CaptureTest, QuerycapWithoutStreamingNamesTheDevice) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_READWRITE;
  Make(config, Options());
  try {
    capture_->Open();
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind("/dev/video0: ", 0), 0u) << what;
    EXPECT_NE(what.find("V4L2_CAP_STREAMING"), std::string::npos) << what;
  }
  EXPECT_EQ(emu_->open_fds(), 0);
}

TEST_F(V4l2CaptureTest, MetadataNodeIsNotACaptureDevice) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.device_caps = V4L2_CAP_META_CAPTURE | V4L2_CAP_STREAMING;
  Make(config, Options());
  EXPECT_THROW(
      {
        try {
          capture_->Open();
        } catch (const std::runtime_error& e) {
          EXPECT_NE(std::string(e.what()).find("/dev/video0: 'Emulated camera' is not a video capture device"),
                    std::string::npos)
              << e.what();
          throw;
        }
      },
      std::runtime_error);
}

TEST_F(V4l2CaptureTest, MissingDeviceIsAnErrorNamingIt) {
  V4l2Options options = Options();
  options.device = "/dev/video7";
  Make(Config(V4L2_PIX_FMT_GREY, 32, 16), options);
  try {
    capture_->Open();
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "/dev/video7: cannot open: No such file or directory");
  }
}

TEST_F(V4l2CaptureTest, OptionsAreChecked) {
  V4l2Options options;
  options.width = 0;
  options.format = "RGB";
  options.buffers = 0;
  options.timeout_ms = 0;
  options.reconnect_initial_s = 2;
  options.reconnect_max_s = 1;
  EXPECT_EQ(options.Check().size(), 6u);  // device, size, format, buffers, timeout, back-off
  EXPECT_TRUE(Options().Check().empty());
  EXPECT_THROW(V4l2Capture(options, std::make_unique<EmulatedV4l2Device>(EmulatedV4l2Config{})), std::invalid_argument);
}

// --- decoding ---

TEST_F(V4l2CaptureTest, GreyHonoursBytesPerLine) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 40, 20);
  config.row_padding = 24;  // bytesperline 64
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  ASSERT_EQ(frame.image.type(), CV_8UC1);
  ASSERT_EQ(frame.image.size(), cv::Size(40, 20));
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 40; ++x) ASSERT_EQ(frame.image.at<std::uint8_t>(y, x), (x + 2 * y) % 256) << x << "," << y;
}

TEST_F(V4l2CaptureTest, Y16DecodesToSixteenBitLittleEndian) {
  Make(Config(V4L2_PIX_FMT_Y16, 64, 48), Options());
  capture_->Open();
  EXPECT_EQ(capture_->fourcc(), "Y16");
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  ASSERT_EQ(frame.image.type(), CV_16UC1);
  ASSERT_EQ(frame.image.size(), cv::Size(64, 48));
  EXPECT_EQ(frame.image.at<std::uint16_t>(3, 5), 5 + 256 * 3);
  EXPECT_EQ(frame.image.at<std::uint16_t>(47, 63), 63 + 256 * 47);
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);  // frame 1: + 1
  EXPECT_EQ(frame.image.at<std::uint16_t>(47, 63), 63 + 256 * 47 + 1);
}

TEST_F(V4l2CaptureTest, YuyvConvertsToBgr) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_YUYV, 32, 8);
  // Left half white (Y 235), right half pure red in BT.601 limited range (Y 81, U 90, V 240).
  config.generator = [](const EmulatedFrameInfo& info) {
    std::vector<std::uint8_t> out(size_t(info.bytesperline) * info.height);
    for (int y = 0; y < info.height; ++y)
      for (int x = 0; x < info.width; x += 2) {
        const bool left = x < info.width / 2;
        std::uint8_t* p = &out[size_t(y) * info.bytesperline + 2 * size_t(x)];
        p[0] = p[2] = left ? 235 : 81;
        p[1] = left ? 128 : 90;   // U
        p[3] = left ? 128 : 240;  // V
      }
    return out;
  };
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  ASSERT_EQ(frame.image.type(), CV_8UC3);
  ASSERT_EQ(frame.image.size(), cv::Size(32, 8));
  const cv::Vec3b white = frame.image.at<cv::Vec3b>(4, 3), red = frame.image.at<cv::Vec3b>(4, 28);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(white[c], 255, 2) << c;
  EXPECT_NEAR(red[0], 0, 3);    // B
  EXPECT_NEAR(red[1], 0, 3);    // G
  EXPECT_NEAR(red[2], 255, 3);  // R
}

TEST_F(V4l2CaptureTest, MjpgDecodesToBgr) {
  // Four flat quadrants: blue, green / red, grey.
  cv::Mat source(48, 64, CV_8UC3);
  source(cv::Rect(0, 0, 32, 24)).setTo(cv::Scalar(255, 0, 0));
  source(cv::Rect(32, 0, 32, 24)).setTo(cv::Scalar(0, 255, 0));
  source(cv::Rect(0, 24, 32, 24)).setTo(cv::Scalar(0, 0, 255));
  source(cv::Rect(32, 24, 32, 24)).setTo(cv::Scalar(128, 128, 128));
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_MJPEG, 64, 48);
  config.generator = [source](const EmulatedFrameInfo& info) {
    EXPECT_EQ(info.fourcc, V4L2_PIX_FMT_MJPEG);
    std::vector<std::uint8_t> jpeg;
    cv::imencode(".jpg", source, jpeg, {cv::IMWRITE_JPEG_QUALITY, 95});
    return jpeg;
  };
  Make(config, Options());
  capture_->Open();
  EXPECT_EQ(capture_->fourcc(), "MJPG");
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  ASSERT_EQ(frame.image.type(), CV_8UC3);
  ASSERT_EQ(frame.image.size(), cv::Size(64, 48));
  const cv::Point centres[] = {{16, 12}, {48, 12}, {16, 36}, {48, 36}};
  for (const cv::Point& p : centres) {
    const cv::Vec3b got = frame.image.at<cv::Vec3b>(p), want = source.at<cv::Vec3b>(p);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(got[c], want[c], 10) << p << " channel " << c;
  }
}

TEST_F(V4l2CaptureTest, MjpgThatDoesNotDecodeIsCountedAndSkipped) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_MJPEG, 64, 48);
  config.script[1].corrupt = true;
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(Read(&frame), CaptureResult::kRetry);
  EXPECT_EQ(capture_->stats().decode_failures, 1u);
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.sequence, 2u);
  EXPECT_EQ(frame.dropped_before, 1u);
  EXPECT_EQ(capture_->stats().frames, 2u);
  // The grey pattern of frame 2 survives JPEG to within a few levels.
  EXPECT_NEAR(frame.image.at<cv::Vec3b>(10, 20)[1], 20 + 20 + 2, 6);
}

// --- per-frame events ---

TEST_F(V4l2CaptureTest, KeepsWaitingThroughEagain) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[0].eagain_before = 3;
  config.script[1].ready_after_ms = 60;
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.sequence, 0u);
  EXPECT_EQ(CountContaining(emu_->ioctl_log(), "DQBUF -> EAGAIN"), 3u);
  const auto start = Clock::now();
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);  // poll blocks until the frame is ready
  EXPECT_GE(MsSince(start), 50.0);
  EXPECT_EQ(frame.sequence, 1u);
  EXPECT_EQ(frame.image.at<std::uint8_t>(0, 0), 1);
  EXPECT_EQ(capture_->stats().frames, 2u);
  EXPECT_EQ(capture_->stats().timeouts, 0u);
}

TEST_F(V4l2CaptureTest, ErrorFlaggedBufferIsDroppedCountedAndRequeued) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[1].error_flag = true;
  config.max_buffers = 2;
  V4l2Options options = Options();
  options.buffers = 2;
  Make(config, options);
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(Read(&frame), CaptureResult::kRetry);
  EXPECT_EQ(capture_->stats().error_buffers, 1u);
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.sequence, 2u);
  EXPECT_EQ(frame.dropped_before, 1u);       // the consumer sees the hole
  EXPECT_EQ(capture_->stats().dropped, 0u);  // but the driver dropped nothing
  EXPECT_EQ(frame.image.at<std::uint8_t>(1, 1), 2 + 1 + 2);
  // Both buffers keep circulating (the error buffer went back to the driver).
  for (std::uint32_t i = 3; i < 12; ++i) {
    ASSERT_EQ(Read(&frame), CaptureResult::kFrame) << i;
    EXPECT_EQ(frame.sequence, i);
    EXPECT_EQ(frame.dropped_before, 0u);
  }
  EXPECT_EQ(capture_->stats().frames, 11u);
  EXPECT_EQ(CountContaining(Logged(), "V4L2_BUF_FLAG_ERROR"), 1u);
}

TEST_F(V4l2CaptureTest, ShortPayloadIsABadBuffer) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_YUYV, 32, 16);
  config.script[0].short_payload = true;
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  EXPECT_EQ(Read(&frame), CaptureResult::kRetry);
  EXPECT_EQ(capture_->stats().error_buffers, 1u);
  EXPECT_TRUE(frame.image.empty());
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.sequence, 1u);
  EXPECT_EQ(CountContaining(Logged(), "short frame: 512 bytes, 1024 expected"), 1u);
}

TEST_F(V4l2CaptureTest, SequenceGapIsCountedAsDropped) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[2].sequence_jump = 3;
  Make(config, Options());
  capture_->Open();
  CapturedFrame f0, f1, f2, f3;
  ASSERT_EQ(Read(&f0), CaptureResult::kFrame);
  ASSERT_EQ(Read(&f1), CaptureResult::kFrame);
  ASSERT_EQ(Read(&f2), CaptureResult::kFrame);
  ASSERT_EQ(Read(&f3), CaptureResult::kFrame);
  EXPECT_EQ(f1.sequence, 1u);
  EXPECT_EQ(f1.dropped_before, 0u);
  EXPECT_EQ(f2.sequence, 5u);
  EXPECT_EQ(f2.dropped_before, 3u);
  EXPECT_EQ(f3.sequence, 6u);
  EXPECT_EQ(f3.dropped_before, 0u);
  EXPECT_EQ(capture_->stats().dropped, 3u);
  EXPECT_EQ(capture_->stats().frames, 4u);
  // Timestamps: one frame period per sequence step at the default 30 fps.
  EXPECT_NEAR(f2.timestamp_s - f1.timestamp_s, 4.0 / 30, 2e-6);
  // Frames are independent copies: the first is untouched by later reads.
  EXPECT_EQ(f0.image.at<std::uint8_t>(0, 0), 0);
  EXPECT_EQ(f3.image.at<std::uint8_t>(0, 0), 3);
}

TEST_F(V4l2CaptureTest, DqbufEioIsLost) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[1].dqbuf_errno = EIO;
  Make(config, Options());
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);
  EXPECT_FALSE(capture_->is_open());
  EXPECT_EQ(emu_->open_fds(), 0);
  EXPECT_EQ(CountContaining(Logged(), "/dev/video0: camera lost: VIDIOC_DQBUF failed: Input/output error"), 1u);
  std::atomic<bool> stop{false};
  ASSERT_TRUE(capture_->Reconnect(stop));  // the device itself is still there
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.image.at<std::uint8_t>(0, 0), 1);  // frame 1 comes after all
}

TEST_F(V4l2CaptureTest, TimeoutIsLost) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[1].stall = true;
  V4l2Options options = Options();
  options.timeout_ms = 250;
  Make(config, options);
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  const auto start = Clock::now();
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);
  const double ms = MsSince(start);
  EXPECT_GE(ms, 240.0);
  EXPECT_LT(ms, 1500.0);
  EXPECT_EQ(capture_->stats().timeouts, 1u);
  EXPECT_FALSE(capture_->is_open());
  EXPECT_EQ(emu_->open_fds(), 0);
  EXPECT_EQ(emu_->live_mappings(), 0);
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);  // stays lost until Reconnect
  EXPECT_EQ(CountContaining(Logged(), "/dev/video0: camera lost: no frame for 250 ms"), 1u);
}

TEST_F(V4l2CaptureTest, StopEndsABlockedReadPromptly) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[0].stall = true;
  V4l2Options options = Options();
  options.timeout_ms = 20000;
  Make(config, options);
  capture_->Open();
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
    stop = true;
  });
  const auto start = Clock::now();
  CapturedFrame frame;
  const CaptureResult result = capture_->Read(&frame, stop);
  const double ms = MsSince(start);
  stopper.join();
  EXPECT_EQ(result, CaptureResult::kStopped);
  EXPECT_GE(ms, 140.0);
  EXPECT_LT(ms, 150.0 + 250.0);      // one poll slice (100 ms) plus scheduling slack
  EXPECT_TRUE(capture_->is_open());  // a stop is not a loss
  EXPECT_EQ(capture_->stats().timeouts, 0u);
}

// --- unplug and reconnect ---

TEST_F(V4l2CaptureTest, UnplugIsLostAndReconnectRenegotiatesAndReappliesControls) {
  EmulatedV4l2Config config;
  config.formats = {{V4L2_PIX_FMT_GREY, {{320, 240}}, ""}};
  config.controls = TypicalUvcControls();
  config.script[3].unplug = true;
  config.script[3].replug_after_opens = 2;
  V4l2Options options = Options();
  options.controls = {{"exposure_absolute", 0, 300}, {"gain", 0, 10}};
  Make(config, options);
  capture_->Open();
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 300);
  const std::size_t writes_per_open = emu_->control_writes().size();
  EXPECT_EQ(writes_per_open, 4u);  // auto exposure, auto white balance, exposure, gain

  CapturedFrame frame;
  for (std::uint32_t i = 0; i < 3; ++i) ASSERT_EQ(Read(&frame), CaptureResult::kFrame) << i;
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);
  EXPECT_FALSE(capture_->is_open());
  EXPECT_EQ(emu_->open_fds(), 0);
  EXPECT_EQ(emu_->live_mappings(), 0);
  EXPECT_EQ(emu_->bad_munmaps(), 0);
  EXPECT_NE(IndexOf(Logged(), "/dev/video0: camera lost: poll reported POLLERR"), -1);

  const int attempts_before = emu_->open_attempts();
  std::atomic<bool> stop{false};
  ASSERT_TRUE(capture_->Reconnect(stop));
  EXPECT_EQ(emu_->open_attempts() - attempts_before, 3);  // two ENOENT, then back
  EXPECT_EQ(capture_->stats().reconnects, 1u);
  EXPECT_TRUE(capture_->is_open());

  // The replugged camera came back with its defaults; the format was negotiated
  // again and every control set again, in the same order.
  const std::vector<std::string> log = emu_->ioctl_log();
  const int replug = IndexOf(log, "REPLUG");
  ASSERT_GE(replug, 0);
  EXPECT_GT(IndexOf(log, "S_FMT GREY 640x480 -> GREY 320x240", replug), replug);
  EXPECT_GT(IndexOf(log, "STREAMON", replug), replug);
  const auto writes = emu_->control_writes();
  ASSERT_EQ(writes.size(), 2 * writes_per_open);
  for (std::size_t i = 0; i < writes_per_open; ++i) {
    EXPECT_EQ(writes[i].id, writes[i + writes_per_open].id) << i;
    EXPECT_EQ(writes[i].value, writes[i + writes_per_open].value) << i;
  }
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 300);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(emu_->control_value(V4L2_CID_GAIN), 10);
  EXPECT_EQ(capture_->width(), 320);
  EXPECT_EQ(capture_->height(), 240);

  // Frames flow again; the sequence restarted with the new stream.
  ASSERT_EQ(Read(&frame), CaptureResult::kFrame);
  EXPECT_EQ(frame.sequence, 0u);
  EXPECT_EQ(frame.dropped_before, 0u);
  EXPECT_EQ(frame.image.size(), cv::Size(320, 240));
  EXPECT_EQ(frame.image.at<std::uint8_t>(0, 0), 4);  // device frame 4 (3 was the unplug)
}

TEST_F(V4l2CaptureTest, UnplugWhileWaitingAndReplugLater) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[0].stall = true;
  V4l2Options options = Options();
  options.timeout_ms = 20000;
  Make(config, options);
  capture_->Open();
  std::thread unplugger([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    emu_->Unplug();  // stays away until Replug()
  });
  CapturedFrame frame;
  const auto start = Clock::now();
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);
  EXPECT_LT(MsSince(start), 1000.0);
  unplugger.join();

  std::atomic<bool> stop{false};
  auto reconnected = std::async(std::launch::async, [&] { return capture_->Reconnect(stop); });
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const int attempts = emu_->open_attempts();
  EXPECT_GE(attempts, 3);  // back-off 1, 2, 4, 4, ... ms: several attempts by now
  emu_->Replug();
  ASSERT_EQ(reconnected.wait_for(std::chrono::seconds(5)), std::future_status::ready);
  EXPECT_TRUE(reconnected.get());
  EXPECT_TRUE(capture_->is_open());
  // Many failed attempts, one warning (the rest are rate-limited to debug).
  EXPECT_EQ(
      CountContaining(Logged(), "/dev/video0: reconnect attempt 1 failed: cannot open: No such file or directory"), 1u);
  EXPECT_EQ(CountContaining(Logged(), "reconnect attempt"), 1u);
}

TEST_F(V4l2CaptureTest, StopEndsReconnectPromptly) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.script[0].unplug = true;
  config.script[0].replug_after_opens = -1;  // never comes back
  V4l2Options options = Options();
  options.reconnect_initial_s = 0.3;
  options.reconnect_max_s = 10;  // attempts at 0.3 s, then 0.9 s: the stop comes mid-sleep
  Make(config, options);
  capture_->Open();
  CapturedFrame frame;
  ASSERT_EQ(Read(&frame), CaptureResult::kLost);
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    stop = true;
  });
  const auto start = Clock::now();
  EXPECT_FALSE(capture_->Reconnect(stop));
  const double ms = MsSince(start);
  stopper.join();
  EXPECT_GE(ms, 390.0);
  EXPECT_LT(ms, 400.0 + 250.0);
  EXPECT_EQ(capture_->stats().reconnects, 0u);
  EXPECT_EQ(emu_->open_attempts(), 1 + 1);  // the open before the unplug, the attempt at 0.3 s
}

// --- controls ---

TEST_F(V4l2CaptureTest, AutoControlsGoOffBeforeManualValues) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.controls = TypicalUvcControls();
  config.controls.push_back({V4L2_CID_AUTOGAIN, "Gain, Automatic", V4L2_CTRL_TYPE_BOOLEAN, 0, 1, 1, 1, 0, 0});
  V4l2Options options = Options();
  options.controls = {{"exposure_absolute", 0, 250}, {"gain", 0, 7}, {"white_balance_temperature", 0, 5000}};
  Make(config, options);
  capture_->Open();
  const auto writes = emu_->control_writes();
  std::vector<std::uint32_t> ids;
  for (const auto& w : writes) ids.push_back(w.id);
  // The emulator refuses manual exposure, gain and white balance while the automatic
  // control is on (as uvcvideo does), so this order is what makes them stick.
  const std::vector<std::uint32_t> expected = {
      V4L2_CID_EXPOSURE_AUTO,     V4L2_CID_AUTOGAIN, V4L2_CID_AUTO_WHITE_BALANCE,
      V4L2_CID_EXPOSURE_ABSOLUTE, V4L2_CID_GAIN,     V4L2_CID_WHITE_BALANCE_TEMPERATURE};
  EXPECT_EQ(ids, expected);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(emu_->control_value(V4L2_CID_AUTOGAIN), 0);
  EXPECT_EQ(emu_->control_value(V4L2_CID_AUTO_WHITE_BALANCE), 0);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 250);
  EXPECT_EQ(emu_->control_value(V4L2_CID_GAIN), 7);
  EXPECT_EQ(emu_->control_value(V4L2_CID_WHITE_BALANCE_TEMPERATURE), 5000);
  // applied_controls mirrors that, with the values read back.
  const auto applied = capture_->applied_controls();
  ASSERT_EQ(applied.size(), 6u);
  EXPECT_EQ(applied[0].name, "exposure_auto");
  EXPECT_EQ(applied[0].value, V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(applied[3].name, "exposure_absolute");
  EXPECT_EQ(applied[3].id, static_cast<std::uint32_t>(V4L2_CID_EXPOSURE_ABSOLUTE));
  EXPECT_EQ(applied[3].value, 250);
  EXPECT_NE(capture_->Describe().find("exposure_absolute (0x009a0902) = 250"), std::string::npos)
      << capture_->Describe();
}

TEST_F(V4l2CaptureTest, WithoutManualExposureTheLockedControlIsRefusedNotFatal) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.controls = TypicalUvcControls();
  V4l2Options options = Options();
  options.manual_exposure = false;
  options.controls = {{"exposure_absolute", 0, 250}, {"brightness", 0, 5}};
  Make(config, options);
  capture_->Open();
  const auto writes = emu_->control_writes();
  ASSERT_EQ(writes.size(), 1u);
  EXPECT_EQ(writes[0].id, static_cast<std::uint32_t>(V4L2_CID_BRIGHTNESS));
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_APERTURE_PRIORITY);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 157);  // default
  EXPECT_EQ(CountContaining(emu_->ioctl_log(), "S_CTRL Exposure Time, Absolute 250 -> EACCES"), 1u);
  EXPECT_EQ(CountContaining(Logged(), "/dev/video0: setting exposure_absolute (0x009a0902) to 250 failed"), 1u);
  ASSERT_EQ(capture_->applied_controls().size(), 1u);
}

TEST_F(V4l2CaptureTest, ControlTheDeviceLacksIsLoggedAndTheRestApplied) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.controls = TypicalUvcControls();  // no autogain, no focus
  V4l2Options options = Options();
  options.controls = {
      {"focus_absolute", 0, 50}, {"no_such_control", 0, 1}, {"brightness", 0, 10}, {"", V4L2_CID_CONTRAST, 40}};
  Make(config, options);
  ASSERT_NO_THROW(capture_->Open());
  const std::vector<std::string> log = emu_->ioctl_log();
  EXPECT_EQ(CountContaining(log, "S_CTRL 0x009a090a -> EINVAL"), 1u);  // focus_absolute tried, refused
  EXPECT_EQ(CountContaining(log, "S_CTRL 0x00980912"), 0u);            // autogain absent: not even tried
  const std::vector<std::string> logged = Logged();
  EXPECT_EQ(CountContaining(logged, "/dev/video0: has no control focus_absolute (0x009a090a)"), 1u);
  EXPECT_EQ(CountContaining(logged, "/dev/video0: unknown control 'no_such_control'"), 1u);
  EXPECT_EQ(CountContaining(logged, "/dev/video0: has no autogain control"), 1u);
  EXPECT_EQ(emu_->control_value(V4L2_CID_BRIGHTNESS), 10);
  EXPECT_EQ(emu_->control_value(V4L2_CID_CONTRAST), 40);
  std::vector<std::string> names;
  for (const V4l2Control& c : capture_->applied_controls()) names.push_back(c.name);
  EXPECT_EQ(names, (std::vector<std::string>{"exposure_auto", "auto_white_balance", "brightness", "contrast"}));
  CapturedFrame frame;
  EXPECT_EQ(Read(&frame), CaptureResult::kFrame);
}

TEST_F(V4l2CaptureTest, ControlsByKernelNameDeviceNameAndReadBackValue) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.controls = TypicalUvcControls();
  const std::uint32_t kLed = V4L2_CID_USER_BASE + 0x1000;  // a driver-private control
  config.controls.push_back({kLed, "LED1 Mode", V4L2_CTRL_TYPE_MENU, 0, 3, 1, 0, 0, 0});
  V4l2Options options = Options();
  options.controls = {{"exposure_time_absolute", 0, 99999},  // newer kernel spelling; clamped by the driver
                      {"led1_mode", 0, 2},
                      {"power_line_frequency", 0, 2}};
  Make(config, options);
  capture_->Open();
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 5000);
  EXPECT_EQ(emu_->control_value(kLed), 2);
  EXPECT_EQ(emu_->control_value(V4L2_CID_POWER_LINE_FREQUENCY), 2);
  const auto applied = capture_->applied_controls();
  ASSERT_EQ(applied.size(), 5u);
  EXPECT_EQ(applied[2].name, "exposure_time_absolute");
  EXPECT_EQ(applied[2].value, 5000);  // what G_CTRL read back, not what we asked
  EXPECT_EQ(applied[3].id, kLed);
  EXPECT_EQ(CountContaining(Logged(), "exposure_time_absolute set to 99999, the driver reports 5000"), 1u);
}

TEST_F(V4l2CaptureTest, QueryctrlFallbackWhenExtendedQueryIsMissing) {
  EmulatedV4l2Config config = Config(V4L2_PIX_FMT_GREY, 32, 16);
  config.controls = TypicalUvcControls();
  config.supports_ext_ctrl = false;
  V4l2Options options = Options();
  options.controls = {{"exposure_absolute", 0, 400}};
  Make(config, options);
  capture_->Open();
  const std::vector<std::string> log = emu_->ioctl_log();
  EXPECT_EQ(CountContaining(log, "QUERY_EXT_CTRL -> ENOTTY"), 1u);
  // 8 controls and 2 class entries enumerated, then EINVAL ends the list.
  EXPECT_EQ(CountContaining(log, "QUERYCTRL 0x8"), 11u);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_AUTO), V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(emu_->control_value(V4L2_CID_EXPOSURE_ABSOLUTE), 400);
  EXPECT_EQ(CountContaining(Logged(), "/dev/video0: 8 controls:"), 1u);
}

// --- lifetime ---

TEST_F(V4l2CaptureTest, CloseReleasesEverythingInOrder) {
  Make(Config(V4L2_PIX_FMT_GREY, 32, 16), Options());
  capture_->Open();
  EXPECT_TRUE(emu_->streaming());
  EXPECT_EQ(emu_->live_mappings(), 4);
  capture_->Close();
  EXPECT_FALSE(emu_->streaming());
  EXPECT_EQ(emu_->live_mappings(), 0);
  EXPECT_EQ(emu_->bad_munmaps(), 0);
  EXPECT_EQ(emu_->open_fds(), 0);
  const std::vector<std::string> log = emu_->ioctl_log();
  const int off = IndexOf(log, "STREAMOFF"), unmap = IndexOf(log, "munmap"), free = IndexOf(log, "REQBUFS 0 -> 0"),
            close = IndexOf(log, "close");
  EXPECT_GE(off, 0);
  EXPECT_LT(off, unmap);
  EXPECT_LT(unmap, free);  // buffers unmapped before they are freed
  EXPECT_LT(free, close);
  capture_->Close();  // harmless twice
  CapturedFrame frame;
  EXPECT_EQ(Read(&frame), CaptureResult::kLost);
  std::atomic<bool> stop{true};
  EXPECT_EQ(capture_->Read(&frame, stop), CaptureResult::kStopped);
  // Reopening on the same capture works.
  capture_->Open();
  EXPECT_EQ(Read(&frame), CaptureResult::kFrame);
}

}  // namespace
}  // namespace umbra
