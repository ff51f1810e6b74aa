// V4l2Capture on a real camera, when the machine has one: the first /dev/video*
// node that is a streaming capture device is opened with the system device,
// a few frames are grabbed and their sizes checked against what was negotiated.
// Without such a node the test is skipped (the same code is covered by
// v4l2_capture_test against the emulated device).
//
// The camera's automatic exposure is left alone (manual_exposure = false):
// UVC cameras keep control values after close, and a test must not leave the
// user's camera in manual exposure.
#include <gtest/gtest.h>
#include <linux/videodev2.h>

#include <fcntl.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <filesystem>
#include <string>
#include <vector>

#include "daemon/v4l2_capture.h"
#include "daemon/v4l2_device.h"

namespace umbra {
namespace {

// /dev/video* nodes whose device caps include streaming video capture, in name order.
std::vector<std::string> CaptureNodes() {
  std::vector<std::string> nodes;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/dev", ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("video", 0) == 0) nodes.push_back(entry.path().string());
  }
  std::sort(nodes.begin(), nodes.end());
  std::vector<std::string> capture;
  const auto device = MakeSystemV4l2Device();
  for (const std::string& node : nodes) {
    const int fd = device->Open(node, O_RDWR | O_NONBLOCK);
    if (fd < 0) continue;
    v4l2_capability cap{};
    int r;
    do {
      r = device->Ioctl(fd, VIDIOC_QUERYCAP, &cap);
    } while (r < 0 && errno == EINTR);
    device->Close(fd);
    if (r < 0) continue;
    const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if ((caps & V4L2_CAP_VIDEO_CAPTURE) && (caps & V4L2_CAP_STREAMING)) capture.push_back(node);
  }
  return capture;
}

TEST(V4l2HardwareTest, GrabsFramesOfTheNegotiatedSize) {
  const std::vector<std::string> nodes = CaptureNodes();
  if (nodes.empty()) GTEST_SKIP() << "no /dev/video* capture device on this machine";

  V4l2Options options;
  options.device = nodes.front();
  options.width = 640;
  options.height = 480;
  options.timeout_ms = 5000;
  options.manual_exposure = false;
  V4l2Capture capture(options, MakeSystemV4l2Device());
  try {
    capture.Open();
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).find("Device or resource busy") != std::string::npos)
      GTEST_SKIP() << options.device << " is in use by another process: " << e.what();
    FAIL() << e.what();
  }
  ASSERT_GT(capture.width(), 0);
  ASSERT_GT(capture.height(), 0);
  int expected_type = CV_8UC3;
  if (capture.fourcc() == "GREY") expected_type = CV_8UC1;
  if (capture.fourcc() == "Y16") expected_type = CV_16UC1;

  std::atomic<bool> stop{false};
  int frames = 0, retries = 0;
  double previous_timestamp = -1;
  while (frames < 5 && retries < 20) {
    CapturedFrame frame;
    const CaptureResult result = capture.Read(&frame, stop);
    ASSERT_NE(result, CaptureResult::kLost) << capture.Describe();
    if (result == CaptureResult::kRetry) {
      ++retries;  // a camera's first frames may be corrupt
      continue;
    }
    ASSERT_EQ(result, CaptureResult::kFrame);
    EXPECT_EQ(frame.image.cols, capture.width());
    EXPECT_EQ(frame.image.rows, capture.height());
    EXPECT_EQ(frame.image.type(), expected_type) << capture.fourcc();
    EXPECT_GT(frame.timestamp_s, previous_timestamp);
    previous_timestamp = frame.timestamp_s;
    ++frames;
  }
  EXPECT_EQ(frames, 5) << capture.Describe() << ", " << retries << " bad frames";
  EXPECT_EQ(capture.stats().frames, 5u);
  RecordProperty("negotiated", capture.Describe());
}

}  // namespace
}  // namespace umbra
