// IP camera sources (daemon/ip_source.h): URL credentials redacted and
// inserted; umbrad on a local MJPEG-over-HTTP camera (mjpeg_server.py serving
// the walk recording's frames as JPEG, with basic auth) that is killed and
// restarted mid-run: camera_lost, then camera_found, and the password never logged.
#include "daemon/ip_source.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "daemon/config.h"
#include "tests/daemon/monitoring_test_support.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

TEST(IpSourceUrl, RedactsAndInsertsCredentials) {
  EXPECT_EQ(RedactUrl("rtsp://user:pw@cam.local:554/stream"), "rtsp://***@cam.local:554/stream");
  EXPECT_EQ(RedactUrl("http://cam.local/mjpg?a=b@c"), "http://cam.local/mjpg?a=b@c")
      << "an @ after the host is no credential";
  EXPECT_EQ(RedactUrl("https://a@b:c@cam/x"), "https://***@cam/x");
  EXPECT_EQ(RedactUrl("rtsp://cam/x"), "rtsp://cam/x");
  EXPECT_EQ(UrlWithCredentials("rtsp://cam:554/s", "admin:p@ss:w/rd"), "rtsp://admin:p%40ss%3Aw%2Frd@cam:554/s");
  EXPECT_EQ(UrlWithCredentials("http://old:x@cam/s", "u:p"), "http://u:p@cam/s") << "replaces what the URL had";
  EXPECT_EQ(UrlWithCredentials("http://cam", "u:p"), "http://u:p@cam");
  EXPECT_EQ(UrlWithCredentials("http://cam/s", ""), "http://cam/s");
}

// The first `count` frames of the walk as JPEG files in `dir`.
void WriteJpegs(const fs::path& dir, int count) {
  fs::create_directories(dir);
  for (int i = 0; i < count; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "frame_%05d", i);
    const cv::Mat image =
        cv::imread((testing::DemoRecording("walk") / (std::string(name) + ".png")).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(image.empty()) << name;
    ASSERT_TRUE(cv::imwrite((dir / (std::string(name) + ".jpg")).string(), image, {cv::IMWRITE_JPEG_QUALITY, 95}));
  }
}

TEST(IpSourceMjpeg, CameraLostThenFoundWhenTheServerRestarts) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const fs::path model = testing::DemoModel();
  ASSERT_FALSE(model.empty()) << "building the demo model failed";
  const fs::path dir = testing::ScratchDir("ip_source");
  WriteJpegs(dir / "jpeg", 30);
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  const std::string password = "pa:ss@w0rd";
  std::ofstream(dir / "camera.cred") << "viewer:" << password << "\n";
  const std::vector<std::string> server = {"/usr/bin/python3",
                                           (testing::SourceDir() / "tests/daemon/mjpeg_server.py").string(),
                                           std::to_string(port),
                                           (dir / "jpeg").string(),
                                           "25",
                                           "viewer:" + password};
  pid_t camera = testing::SpawnProcess(server, dir / "camera.txt");
  ASSERT_GT(camera, 0);
  ASSERT_TRUE(testing::WaitFor([&] { return ReadAll(dir / "camera.txt").find("serving") != std::string::npos; }, 20))
      << ReadAll(dir / "camera.txt");

  const fs::path config = dir / "umbrad.yaml";
  std::ofstream(config)
      << "state_dir: " << (dir / "state").string() << "\ndefaults:\n  model: " << model.string()
      << "\n  v4l2: {timeout_s: 1}\n  reconnect: {initial_s: 0.2, max_s: 1}\n  status: {interval_s: 0.5}\n"
      << "cameras:\n  - name: ip\n    source: http://127.0.0.1:" << port << "/stream\n"
      << "    credentials_file: " << (dir / "camera.cred").string() << "\n";
  const pid_t umbrad =
      testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, dir / "log.txt");
  ASSERT_GT(umbrad, 0);
  const fs::path status = dir / "state" / "ip" / "status.json";
  const fs::path events = dir / "state" / "ip" / "events.jsonl";
  const bool running =
      testing::WaitFor([&] { return ReadAll(status).find("\"state\":\"running\"") != std::string::npos; }, 60);
  bool lost = false, found = false;
  if (running) {
    kill(camera, SIGKILL);
    testing::WaitExit(camera, 5);
    lost = testing::WaitFor([&] { return ReadAll(events).find("\"camera_lost\"") != std::string::npos; }, 15);
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // a few failed reopen attempts
    camera = testing::SpawnProcess(server, dir / "camera.txt");
    found = testing::WaitFor([&] { return ReadAll(events).find("\"camera_found\"") != std::string::npos; }, 20);
  }
  // Frames again after the return: the status reaches running once more.
  const bool running_again =
      found && testing::WaitFor([&] { return ReadAll(status).find("\"state\":\"running\"") != std::string::npos; }, 30);
  testing::StopProcess(umbrad, 30);
  testing::StopProcess(camera, 5);
  const std::string log = ReadAll(dir / "log.txt");
  ASSERT_TRUE(running) << "never running:\n" << log << ReadAll(status);
  EXPECT_TRUE(lost) << log;
  EXPECT_TRUE(found) << log;
  EXPECT_TRUE(running_again) << ReadAll(status);
  const std::string lines = ReadAll(events);
  EXPECT_LT(lines.find("\"camera_lost\""), lines.find("\"camera_found\"")) << "lost before found:\n" << lines;
  EXPECT_EQ(log.find(password), std::string::npos) << "the password was logged:\n" << log;
  EXPECT_EQ(lines.find(password), std::string::npos) << "the password is in the event log";
  EXPECT_NE(log.find("http://127.0.0.1:" + std::to_string(port) + "/stream"), std::string::npos) << log;
}

// RTSP (gst-rtsp-server, H.264) read by the FrameSource itself: frames, kLost
// within the timeout once the server is killed, Reconnect() once it is back.
TEST(IpSourceRtsp, FramesLossAndReconnect) {
  UMBRA_REQUIRE_PROGRAM(python, "python3");
  {
    // python3-gi and GstRtspServer: without them (outside CI) the case is skipped.
    const int rc = std::system(
        "/usr/bin/python3 -c \"import gi; gi.require_version('GstRtspServer', '1.0'); "
        "from gi.repository import GstRtspServer\" 2>/dev/null");
    if (rc != 0) {
      const char* ci = std::getenv("CI");
      if (ci && *ci) FAIL() << "python3-gi / gir1.2-gst-rtsp-server-1.0 missing and CI is set (scripts/setup.sh)";
      GTEST_SKIP() << "python3-gi / gir1.2-gst-rtsp-server-1.0 missing (scripts/setup.sh installs them)";
    }
  }
  const fs::path dir = testing::ScratchDir("ip_rtsp");
  WriteJpegs(dir / "jpeg", 25);
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  const std::vector<std::string> server = {"/usr/bin/python3",
                                           (testing::SourceDir() / "tests/daemon/rtsp_server.py").string(),
                                           std::to_string(port), (dir / "jpeg" / "frame_%05d.jpg").string()};
  pid_t rtsp = testing::SpawnProcess(server, dir / "rtsp.txt");
  ASSERT_GT(rtsp, 0);
  ASSERT_TRUE(testing::WaitFor([&] { return ReadAll(dir / "rtsp.txt").find("serving") != std::string::npos; }, 20))
      << ReadAll(dir / "rtsp.txt");
  CameraConfig c;
  c.name = "rtsp";
  c.source = "rtsp://127.0.0.1:" + std::to_string(port) + "/cam";
  c.v4l2.timeout_ms = 2000;
  c.v4l2.reconnect_initial_s = 0.2;
  c.v4l2.reconnect_max_s = 1;
  ASSERT_TRUE(c.is_ip());
  std::unique_ptr<FrameSource> source = OpenSource(c);
  std::atomic<bool> stop{false};
  SourceFrame f;
  int frames = 0;
  for (int i = 0; i < 50 && frames < 10; ++i)
    if (source->Next(&f, stop) == SourceStatus::kFrame) ++frames;
  EXPECT_EQ(frames, 10);
  EXPECT_EQ(f.image.cols, 256);
  EXPECT_EQ(f.image.rows, 256);
  EXPECT_TRUE(source->live());
  kill(rtsp, SIGKILL);
  testing::WaitExit(rtsp, 5);
  const auto t0 = std::chrono::steady_clock::now();
  SourceStatus s = SourceStatus::kFrame;
  for (int i = 0; i < 200 && s != SourceStatus::kLost; ++i) s = source->Next(&f, stop);
  const double lost_after_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(s, SourceStatus::kLost);
  EXPECT_LT(lost_after_s, 10) << "the loss took too long to see";
  rtsp = testing::SpawnProcess(server, dir / "rtsp.txt");
  EXPECT_TRUE(source->Reconnect(stop));
  EXPECT_EQ(source->reconnects(), 1);
  EXPECT_EQ(source->Next(&f, stop), SourceStatus::kFrame);
  testing::StopProcess(rtsp, 5);
}

}  // namespace
}  // namespace umbra
