// The Prometheus metrics: the histogram and the exposition text, the HTTP
// server component, and GET /metrics of a running umbrad checked by
// `promtool check metrics`. promtool missing: a failure with CI set, else a skip.
#include <httplib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "daemon/http_server.h"
#include "daemon/metrics.h"
#include "tests/daemon/monitoring_test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using testing::ReadText;

// The samples of an exposition text: "name{labels}" -> value.
std::map<std::string, double> Samples(const std::string& text) {
  std::map<std::string, double> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const std::size_t space = line.rfind(' ');
    out[line.substr(0, space)] = std::stod(line.substr(space + 1));
  }
  return out;
}

// `promtool check metrics` on `text`: its exit status and output.
std::pair<int, std::string> Promtool(const std::string& promtool, const std::string& text) {
  const fs::path dir = testing::ScratchDir("promtool");
  std::ofstream(dir / "metrics.txt") << text;
  const std::string command =
      "'" + promtool + "' check metrics < '" + (dir / "metrics.txt").string() + "' > '" + (dir / "out.txt").string() + "' 2>&1";
  const int status = std::system(command.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, ReadText(dir / "out.txt")};
}

TEST(Histogram, BucketsAreCumulativeWithInfSumAndCount) {
  Histogram h;
  h.Observe(0.0005);  // <= 1 ms
  h.Observe(0.003);   // <= 5 ms
  h.Observe(0.003);
  h.Observe(100);     // beyond the last bound: +Inf only
  h.Observe(-1);      // ignored
  std::string text;
  h.Render("x_seconds", "camera=\"c\"", &text);
  const auto s = Samples(text);
  EXPECT_EQ(s.at("x_seconds_bucket{camera=\"c\",le=\"0.001\"}"), 1);
  EXPECT_EQ(s.at("x_seconds_bucket{camera=\"c\",le=\"0.0025\"}"), 1);
  EXPECT_EQ(s.at("x_seconds_bucket{camera=\"c\",le=\"0.005\"}"), 3);
  EXPECT_EQ(s.at("x_seconds_bucket{camera=\"c\",le=\"30\"}"), 3);
  EXPECT_EQ(s.at("x_seconds_bucket{camera=\"c\",le=\"+Inf\"}"), 4);
  EXPECT_EQ(s.at("x_seconds_count{camera=\"c\"}"), 4);
  EXPECT_NEAR(s.at("x_seconds_sum{camera=\"c\"}"), 100.0065, 1e-9);
}

TEST(Metrics, AddGrowthCarriesOnAcrossRuns) {
  std::atomic<std::uint64_t> counter{0};
  long last = 0;
  CameraMetrics::AddGrowth(counter, 5, &last);
  CameraMetrics::AddGrowth(counter, 7, &last);
  EXPECT_EQ(counter.load(), 7u);
  long restarted = 0;  // a new run of the camera counts from 0 again
  CameraMetrics::AddGrowth(counter, 3, &restarted);
  EXPECT_EQ(counter.load(), 10u);
}

TEST(Metrics, RenderHasHelpTypeAndPassesPromtool) {
  Metrics metrics;
  CameraMetrics* c = metrics.Camera("front \"door\"");
  EXPECT_EQ(metrics.Camera("front \"door\""), c) << "one CameraMetrics per name";
  c->frames_in = 12;
  c->frames_solved = 10;
  c->CountEvent("start", -1);
  c->CountEvent("end", -1);
  c->CountEvent("camera_lost", 0);
  c->solve_seconds.Observe(0.02);
  c->up = 1;
  const std::string text = metrics.Render();
  const auto s = Samples(text);
  EXPECT_EQ(s.at("umbra_frames_solved_total{camera=\"front \\\"door\\\"\"}"), 10);
  EXPECT_EQ(s.at("umbra_events_total{camera=\"front \\\"door\\\"\",type=\"start\",sign=\"blocked\"}"), 1);
  EXPECT_EQ(s.at("umbra_events_total{camera=\"front \\\"door\\\"\",type=\"camera_lost\",sign=\"none\"}"), 1);
  EXPECT_EQ(s.at("umbra_camera_up{camera=\"front \\\"door\\\"\"}"), 1);
  EXPECT_NE(text.find("# TYPE umbra_solve_duration_seconds histogram\n"), std::string::npos);
  EXPECT_NE(text.find("# TYPE umbra_frames_in_total counter\n"), std::string::npos);
  UMBRA_REQUIRE_PROGRAM(promtool, "promtool");
  const auto [rc, out] = Promtool(promtool, text);
  EXPECT_EQ(rc, 0) << out << "\n" << text;
}

TEST(HttpServer, ServesRegisteredPathsOnAChosenPort) {
  HttpServer server;
  int calls = 0;
  server.Get("/metrics", [&] {
    ++calls;
    HttpResponse r;
    r.body = "hello\n";
    return r;
  });
  server.Start("127.0.0.1", 0);
  ASSERT_GT(server.port(), 0);
  httplib::Client client("127.0.0.1", server.port());
  const auto ok = client.Get("/metrics");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_EQ(ok->body, "hello\n");
  const auto missing = client.Get("/metricsX");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  EXPECT_EQ(calls, 1);
  HttpServer taken;
  EXPECT_THROW(taken.Start("127.0.0.1", server.port()), std::runtime_error) << "the port is in use";
  server.Stop();
  server.Stop();  // idempotent
}

// GET /metrics of umbrad replaying the walk: valid exposition text, and the
// solved-frame counter grows between two scrapes.
TEST(MetricsUmbrad, ScrapesPassPromtoolAndFramesSolvedIncreases) {
  UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
  UMBRA_REQUIRE_PROGRAM(promtool, "promtool");
  const fs::path model = testing::DemoModel();
  ASSERT_FALSE(model.empty()) << "building the demo model failed";
  const fs::path dir = testing::ScratchDir("metrics");
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  const fs::path config = dir / "umbrad.yaml";
  std::ofstream(config) << "state_dir: " << (dir / "state").string() << "\nmetrics: {listen: 127.0.0.1:" << port
                        << "}\ndefaults:\n  model: " << model.string() << "\n  realtime: true\n  loop: true\n"
                        << "cameras:\n  - name: demo\n    source: " << testing::DemoRecording("walk").string() << "\n";
  const pid_t pid = testing::SpawnProcess({testing::UmbradBinary().string(), "--config", config.string()}, dir / "log.txt");
  ASSERT_GT(pid, 0);
  httplib::Client client("127.0.0.1", port);
  const std::string solved = "umbra_frames_solved_total{camera=\"demo\"}";
  std::string first;
  const bool up = testing::WaitFor(
      [&] {
        const auto r = client.Get("/metrics");
        if (!r || r->status != 200) return false;
        first = r->body;
        const auto s = Samples(first);
        return s.count(solved) && s.at(solved) > 0;
      },
      120);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const auto second = client.Get("/metrics");
  testing::StopProcess(pid, 30);
  ASSERT_TRUE(up) << "no solved frame reported within 120 s:\n" << first << ReadText(dir / "log.txt");
  ASSERT_TRUE(second);
  EXPECT_EQ(second->get_header_value("Content-Type").rfind("text/plain; version=0.0.4", 0), 0u);
  EXPECT_GT(Samples(second->body).at(solved), Samples(first).at(solved));
  for (const std::string& body : {first, second->body}) {
    const auto [rc, out] = Promtool(promtool, body);
    EXPECT_EQ(rc, 0) << out << "\n" << body;
  }
  const auto s = Samples(second->body);
  EXPECT_EQ(s.at("umbra_camera_up{camera=\"demo\"}"), 1);
  EXPECT_GT(s.at("umbra_solve_duration_seconds_count{camera=\"demo\"}"), 0);
  EXPECT_GT(s.at("umbra_frames_in_total{camera=\"demo\"}"), 0);
  EXPECT_EQ(s.at("umbra_mqtt_enabled"), 0);
}

}  // namespace
}  // namespace umbra
