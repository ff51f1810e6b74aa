// The web view (daemon/web_view.h) on a running umbrad replaying the walk:
// headless Chromium renders the page with the camera panel, both images and
// an event that arrived live by SSE (web_test.py); /api/events?since=ID
// returns exactly the ring's lines after ID; HTTP basic auth refuses a
// request without the password (401) on a server shared with /metrics.
#include <gtest/gtest.h>
#include <httplib.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <vector>

#include "tests/daemon/monitoring_test_support.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A config replaying the walk in real time, looping, with `extra` top-level lines.
fs::path WriteConfig(const fs::path& dir, const fs::path& model, const std::string& extra) {
  const fs::path config = dir / "umbrad.yaml";
  std::ofstream(config) << "state_dir: " << (dir / "state").string() << "\n"
                        << extra << "defaults:\n  model: " << model.string() << "\n  realtime: true\n  loop: true\n"
                        << "cameras:\n  - name: demo\n    source: " << testing::DemoRecording("walk").string() << "\n";
  return config;
}

// The seq numbers of a /api/events body, in order.
std::vector<long> Seqs(const std::string& body) {
  std::vector<long> out;
  const std::regex seq("\\{\"seq\":([0-9]+),\"event\":");
  for (auto it = std::sregex_iterator(body.begin(), body.end(), seq); it != std::sregex_iterator(); ++it)
    out.push_back(std::stol((*it)[1]));
  return out;
}

TEST(WebView, ChromiumRendersThePageAndEventsArriveLive) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  UMBRA_REQUIRE_PROGRAM(chromium, "chromium");
  UMBRA_REQUIRE_PROGRAM(chromedriver, "chromedriver");
  const fs::path model = testing::DemoModel();
  ASSERT_FALSE(model.empty()) << "building the demo model failed";
  const fs::path dir = testing::ScratchDir("web");
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  const fs::path config = WriteConfig(dir, model, "http: {listen: 127.0.0.1:" + std::to_string(port) + "}\n");
  const pid_t pid =
      testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  const std::string url = "http://127.0.0.1:" + std::to_string(port) + "/";
  const pid_t browser =
      testing::SpawnProcess({"/usr/bin/python3", (testing::SourceDir() / "tests/daemon/web_test.py").string(), url,
                             "demo", chromium, chromedriver, (dir / "chromium").string()},
                            dir / "browser.txt");
  ASSERT_GT(browser, 0);
  const int browser_rc = testing::WaitExit(browser, 55);
  if (browser_rc == -1) testing::StopProcess(browser, 5);

  // /api/events?since=ID: the lines after ID, the same as in the whole ring.
  // The browser is done once one event arrived live; the looping walk adds more, so
  // wait (not assert at once) until the ring holds at least 4 lines to split.
  httplib::Client client("127.0.0.1", port);
  bool answered = false;
  std::string all_body;
  std::vector<long> all_seqs;
  testing::WaitFor(
      [&] {
        const auto all = client.Get("/api/events?since=0");
        if (!all) return false;
        answered = true;
        all_body = all->body;
        all_seqs = Seqs(all_body);
        return all_seqs.size() >= 4;
      },
      60);
  ASSERT_TRUE(answered) << "no answer from /api/events";
  ASSERT_GE(all_seqs.size(), 4u) << all_body.substr(0, 2000);
  const long middle = all_seqs[all_seqs.size() / 2];
  const auto after = client.Get(("/api/events?since=" + std::to_string(middle)).c_str());
  ASSERT_TRUE(after);
  EXPECT_EQ(after->get_header_value("Content-Type"), "application/json");
  const std::vector<long> after_seqs = Seqs(after->body);
  ASSERT_FALSE(after_seqs.empty());
  EXPECT_EQ(after_seqs.front(), middle + 1);
  for (std::size_t i = 1; i < after_seqs.size(); ++i) EXPECT_EQ(after_seqs[i], after_seqs[i - 1] + 1);
  // The line with seq middle + 1 is byte-equal in both answers.
  const std::string key = "{\"seq\":" + std::to_string(middle + 1) + ",\"event\":";
  const auto line_of = [&](const std::string& body) {
    const std::size_t a = body.find(key);
    return a == std::string::npos ? std::string() : body.substr(a, body.find("}},", a) - a);
  };
  EXPECT_FALSE(line_of(after->body).empty());
  EXPECT_EQ(line_of(after->body), line_of(all_body));
  EXPECT_EQ(client.Get("/api/events?since=x")->status, 400);
  EXPECT_EQ(client.Get("/api/cameras/nosuch/diff.png")->status, 404);
  const auto status = client.Get("/api/status");
  ASSERT_TRUE(status);
  EXPECT_NE(status->body.find("\"camera\":\"demo\""), std::string::npos) << status->body;
  EXPECT_NE(status->body.find("\"map_plot\":"), std::string::npos) << status->body;
  testing::StopProcess(pid, 30);
  EXPECT_EQ(browser_rc, 0) << ReadAll(dir / "browser.txt") << "\n--- umbrad:\n" << ReadAll(dir / "log.txt");
}

TEST(WebView, BasicAuthRefusesWithoutThePasswordOnASharedServer) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  const fs::path model = testing::DemoModel();
  ASSERT_FALSE(model.empty()) << "building the demo model failed";
  const fs::path dir = testing::ScratchDir("web_auth");
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  std::ofstream(dir / "web.passwd") << "# viewers\nviewer:s3cret:with-colon\n";
  const std::string listen = "127.0.0.1:" + std::to_string(port);
  const fs::path config = WriteConfig(dir, model,
                                      "metrics: {listen: " + listen + "}\nhttp: {listen: " + listen +
                                          ", password_file: " + (dir / "web.passwd").string() + "}\n");
  const pid_t pid =
      testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  httplib::Client client("127.0.0.1", port);
  const bool up = testing::WaitFor([&] { return static_cast<bool>(client.Get("/")); }, 30);
  ASSERT_TRUE(up) << ReadAll(dir / "log.txt");
  for (const char* path : {"/", "/api/status", "/api/events?since=0", "/metrics"}) {
    const auto refused = client.Get(path);
    ASSERT_TRUE(refused);
    EXPECT_EQ(refused->status, 401) << path;
    EXPECT_NE(refused->get_header_value("WWW-Authenticate").find("Basic"), std::string::npos) << path;
  }
  httplib::Client wrong("127.0.0.1", port);
  wrong.set_basic_auth("viewer", "guess");
  EXPECT_EQ(wrong.Get("/")->status, 401);
  httplib::Client right("127.0.0.1", port);
  right.set_basic_auth("viewer", "s3cret:with-colon");
  const auto page = right.Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("/assets/app.js"), std::string::npos);
  const auto metrics = right.Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_EQ(metrics->status, 200) << "the metrics share the web view's server";
  EXPECT_NE(metrics->body.find("umbra_frames_in_total"), std::string::npos);
  testing::StopProcess(pid, 30);
  EXPECT_EQ(ReadAll(dir / "log.txt").find("s3cret"), std::string::npos) << "the password was logged";
}

}  // namespace
}  // namespace umbra
