// umbrad's event JSON (daemon/outputs.h): lines that a strict JSON parser
// reads back with the schema's fields per type; exact numbers, valid UTF-8.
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
// JSON lines
// ---------------------------------------------------------------------------

TEST(EventJson, StartHasOccluderFieldsOnly) {
  const std::string line = EventToJson(Occluder("start", 7));
  EXPECT_EQ(line.find('\n'), std::string::npos);
  const Json j = ParseOrFail(line);
  ASSERT_EQ(j.kind, Json::kObject);
  EXPECT_EQ(j["type"].text, "start");
  EXPECT_EQ(j["id"].number, 7);
  EXPECT_EQ(j["camera"].text, "porch");
  EXPECT_EQ(j["frame"].number, 1234);
  EXPECT_EQ(j["time"].text, "2026-06-01T12:00:00.100Z");
  EXPECT_EQ(j["monotonic_s"].number, 5021.25);
  EXPECT_EQ(j["azimuth_deg"].number, 12.5);
  EXPECT_EQ(j["elevation_deg"].number, 30.25);
  EXPECT_EQ(j["extent_deg"].number, 8);
  EXPECT_EQ(j["sign"].text, "blocked");
  EXPECT_EQ(j["score"].number, 7.5);
  EXPECT_EQ(j["scale_deg"].number, 5);
  for (const char* absent : {"duration_s", "peak_score", "peak_azimuth_deg", "peak_elevation_deg", "message"})
    EXPECT_FALSE(j.Has(absent)) << absent;
  EXPECT_EQ(j.keys.front(), "type");
  // A distant occluder: no position.
  EXPECT_EQ(j["kind"].text, "distant");
  EXPECT_EQ(j["distance_m"].kind, Json::kNull);
  EXPECT_EQ(j["position_m"].kind, Json::kNull);
}

TEST(EventJson, NearOccluderHasItsGroundPosition) {
  DaemonEvent e = Occluder("update", 3);
  e.near = true;
  e.distance_m = 2.75;
  e.position_x_m = 2.5;
  e.position_y_m = -1.25;
  const Json j = ParseOrFail(EventToJson(e));
  EXPECT_EQ(j["kind"].text, "near");
  EXPECT_EQ(j["distance_m"].number, 2.75);
  ASSERT_EQ(j["position_m"].kind, Json::kArray);
  ASSERT_EQ(j["position_m"].items.size(), 2u);
  EXPECT_EQ(j["position_m"].items[0].number, 2.5);
  EXPECT_EQ(j["position_m"].items[1].number, -1.25);
  EXPECT_EQ(j["scale_deg"].kind, Json::kNull);  // a near blob is not a map's
}

TEST(EventJson, UpdateRevealedAndUnknownSign) {
  DaemonEvent e = Occluder("update", 8);
  e.sign = +1;
  Json j = ParseOrFail(EventToJson(e));
  EXPECT_EQ(j["sign"].text, "revealed");
  EXPECT_FALSE(j.Has("duration_s"));
  e.sign = 0;
  j = ParseOrFail(EventToJson(e));
  EXPECT_EQ(j["sign"].kind, Json::kNull);
}

TEST(EventJson, EndHasPeakAndDuration) {
  const Json j = ParseOrFail(EventToJson(Occluder("end", 9)));
  EXPECT_EQ(j["type"].text, "end");
  EXPECT_EQ(j["id"].number, 9);
  EXPECT_EQ(j["duration_s"].number, 3.5);
  EXPECT_EQ(j["peak_score"].number, 9.75);
  EXPECT_EQ(j["peak_azimuth_deg"].number, 14);
  EXPECT_EQ(j["peak_elevation_deg"].number, 31);
  EXPECT_EQ(j["azimuth_deg"].number, 12.5);
  EXPECT_FALSE(j.Has("message"));
}

TEST(EventJson, CameraEventsHaveMessageNoOccluderFields) {
  for (const char* type : {"camera_lost", "camera_found", "rebaseline", "camera_moved"}) {
    const Json j = ParseOrFail(EventToJson(CameraEvent(type, "ENODEV on /dev/video0")));
    EXPECT_EQ(j["type"].text, type);
    EXPECT_EQ(j["message"].text, "ENODEV on /dev/video0");
    EXPECT_EQ(j["camera"].text, "porch");
    EXPECT_EQ(j["time"].text, "2026-06-01T12:00:00.000Z");
    EXPECT_EQ(j["frame"].kind, Json::kNull);  // frame -1 = none
    for (const char* absent : {"id", "azimuth_deg", "elevation_deg", "extent_deg", "sign", "score", "duration_s",
                               "peak_score"})
      EXPECT_FALSE(j.Has(absent)) << type << " " << absent;
  }
}

TEST(EventJson, NonFiniteNumbersAreNull) {
  DaemonEvent e = Occluder("end", 1);
  e.score = std::numeric_limits<double>::quiet_NaN();
  e.azimuth_deg = std::numeric_limits<double>::infinity();
  e.peak_score = -std::numeric_limits<double>::infinity();
  e.wall_time = std::numeric_limits<double>::quiet_NaN();
  const std::string line = EventToJson(e);
  EXPECT_EQ(line.find("nan"), std::string::npos) << line;
  EXPECT_EQ(line.find("inf"), std::string::npos) << line;
  const Json j = ParseOrFail(line);
  EXPECT_EQ(j["score"].kind, Json::kNull);
  EXPECT_EQ(j["azimuth_deg"].kind, Json::kNull);
  EXPECT_EQ(j["peak_score"].kind, Json::kNull);
  EXPECT_EQ(j["time"].kind, Json::kNull);
  EXPECT_EQ(j["elevation_deg"].number, 30.25);
}

TEST(EventJson, StringsAreEscapedAndValidUtf8) {
  DaemonEvent e = CameraEvent("camera_lost", std::string("say \"hi\"\\ \n\t\x01 caf\xc3\xa9 bad\xff\xfe end"));
  e.camera = "cam\"1";
  const std::string line = EventToJson(e);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  const Json j = ParseOrFail(line);
  EXPECT_EQ(j["camera"].text, "cam\"1");
  EXPECT_EQ(j["message"].text, "say \"hi\"\\ \n\t\x01 caf\xc3\xa9 bad\xef\xbf\xbd\xef\xbf\xbd end");
}

TEST(EventJson, NumbersRoundTripExactly) {
  DaemonEvent e = Occluder("update", 2);
  e.azimuth_deg = 0.1 + 0.2;
  e.monotonic_s = 1e-300;
  e.score = -123456789.125;
  const Json j = ParseOrFail(EventToJson(e));
  EXPECT_EQ(j["azimuth_deg"].number, 0.1 + 0.2);
  EXPECT_EQ(j["monotonic_s"].number, 1e-300);
  EXPECT_EQ(j["score"].number, -123456789.125);
}

TEST(IsoTime, FormatAndRounding) {
  EXPECT_EQ(IsoTimeUtc(kJune1Noon + 0.1), "2026-06-01T12:00:00.100Z");
  EXPECT_EQ(IsoTimeUtc(0), "1970-01-01T00:00:00.000Z");
  EXPECT_EQ(IsoTimeUtc(-0.001), "1969-12-31T23:59:59.999Z");
  EXPECT_EQ(IsoTimeUtc(951868799.9996), "2000-03-01T00:00:00.000Z");  // rounds over the leap day
  EXPECT_EQ(IsoTimeUtc(951868799.25), "2000-02-29T23:59:59.250Z");
  EXPECT_EQ(IsoTimeUtc(std::numeric_limits<double>::quiet_NaN()), "");
  EXPECT_EQ(IsoTimeUtc(1e20), "");
  const std::regex iso(R"(\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}\.\d{3}Z)");
  for (double t : {1.0, 1e9 + 0.5, 1.7e9 + 0.123, 4102444800.0})
    EXPECT_TRUE(std::regex_match(IsoTimeUtc(t), iso)) << IsoTimeUtc(t);
}

}  // namespace
}  // namespace umbra
