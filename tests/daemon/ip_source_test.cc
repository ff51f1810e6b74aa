// IP camera sources (daemon/ip_source.h): URL credentials redacted and
// inserted; umbrad on a local MJPEG-over-HTTP camera (mjpeg_server.py serving
// the walk recording's frames as JPEG, with basic auth) that is killed and
// restarted mid-run: camera_lost, then camera_found, and the password never
// logged. RTSP from gst-rtsp-server (rtsp_server.py): the source's loss and
// reconnect on a lossy H.264 stream; a lossless one that decodes to the
// recording's pixels; and umbrad on the walk streamed losslessly, which reports
// the file replay's events and survives the server's kills and restarts.
#include "daemon/ip_source.h"

#include <gtest/gtest.h>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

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

// python3-gi with GstRtspServer (tests/daemon/rtsp_server.py): without them
// the test is skipped, unless CI is set, where it fails.
bool HaveRtspServer() {
  return std::system("/usr/bin/python3 -c \"import gi; gi.require_version('GstRtspServer', '1.0'); "
                     "from gi.repository import GstRtspServer\" 2>/dev/null") == 0;
}
#define UMBRA_REQUIRE_RTSP_SERVER()                                                                  \
  if (!HaveRtspServer()) {                                                                           \
    const char* umbra_ci_ = std::getenv("CI");                                                       \
    const char* umbra_what_ = "python3-gi / gir1.2-gst-rtsp-server-1.0 missing";                     \
    if (umbra_ci_ && *umbra_ci_) FAIL() << umbra_what_ << " and CI is set (scripts/setup.sh)";       \
    GTEST_SKIP() << umbra_what_ << " (scripts/setup.sh installs them)";                              \
  }

// RTSP (gst-rtsp-server, H.264) read by the FrameSource itself: frames, kLost
// within the timeout once the server is killed, Reconnect() once it is back.
TEST(IpSourceRtsp, FramesLossAndReconnect) {
  UMBRA_REQUIRE_PROGRAM(python, "python3");
  UMBRA_REQUIRE_RTSP_SERVER();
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

// ---------------------------------------------------------------------------
// The walk as a lossless RTSP stream: the file replay's events.
// ---------------------------------------------------------------------------

fs::path WalkFrame(int i) {
  char name[32];
  std::snprintf(name, sizeof(name), "frame_%05d.png", i);
  return testing::DemoRecording("walk") / name;
}

// `dir`/frame_%05d.png: `lead_in` all-black frames, then links to the walk's frames [0, count).
void WriteStreamFrames(const fs::path& dir, int lead_in, int count) {
  fs::create_directories(dir);
  const cv::Mat first = cv::imread(WalkFrame(0).string(), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(first.empty()) << WalkFrame(0);
  const cv::Mat black = cv::Mat::zeros(first.size(), first.type());
  for (int i = 0; i < lead_in + count; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "frame_%05d.png", i);
    if (i < lead_in) {
      ASSERT_TRUE(cv::imwrite((dir / name).string(), black));
    } else {
      fs::create_symlink(WalkFrame(i - lead_in), dir / name);
    }
  }
}

std::vector<std::string> RtspServer(int port, const fs::path& frames, bool once) {
  std::vector<std::string> args = {"/usr/bin/python3", (testing::SourceDir() / "tests/daemon/rtsp_server.py").string(),
                                   std::to_string(port), (frames / "frame_%05d.png").string(), "--lossless"};
  if (once) args.push_back("--once");
  return args;
}

// The lossless stream (rtsp_server.py --lossless) hands over the recording's
// pixels: every decoded frame is, in each of its three channels, a walk frame
// exactly, and they come in the walk's order. What the next test asks for
// (the file replay's events, not similar ones) rests on this.
TEST(IpSourceRtsp, LosslessStreamDeliversTheRecordingsPixels) {
  UMBRA_REQUIRE_PROGRAM(python, "python3");
  UMBRA_REQUIRE_RTSP_SERVER();
  constexpr int kFrames = 30;
  const fs::path dir = testing::ScratchDir("ip_rtsp_lossless");
  WriteStreamFrames(dir / "png", 0, kFrames);
  std::vector<cv::Mat> walk;
  for (int i = 0; i < kFrames; ++i) walk.push_back(cv::imread(WalkFrame(i).string(), cv::IMREAD_UNCHANGED));
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  const pid_t rtsp = testing::SpawnProcess(RtspServer(port, dir / "png", true), dir / "rtsp.txt");
  ASSERT_GT(rtsp, 0);
  ASSERT_TRUE(testing::WaitFor([&] { return ReadAll(dir / "rtsp.txt").find("serving") != std::string::npos; }, 20))
      << ReadAll(dir / "rtsp.txt");
  CameraConfig c;
  c.name = "rtsp";
  c.source = "rtsp://127.0.0.1:" + std::to_string(port) + "/cam";
  c.v4l2.timeout_ms = 2000;
  std::unique_ptr<FrameSource> source = OpenSource(c);
  std::atomic<bool> stop{false};
  std::vector<int> matched;  // the walk frame each decoded frame is
  std::string mismatch;
  for (int reads = 0; reads < 3 * kFrames && mismatch.empty(); ++reads) {
    SourceFrame f;
    const SourceStatus st = source->Next(&f, stop);
    if (st == SourceStatus::kLost) break;
    if (st != SourceStatus::kFrame) continue;
    std::vector<cv::Mat> channels;
    cv::split(f.image, channels);
    const int want = matched.empty() ? -1 : matched.back() + 1;
    int found = -1;
    double diff = -1;
    for (int k = std::max(0, want); k < kFrames && found < 0; ++k) {
      double worst = 0;
      for (const cv::Mat& ch : channels) worst = std::max(worst, cv::norm(ch, walk[k], cv::NORM_INF));
      if (k == want) diff = worst;
      if (worst == 0) found = k;
      if (want >= 0) break;  // after the first, only the next walk frame will do
    }
    if (found < 0)
      mismatch = "decoded frame " + std::to_string(matched.size()) +
                 (want < 0 ? std::string(" is no walk frame")
                           : " is not walk frame " + std::to_string(want) + " (max |diff| " + std::to_string(diff) +
                                 " of 255)");
    else
      matched.push_back(found);
  }
  testing::StopProcess(rtsp, 5);
  EXPECT_EQ(mismatch, "");
  ASSERT_FALSE(matched.empty()) << "no frame decoded:\n" << ReadAll(dir / "rtsp.txt");
  EXPECT_LE(matched.front(), 5) << "frames lost at the start of the stream";
  EXPECT_EQ(matched.back(), kFrames - 1) << "the stream's last frames were not delivered";
  std::cout << "lossless RTSP: walk frames " << matched.front() << ".." << matched.back() << " decoded exactly\n";
}

struct Occluder {
  std::string type, sign;
  long id = 0, frame = 0;
  double azimuth_deg = 0, elevation_deg = 0;
};

// The start/update/end lines of events.jsonl before its first camera_lost (all of them without one).
std::vector<Occluder> OccludersUntilLost(const fs::path& events) {
  std::vector<Occluder> out;
  std::istringstream in(ReadAll(events));
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const YAML::Node e = YAML::Load(line);  // JSON is YAML
    const std::string type = e["type"].as<std::string>();
    if (type == "camera_lost") break;
    if (type != "start" && type != "update" && type != "end") continue;
    out.push_back({type, e["sign"].IsNull() ? "" : e["sign"].as<std::string>(), e["id"].as<long>(),
                   e["frame"].as<long>(), e["azimuth_deg"].as<double>(), e["elevation_deg"].as<double>()});
  }
  return out;
}

// "" when `got`, its frame numbers `offset` higher, is `want` line by line:
// type, id, sign and frame equal, azimuth (on the circle) and elevation within
// tol_deg; otherwise the first difference.
std::string CompareOccluders(const std::vector<Occluder>& want, const std::vector<Occluder>& got, long offset,
                             double tol_deg) {
  auto describe = [](const Occluder& o, long shift) {
    return fmt::format("{} id {} frame {} {} az {:.4f} el {:.4f}", o.type, o.id, o.frame - shift, o.sign,
                       o.azimuth_deg, o.elevation_deg);
  };
  for (std::size_t i = 0; i < std::max(want.size(), got.size()); ++i) {
    if (i >= want.size()) return "extra line " + std::to_string(i) + ": " + describe(got[i], offset);
    if (i >= got.size()) return "missing line " + std::to_string(i) + ": " + describe(want[i], 0);
    const Occluder &a = want[i], &b = got[i];
    const double daz = std::fabs(std::remainder(a.azimuth_deg - b.azimuth_deg, 360.0));
    if (a.type != b.type || a.id != b.id || a.sign != b.sign || a.frame != b.frame - offset || daz > tol_deg ||
        std::fabs(a.elevation_deg - b.elevation_deg) > tol_deg)
      return "line " + std::to_string(i) + ": file " + describe(a, 0) + ", stream " + describe(b, offset);
  }
  return "";
}

std::string UmbradConfig(const fs::path& state, const fs::path& model, const std::string& source) {
  // timeout 2 s (the default): it bounds the opening too, and FFmpeg reads about a second of an
  // RTSP stream (its probe) before the first frame. A deep queue: umbrad opens the stream before
  // it sets the pipeline up (the noise propagation, seconds), and the frames of those seconds then
  // arrive at once; the default 4 would skip most of them and shift the walk against the file replay.
  return "state_dir: " + state.string() + "\ndefaults:\n  model: " + model.string() +
         "\n  v4l2: {timeout_s: 2}\n  reconnect: {initial_s: 0.2, max_s: 1}\n  status: {interval_s: 0.5}\n"
         "  queue: {max_frames: 250}\n  maps: {write: none}\ncameras:\n  - name: walk\n    source: " +
         source + "\n";
}

long CountOf(const std::string& text, const std::string& what) {
  long n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

// umbrad on rtsp://127.0.0.1:PORT/cam, the walk streamed once losslessly after
// a lead-in of black frames, reports the file replay's occluder events: the
// same lines with the frame numbers shifted by the black frames it received.
// Frames lost at the start of a stream are lead-in frames; umbrad drops black
// frames as invalid and counts them (status.json frames_invalid), so the shift
// is measured, not fitted to the events. The same pixels and the same frame
// sequence (the pipeline's filters count frames, not seconds) give the same
// events: azimuth and elevation agree to 1e-3 deg, the differences being the
// float rounding of the stream's three equal channels folded into one. Then
// the server is killed (after the stream and once more mid-stream) and
// restarted: camera_lost, camera_found and frames again each time.
TEST(IpSourceRtsp, UmbradOnTheStreamReportsTheFileReplaysEvents) {
  UMBRA_REQUIRE_PROGRAM(python, "python3");
  UMBRA_REQUIRE_RTSP_SERVER();
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const fs::path model = testing::DemoModel();
  ASSERT_FALSE(model.empty()) << "building the demo model failed";
  constexpr int kLeadIn = 25, kWalk = 175;
  constexpr double kTolDeg = 1e-3;
  const fs::path dir = testing::ScratchDir("ip_rtsp_events");
  WriteStreamFrames(dir / "png", kLeadIn, kWalk);
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  pid_t rtsp = testing::SpawnProcess(RtspServer(port, dir / "png", true), dir / "rtsp.txt");
  ASSERT_GT(rtsp, 0);
  ASSERT_TRUE(testing::WaitFor([&] { return ReadAll(dir / "rtsp.txt").find("serving") != std::string::npos; }, 20))
      << ReadAll(dir / "rtsp.txt");
  std::ofstream(dir / "rtsp.yaml") << UmbradConfig(dir / "rtsp", model,
                                                   "rtsp://127.0.0.1:" + std::to_string(port) + "/cam");
  std::ofstream(dir / "file.yaml") << UmbradConfig(dir / "file", model, testing::DemoRecording("walk").string());
  const fs::path events = dir / "rtsp" / "walk" / "events.jsonl", status = dir / "rtsp" / "walk" / "status.json";
  const pid_t umbrad = testing::SpawnProcess(
      {testing::UmbradBinary().string(), "--config", (dir / "rtsp.yaml").string()}, dir / "rtsp_log.txt");
  ASSERT_GT(umbrad, 0);
  // The file replay meanwhile (as fast as it goes; it ends with the recording).
  const pid_t replay = testing::SpawnProcess(
      {testing::UmbradBinary().string(), "--config", (dir / "file.yaml").string()}, dir / "file_log.txt");
  ASSERT_GT(replay, 0);
  const int replay_rc = testing::WaitExit(replay, 120);

  // The stream ends; the mount is gone, so umbrad loses the camera and cannot get it back.
  const bool ended = testing::WaitFor(
      [&] { return ReadAll(dir / "rtsp.txt").find("end of stream") != std::string::npos; }, 60);
  const bool lost = ended && testing::WaitFor([&] { return CountOf(ReadAll(events), "\"camera_lost\"") >= 1; }, 15);
  // The status umbrad wrote with the loss: nothing comes in until the server is back.
  const bool settled =
      lost &&
      testing::WaitFor([&] { return ReadAll(status).find("\"state\":\"camera_lost\"") != std::string::npos; }, 5);
  const std::string status_at_loss = ReadAll(status);
  // Killed and restarted (looping): found, and frames again.
  kill(rtsp, SIGKILL);
  testing::WaitExit(rtsp, 5);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // a few refused reopen attempts
  rtsp = testing::SpawnProcess(RtspServer(port, dir / "png", false), dir / "rtsp.txt");
  auto running = [&] { return ReadAll(status).find("\"state\":\"running\"") != std::string::npos; };
  const bool found = lost && testing::WaitFor([&] { return CountOf(ReadAll(events), "\"camera_found\"") >= 1; }, 20);
  const bool running_again = found && testing::WaitFor(running, 30);
  // Killed mid-stream this time, and restarted.
  bool lost_again = false, found_again = false, running_third = false;
  if (running_again) {
    kill(rtsp, SIGKILL);
    testing::WaitExit(rtsp, 5);
    lost_again = testing::WaitFor([&] { return CountOf(ReadAll(events), "\"camera_lost\"") >= 2; }, 15);
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    rtsp = testing::SpawnProcess(RtspServer(port, dir / "png", false), dir / "rtsp.txt");
    found_again = testing::WaitFor([&] { return CountOf(ReadAll(events), "\"camera_found\"") >= 2; }, 20);
    running_third = found_again && testing::WaitFor(running, 30);
  }
  testing::StopProcess(umbrad, 30);
  testing::StopProcess(rtsp, 5);
  const std::string log = ReadAll(dir / "rtsp_log.txt");
  ASSERT_EQ(replay_rc, 0) << ReadAll(dir / "file_log.txt");
  ASSERT_TRUE(ended) << ReadAll(dir / "rtsp.txt") << log;
  ASSERT_TRUE(lost) << "no camera_lost after the stream ended:\n" << log;
  ASSERT_TRUE(settled) << status_at_loss;
  EXPECT_TRUE(found) << log;
  EXPECT_TRUE(running_again) << ReadAll(status);
  EXPECT_TRUE(lost_again) << log;
  EXPECT_TRUE(found_again) << log;
  EXPECT_TRUE(running_third) << ReadAll(status);

  const YAML::Node at_loss = YAML::Load(status_at_loss);
  const long black = at_loss["frames_invalid"].as<long>();
  EXPECT_EQ(at_loss["frames_skipped"].as<long>(), 0) << "frames skipped mid-stream would shift the walk";
  ASSERT_GE(black, 1) << "the stream lost all " << kLeadIn << " lead-in frames: walk frames may be missing";
  ASSERT_LE(black, kLeadIn);
  EXPECT_EQ(at_loss["frames_in"].as<long>(), black + kWalk) << "the whole walk after the lead-in: " << status_at_loss;
  const std::vector<Occluder> want = OccludersUntilLost(dir / "file" / "walk" / "events.jsonl");
  const std::vector<Occluder> got = OccludersUntilLost(events);
  ASSERT_GE(std::count_if(want.begin(), want.end(), [](const Occluder& o) { return o.type == "start"; }), 1)
      << "the file replay reported no occluder: nothing to compare";
  EXPECT_EQ(CompareOccluders(want, got, black, kTolDeg), "")
      << kLeadIn - black << " lead-in frames lost; the stream's events:\n" << ReadAll(events);
  // The comparison sees a stream one frame early or late.
  EXPECT_NE(CompareOccluders(want, got, black + 1, kTolDeg), "");
  EXPECT_NE(CompareOccluders(want, got, black - 1, kTolDeg), "");
  std::cout << "RTSP: " << kLeadIn - black << " of " << kLeadIn << " lead-in frames lost; " << got.size()
            << " occluder lines, as in the file replay\n";
}

}  // namespace
}  // namespace umbra
