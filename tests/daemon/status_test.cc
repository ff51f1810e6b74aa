// umbrad's status snapshot and latency percentiles (daemon/outputs.h).
#include "tests/daemon/outputs_test_support.h"

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

using namespace outputs_test;  // the shared helpers and fixtures' vocabulary
using testing::ReadText;

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------------------
// Status, percentiles, rate limiting
// ---------------------------------------------------------------------------

TEST(Status, WrittenAtomicallyAndParses) {
  const fs::path dir = testing::ScratchDir("outputs_status");
  const fs::path path = dir / "state" / "status.json";
  StatusSnapshot s;
  s.camera = "porch";
  s.state = "running";
  s.fps_in = 30;
  s.frames_in = 1000;
  s.frames_dropped = 3;
  s.reconnects = 1;
  s.solve_ms_p99 = std::numeric_limits<double>::quiet_NaN();
  s.condition_estimate = 1.5e6;
  s.false_alarm_configured = 1e-3;
  s.false_alarm_measured = 2e-3;
  s.threshold_z = 5.25;
  s.threshold_method = "empirical";
  s.null_maps = 1500;
  s.null_z_sd = 0.25;
  s.resident_mb = 312.5;
  s.heap_in_use_mb = 201.25;
  s.last_event = EventToJson(Occluder("start", 7));
  s.updated_wall_time = kJune1Noon;
  WriteStatusJson(path.string(), s);
  const std::string text = ReadText(path);
  ASSERT_FALSE(text.empty());
  EXPECT_EQ(text.back(), '\n');
  const Json j = ParseOrFail(text);
  EXPECT_EQ(j["camera"].text, "porch");
  EXPECT_EQ(j["state"].text, "running");
  EXPECT_EQ(j["fps_in"].number, 30);
  EXPECT_EQ(j["frames_in"].number, 1000);
  EXPECT_EQ(j["frames_dropped"].number, 3);
  EXPECT_EQ(j["reconnects"].number, 1);
  EXPECT_EQ(j["solve_ms_p99"].kind, Json::kNull);
  EXPECT_EQ(j["condition_estimate"].number, 1.5e6);
  EXPECT_EQ(j["false_alarm_configured"].number, 1e-3);
  EXPECT_EQ(j["false_alarm_measured"].number, 2e-3);
  EXPECT_EQ(j["threshold_z"].number, 5.25);
  EXPECT_EQ(j["threshold_method"].text, "empirical");
  EXPECT_EQ(j["null_maps"].number, 1500);
  EXPECT_EQ(j["null_z_sd"].number, 0.25);
  EXPECT_EQ(j["resident_mb"].number, 312.5);  // (as given: the sink fills them from ProcessMemory)
  EXPECT_EQ(j["heap_in_use_mb"].number, 201.25);
  double resident = 0, heap = 0;
  ProcessMemory(&resident, &heap);
  EXPECT_GT(resident, 1.0);  // this test process: MB, not bytes or pages
  EXPECT_LT(resident, 1e5);
  EXPECT_GT(heap, 0.0);
  EXPECT_LE(heap, resident + 1e4);
  EXPECT_EQ(j["updated"].text, "2026-06-01T12:00:00.000Z");
  EXPECT_EQ(j["last_event"].kind, Json::kObject);
  EXPECT_EQ(j["last_event"]["id"].number, 7);
  for (const char* key : {"fps_solved", "frames_solved", "frames_skipped", "frames_invalid", "events", "open_events",
                          "solve_ms_p50", "frame_ms_p50", "frame_ms_p99", "noise_sigma", "filter_latency_s",
                          "updated_wall_time"})
    EXPECT_TRUE(j.Has(key)) << key;
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  // Rewritten in place; no last event yet is null.
  s.state = "camera_lost";
  s.last_event.clear();
  WriteStatusJson(path.string(), s);
  const Json again = ParseOrFail(ReadText(path));
  EXPECT_EQ(again["state"].text, "camera_lost");
  EXPECT_EQ(again["last_event"].kind, Json::kNull);
  // An unwritable path is logged, not thrown.
  EXPECT_NO_THROW(WriteStatusJson((dir / "state" / "status.json" / "x").string(), s));
  fs::remove_all(dir);
}

TEST(LatencyWindow, Percentiles) {
  LatencyWindow w(1000);
  EXPECT_TRUE(std::isnan(w.Percentile(50)));
  for (int i = 100; i >= 1; --i) w.Add(i);  // order does not matter
  w.Add(std::numeric_limits<double>::quiet_NaN());
  EXPECT_EQ(w.count(), 100);
  EXPECT_DOUBLE_EQ(w.Percentile(50), 50.5);
  EXPECT_DOUBLE_EQ(w.Percentile(99), 99.01);
  EXPECT_DOUBLE_EQ(w.Percentile(0), 1);
  EXPECT_DOUBLE_EQ(w.Percentile(100), 100);
  EXPECT_DOUBLE_EQ(w.Percentile(150), 100);
}

TEST(LatencyWindow, KeepsOnlyTheLastN) {
  LatencyWindow w(10);
  for (int i = 1; i <= 25; ++i) w.Add(i);
  EXPECT_EQ(w.count(), 10);
  EXPECT_EQ(w.total(), 25);
  EXPECT_DOUBLE_EQ(w.Percentile(0), 16);
  EXPECT_DOUBLE_EQ(w.Percentile(100), 25);
  EXPECT_DOUBLE_EQ(w.Percentile(50), 20.5);
  LatencyWindow one(1);
  one.Add(3);
  one.Add(4);
  EXPECT_DOUBLE_EQ(one.Percentile(99), 4);
  EXPECT_THROW(LatencyWindow(0), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
