// umbrad's outputs: JSON lines that a strict JSON parser reads back with the
// schema's fields per type, an event log that survives a full disk without
// losing or reordering lines, retention that deletes only its own files,
// hooks without a shell that are time-limited and never block, percentiles.
#include "daemon/outputs.h"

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

using testing::ReadText;

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------------------
// A strict JSON (RFC 8259) reader: rejects NaN, Infinity, trailing commas,
// unescaped control characters and trailing text, which a YAML parser or a
// lenient JSON library would let through.
// ---------------------------------------------------------------------------
struct Json {
  enum Kind { kNull, kBool, kNumber, kString, kObject, kArray } kind = kNull;
  bool boolean = false;
  double number = 0;
  std::string text;
  std::map<std::string, Json> members;
  std::vector<std::string> keys;  // in file order
  std::vector<Json> items;

  bool Has(const std::string& key) const { return members.count(key) > 0; }
  const Json& operator[](const std::string& key) const {
    static const Json missing;
    auto it = members.find(key);
    return it == members.end() ? missing : it->second;
  }
};

class JsonReader {
 public:
  explicit JsonReader(const std::string& s) : s_(s) {}
  std::optional<Json> Document() {
    Json value;
    Space();
    if (!Value(&value)) return std::nullopt;
    Space();
    if (i_ != s_.size()) return std::nullopt;
    return value;
  }

 private:
  void Space() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  bool Literal(const char* word) {
    const std::size_t n = std::strlen(word);
    if (s_.compare(i_, n, word) != 0) return false;
    i_ += n;
    return true;
  }
  bool Value(Json* out) {
    if (i_ >= s_.size()) return false;
    const char c = s_[i_];
    if (c == '{') return Object(out);
    if (c == '[') return Array(out);
    if (c == '"') {
      out->kind = Json::kString;
      return String(&out->text);
    }
    if (c == 't' && Literal("true")) {
      out->kind = Json::kBool;
      out->boolean = true;
      return true;
    }
    if (c == 'f' && Literal("false")) {
      out->kind = Json::kBool;
      return true;
    }
    if (c == 'n' && Literal("null")) {
      out->kind = Json::kNull;
      return true;
    }
    return Number(out);
  }
  bool Number(Json* out) {
    static const std::regex kNumber(R"(-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?)");
    std::size_t end = i_;
    while (end < s_.size() && std::strchr("+-0123456789.eE", s_[end])) ++end;
    const std::string token = s_.substr(i_, end - i_);
    if (token.empty() || !std::regex_match(token, kNumber)) return false;
    out->kind = Json::kNumber;
    out->number = std::stod(token);
    i_ = end;
    return true;
  }
  static void AppendUtf8(unsigned cp, std::string* out) {
    if (cp < 0x80) {
      *out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      *out += static_cast<char>(0xC0 | (cp >> 6));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      *out += static_cast<char>(0xE0 | (cp >> 12));
      *out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      *out += static_cast<char>(0xF0 | (cp >> 18));
      *out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      *out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      *out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }
  bool Hex4(unsigned* cp) {
    if (i_ + 4 > s_.size()) return false;
    *cp = 0;
    for (int k = 0; k < 4; ++k) {
      const char h = s_[i_++];
      *cp <<= 4;
      if (h >= '0' && h <= '9') *cp |= h - '0';
      else if (h >= 'a' && h <= 'f') *cp |= h - 'a' + 10;
      else if (h >= 'A' && h <= 'F') *cp |= h - 'A' + 10;
      else return false;
    }
    return true;
  }
  bool String(std::string* out) {
    ++i_;  // opening quote
    while (i_ < s_.size()) {
      const unsigned char c = static_cast<unsigned char>(s_[i_]);
      if (c == '"') {
        ++i_;
        return true;
      }
      if (c < 0x20) return false;
      if (c != '\\') {
        *out += static_cast<char>(c);
        ++i_;
        continue;
      }
      if (++i_ >= s_.size()) return false;
      const char e = s_[i_++];
      switch (e) {
        case '"': *out += '"'; break;
        case '\\': *out += '\\'; break;
        case '/': *out += '/'; break;
        case 'b': *out += '\b'; break;
        case 'f': *out += '\f'; break;
        case 'n': *out += '\n'; break;
        case 'r': *out += '\r'; break;
        case 't': *out += '\t'; break;
        case 'u': {
          unsigned cp;
          if (!Hex4(&cp)) return false;
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            unsigned low;
            if (!Literal("\\u") || !Hex4(&low) || low < 0xDC00 || low > 0xDFFF) return false;
            cp = 0x10000 + ((cp - 0xD800) << 10) + (low - 0xDC00);
          }
          AppendUtf8(cp, out);
          break;
        }
        default: return false;
      }
    }
    return false;
  }
  bool Object(Json* out) {
    out->kind = Json::kObject;
    ++i_;
    Space();
    if (i_ < s_.size() && s_[i_] == '}') {
      ++i_;
      return true;
    }
    while (true) {
      Space();
      std::string key;
      if (i_ >= s_.size() || s_[i_] != '"' || !String(&key)) return false;
      Space();
      if (i_ >= s_.size() || s_[i_++] != ':') return false;
      Space();
      Json value;
      if (!Value(&value)) return false;
      if (out->members.count(key)) return false;  // duplicate keys: not what we write
      out->keys.push_back(key);
      out->members[key] = std::move(value);
      Space();
      if (i_ >= s_.size()) return false;
      if (s_[i_] == ',') {
        ++i_;
        continue;
      }
      if (s_[i_] == '}') {
        ++i_;
        return true;
      }
      return false;
    }
  }
  bool Array(Json* out) {
    out->kind = Json::kArray;
    ++i_;
    Space();
    if (i_ < s_.size() && s_[i_] == ']') {
      ++i_;
      return true;
    }
    while (true) {
      Space();
      Json value;
      if (!Value(&value)) return false;
      out->items.push_back(std::move(value));
      Space();
      if (i_ >= s_.size()) return false;
      if (s_[i_] == ',') {
        ++i_;
        continue;
      }
      if (s_[i_] == ']') {
        ++i_;
        return true;
      }
      return false;
    }
  }
  const std::string& s_;
  std::size_t i_ = 0;
};

Json ParseOrFail(const std::string& line) {
  std::optional<Json> json = JsonReader(line).Document();
  EXPECT_TRUE(json.has_value()) << "not strict JSON: " << line;
  return json.value_or(Json{});
}

std::vector<std::string> ReadLines(const fs::path& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

void WriteBytes(const fs::path& path, std::size_t n) {
  std::ofstream out(path, std::ios::binary);
  out << std::string(n, 'x');
}

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

constexpr double kJune1Noon = 1780315200.0;  // 2026-06-01T12:00:00Z

DaemonEvent Occluder(const std::string& type, long id) {
  DaemonEvent e;
  e.type = type;
  e.id = id;
  e.camera = "porch";
  e.frame = 1234;
  e.wall_time = kJune1Noon + 0.1;
  e.monotonic_s = 5021.25;
  e.azimuth_deg = 12.5;
  e.elevation_deg = 30.25;
  e.extent_deg = 8;
  e.sign = -1;
  e.score = 7.5;
  e.duration_s = 3.5;
  e.peak_score = 9.75;
  e.peak_azimuth_deg = 14;
  e.peak_elevation_deg = 31;
  return e;
}

DaemonEvent CameraEvent(const std::string& type, const std::string& message) {
  DaemonEvent e;
  e.type = type;
  e.camera = "porch";
  e.wall_time = kJune1Noon;
  e.monotonic_s = 10;
  e.message = message;
  e.azimuth_deg = 99;  // must not leak into a non-occluder line
  e.id = 5;
  return e;
}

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
  for (const char* absent : {"duration_s", "peak_score", "peak_azimuth_deg", "peak_elevation_deg", "message"})
    EXPECT_FALSE(j.Has(absent)) << absent;
  EXPECT_EQ(j.keys.front(), "type");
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

// ---------------------------------------------------------------------------
// EventLog
// ---------------------------------------------------------------------------

class EventLogTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("outputs_eventlog"); }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

std::vector<long> IdsOf(const std::vector<std::string>& lines) {
  std::vector<long> ids;
  for (const std::string& line : lines) ids.push_back(static_cast<long>(ParseOrFail(line)["id"].number));
  return ids;
}

TEST_F(EventLogTest, AppendsAcrossReopenNeverTruncates) {
  const fs::path path = dir_ / "sub" / "dir" / "events.jsonl";  // parents are created
  {
    EventLog log(path.string());
    EXPECT_EQ(log.path(), path.string());
    EXPECT_TRUE(log.Append(Occluder("start", 1)));
    EXPECT_TRUE(log.Append(Occluder("update", 1)));
    EXPECT_EQ(log.pending(), 0u);
  }
  {
    EventLog log(path.string(), /*sync=*/true);
    EXPECT_TRUE(log.Append(Occluder("end", 1)));
    EXPECT_TRUE(log.Append(CameraEvent("camera_lost", "gone")));
  }
  const std::vector<std::string> lines = ReadLines(path);
  ASSERT_EQ(lines.size(), 4u);
  EXPECT_EQ(ParseOrFail(lines[0])["type"].text, "start");
  EXPECT_EQ(ParseOrFail(lines[1])["type"].text, "update");
  EXPECT_EQ(ParseOrFail(lines[2])["type"].text, "end");
  EXPECT_EQ(ParseOrFail(lines[3])["type"].text, "camera_lost");
  const std::string text = ReadText(path);
  EXPECT_EQ(text.back(), '\n');
  struct stat st;
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777 & ~0644u, 0u);  // 0644 (less under a umask), never executable
}

TEST_F(EventLogTest, FullDiskQueuesThenFlushesInOrder) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "skipped: no /dev/full";
  const fs::path path = dir_ / "events.jsonl";
  fs::create_symlink("/dev/full", path);  // every write: ENOSPC
  EventLog log(path.string());
  EXPECT_FALSE(log.Append(Occluder("start", 1)));
  EXPECT_EQ(log.pending(), 1u);
  EXPECT_FALSE(log.Append(Occluder("update", 2)));
  EXPECT_FALSE(log.Append(Occluder("update", 3)));
  EXPECT_EQ(log.pending(), 3u);
  EXPECT_FALSE(log.Flush());
  EXPECT_EQ(log.written(), 0);

  // Space returns: the path now names a regular file. The log notices the
  // change and writes the backlog first, in order, then the new line.
  fs::remove(path);
  EXPECT_TRUE(log.Append(Occluder("end", 4)));
  EXPECT_EQ(log.pending(), 0u);
  EXPECT_EQ(log.written(), 4);
  EXPECT_EQ(IdsOf(ReadLines(path)), (std::vector<long>{1, 2, 3, 4}));
}

TEST_F(EventLogTest, QueueIsBoundedDroppingOldest) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "skipped: no /dev/full";
  const fs::path path = dir_ / "events.jsonl";
  fs::create_symlink("/dev/full", path);
  EventLog log(path.string(), false, /*max_pending=*/3);
  for (long id = 1; id <= 5; ++id) EXPECT_FALSE(log.Append(Occluder("update", id)));
  EXPECT_EQ(log.pending(), 3u);
  EXPECT_EQ(log.dropped(), 2);
  fs::remove(path);
  EXPECT_TRUE(log.Flush());
  EXPECT_EQ(IdsOf(ReadLines(path)), (std::vector<long>{3, 4, 5}));
}

TEST_F(EventLogTest, UnwritableDirectoryQueuesAndRecovers) {
  // The parent is a regular file: open() fails (ENOTDIR) until it is fixed.
  const fs::path blocker = dir_ / "state";
  WriteBytes(blocker, 1);
  const fs::path path = blocker / "events.jsonl";
  EventLog log(path.string());
  EXPECT_FALSE(log.Append(Occluder("start", 1)));
  EXPECT_FALSE(log.Append(Occluder("end", 1)));
  EXPECT_EQ(log.pending(), 2u);
  fs::remove(blocker);
  EXPECT_TRUE(log.Append(CameraEvent("camera_lost", "x")));
  const std::vector<std::string> lines = ReadLines(path);
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(ParseOrFail(lines[2])["type"].text, "camera_lost");
}

TEST_F(EventLogTest, FollowsRotation) {
  const fs::path path = dir_ / "events.jsonl";
  EventLog log(path.string());
  EXPECT_TRUE(log.Append(Occluder("start", 1)));
  fs::rename(path, dir_ / "events.jsonl.1");  // logrotate without copytruncate
  EXPECT_TRUE(log.Append(Occluder("end", 1)));
  EXPECT_EQ(IdsOf(ReadLines(dir_ / "events.jsonl.1")), (std::vector<long>{1}));
  const std::vector<std::string> lines = ReadLines(path);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(ParseOrFail(lines[0])["type"].text, "end");
}

// ---------------------------------------------------------------------------
// MapStore
// ---------------------------------------------------------------------------

class MapStoreTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("outputs_maps"); }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path Write(const std::string& name, std::size_t bytes) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    WriteBytes(p, bytes);
    return p;
  }
  fs::path dir_;
};

TEST_F(MapStoreTest, MaxFilesDeletesOldestOwnOnly) {
  const fs::path foreign = Write("foreign.exr", 10);  // same directory, same extension, not ours
  MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
  for (int i = 0; i < 5; ++i) store.Add(Write("diff_" + std::to_string(i) + ".exr", 10).string());
  EXPECT_EQ(store.files(), 3);
  EXPECT_EQ(store.bytes(), 30);
  EXPECT_EQ(store.deleted(), 2);
  EXPECT_FALSE(fs::exists(dir_ / "diff_0.exr"));
  EXPECT_FALSE(fs::exists(dir_ / "diff_1.exr"));
  for (int i = 2; i < 5; ++i) EXPECT_TRUE(fs::exists(dir_ / ("diff_" + std::to_string(i) + ".exr")));
  EXPECT_TRUE(fs::exists(foreign));
  EXPECT_TRUE(fs::exists(dir_ / MapStore::kManifestName));
}

TEST_F(MapStoreTest, MaxBytesDeletesOldestAndKeepsNewest) {
  const fs::path foreign = Write("notes.txt", 5000);
  MapStore store(dir_.string(), {.max_files = 100, .max_bytes = 250});
  store.Add(Write("a/0.png", 100).string());  // subdirectories are fine
  store.Add(Write("a/1.png", 100).string());
  EXPECT_EQ(store.deleted(), 0);
  store.Add(Write("a/2.png", 100).string());
  EXPECT_EQ(store.files(), 2);
  EXPECT_EQ(store.bytes(), 200);
  EXPECT_FALSE(fs::exists(dir_ / "a/0.png"));
  // A single file over the budget: the older ones go, the newest stays.
  store.Add(Write("a/3.png", 400).string());
  EXPECT_EQ(store.files(), 1);
  EXPECT_TRUE(fs::exists(dir_ / "a/3.png"));
  EXPECT_EQ(store.deleted(), 3);
  EXPECT_TRUE(fs::exists(foreign));
}

TEST_F(MapStoreTest, SurvivesRestartViaManifest) {
  const fs::path foreign = Write("foreign.exr", 10);
  {
    MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
    for (int i = 0; i < 3; ++i) store.Add(Write(std::to_string(i) + " with space.exr", 10).string());
  }
  // A file the user removed by hand is simply forgotten.
  fs::remove(dir_ / "1 with space.exr");
  {
    MapStore store(dir_.string(), {.max_files = 3, .max_bytes = 1LL << 30});
    EXPECT_EQ(store.files(), 2);
    EXPECT_EQ(store.bytes(), 20);
    store.Add(Write("3 with space.exr", 10).string());
    store.Add(Write("4 with space.exr", 10).string());  // the oldest from the last run goes
    EXPECT_EQ(store.files(), 3);
    EXPECT_EQ(store.deleted(), 1);
    EXPECT_FALSE(fs::exists(dir_ / "0 with space.exr"));
    EXPECT_TRUE(fs::exists(dir_ / "2 with space.exr"));
  }
  // Tighter limits at the next start are applied at once.
  {
    MapStore store(dir_.string(), {.max_files = 1, .max_bytes = 1LL << 30});
    EXPECT_EQ(store.files(), 1);
    EXPECT_EQ(store.deleted(), 2);
    EXPECT_TRUE(fs::exists(dir_ / "4 with space.exr"));
  }
  EXPECT_TRUE(fs::exists(foreign));
}

TEST_F(MapStoreTest, NeverDeletesWhatItDoesNotKnow) {
  const fs::path outside_dir = testing::ScratchDir("outputs_maps_outside");
  const fs::path outside = outside_dir / "precious.exr";
  WriteBytes(outside, 10);
  const fs::path maps = dir_ / "maps";
  fs::create_directories(maps);
  WriteBytes(maps / "changed.exr", 10);
  WriteBytes(maps / "ours.exr", 10);
  // A hand-edited or corrupt manifest: paths escaping the directory, an
  // absolute path, garbage, and a file whose size no longer matches.
  {
    std::ofstream manifest(maps / MapStore::kManifestName);
    manifest << "# umbrad manifest v1\n"
             << "10 ../../" << outside_dir.filename().string() << "/precious.exr\n"
             << "10 " << outside.string() << "\n"
             << "garbage line\n"
             << "-5 x.exr\n"
             << "999 changed.exr\n"
             << "10 ours.exr\n";
  }
  fs::create_symlink(outside, maps / "link.exr");
  MapStore store(maps.string(), {.max_files = 1, .max_bytes = 1LL << 30});
  EXPECT_EQ(store.files(), 1);  // ours.exr only
  // Refused: outside the directory, the manifest itself, missing files, symlinks.
  store.Add(outside.string());
  store.Add((maps / MapStore::kManifestName).string());
  store.Add((maps / "missing.exr").string());
  store.Add((maps / "link.exr").string());
  EXPECT_EQ(store.files(), 1);
  WriteBytes(maps / "new.exr", 10);
  store.Add((maps / "new.exr").string());
  EXPECT_EQ(store.files(), 1);
  EXPECT_EQ(store.deleted(), 1);
  EXPECT_FALSE(fs::exists(maps / "ours.exr"));
  EXPECT_TRUE(fs::exists(outside));
  EXPECT_TRUE(fs::exists(maps / "changed.exr"));
  EXPECT_TRUE(fs::is_symlink(maps / "link.exr"));
  // The manifest was rewritten with only what is managed now.
  const std::string manifest = ReadText(maps / MapStore::kManifestName);
  EXPECT_NE(manifest.find("10 new.exr\n"), std::string::npos) << manifest;
  EXPECT_EQ(manifest.find("precious"), std::string::npos) << manifest;
  EXPECT_EQ(manifest.find("changed"), std::string::npos) << manifest;
  fs::remove_all(outside_dir);
}

TEST_F(MapStoreTest, BadOptionsThrow) {
  EXPECT_THROW(MapStore(dir_.string(), {.max_files = 0, .max_bytes = 1}), std::invalid_argument);
  EXPECT_THROW(MapStore(dir_.string(), {.max_files = 1, .max_bytes = -1}), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// HookRunner
// ---------------------------------------------------------------------------

class HookTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("outputs_hooks"); }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(HookTest, PassesEventFieldsInEnvironment) {
  const fs::path out = dir_ / "out.txt";
  const fs::path json = dir_ / "event.json";
  HookRunner hooks;
  DaemonEvent e = Occluder("start", 42);
  // The test chooses to call a shell; the runner execs argv as given.
  hooks.Run({"/bin/sh", "-c", "echo \"$UMBRA_EVENT_TYPE $UMBRA_AZIMUTH_DEG\" > '" + out.string() + "'"}, e);
  hooks.Run({"sh", "-c",
             "printf '%s' \"$UMBRA_EVENT_JSON\" > '" + json.string() + "'; "
             "[ \"$UMBRA_EVENT_ID|$UMBRA_CAMERA|$UMBRA_FRAME|$UMBRA_SIGN|$UMBRA_SCORE|$UMBRA_TIME|$UMBRA_DURATION_S\" = "
             "'42|porch|1234|blocked|7.5|2026-06-01T12:00:00.100Z|' ] || exit 9"},
            e);
  hooks.WaitIdle(10);
  EXPECT_EQ(ReadText(out), "start 12.5\n");
  EXPECT_EQ(ParseOrFail(ReadText(json))["id"].number, 42);
  const HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.started, 2);
  EXPECT_EQ(stats.nonzero_exit, 0) << "environment differs from the event";
  EXPECT_EQ(stats.failed_to_start, 0);
}

TEST_F(HookTest, ArgumentsAreNotShellParsed) {
  const fs::path out = dir_ / "args.txt";
  HookRunner hooks;
  // One argv element with spaces and shell metacharacters reaches the program intact.
  hooks.Run({"/bin/sh", "-c", "printf '%s\\n' \"$1\" > '" + out.string() + "'", "sh", "a b; $(echo no) `x` *"},
            CameraEvent("camera_found", "back"));
  hooks.WaitIdle(10);
  EXPECT_EQ(ReadText(out), "a b; $(echo no) `x` *\n");
}

TEST_F(HookTest, NonOccluderEventLeavesOccluderVariablesEmpty) {
  const fs::path out = dir_ / "lost.txt";
  ::setenv("UMBRA_AZIMUTH_DEG", "stale", 1);  // the daemon's own value never leaks through
  HookRunner hooks;
  hooks.Run({"/bin/sh", "-c",
             "echo \"[$UMBRA_EVENT_TYPE][$UMBRA_AZIMUTH_DEG][$UMBRA_EVENT_ID][$UMBRA_MESSAGE]\" > '" + out.string() +
                 "'"},
            CameraEvent("camera_lost", "ENODEV"));
  hooks.WaitIdle(10);
  ::unsetenv("UMBRA_AZIMUTH_DEG");
  EXPECT_EQ(ReadText(out), "[camera_lost][][][ENODEV]\n");
}

TEST_F(HookTest, StdinIsDevNull) {
  const fs::path out = dir_ / "stdin.txt";
  HookRunner hooks({.timeout_s = 5, .max_running = 4});
  hooks.Run({"/bin/sh", "-c", "cat > '" + out.string() + "'; echo done >> '" + out.string() + "'"},
            Occluder("end", 1));
  hooks.WaitIdle(5);
  EXPECT_EQ(ReadText(out), "done\n");
  EXPECT_EQ(hooks.stats().timed_out, 0);
}

TEST_F(HookTest, RunReturnsAtOnce) {
  HookRunner hooks({.timeout_s = 1, .max_running = 4});
  const Clock::time_point start = Clock::now();
  hooks.Run({"sleep", "5"}, Occluder("start", 1));
  const double elapsed = Seconds(start);
  std::printf("Run() of a 5 s hook returned after %.2f ms\n", 1000 * elapsed);
  EXPECT_LT(elapsed, 0.5);
  EXPECT_EQ(hooks.running(), 1);
  EXPECT_EQ(hooks.stats().started, 1);
}

TEST_F(HookTest, TimeoutKillsHook) {
  HookRunner hooks({.timeout_s = 0.2, .max_running = 4});
  const Clock::time_point start = Clock::now();
  hooks.Run({"sleep", "100"}, Occluder("start", 1));
  hooks.WaitIdle(10);
  const double elapsed = Seconds(start);
  EXPECT_EQ(hooks.running(), 0);
  EXPECT_GE(elapsed, 0.15);
  EXPECT_LT(elapsed, 2.0);
  const HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.timed_out, 1);
  EXPECT_EQ(stats.nonzero_exit, 0);  // counted once, as timed out
}

TEST_F(HookTest, TimeoutEscalatesToSigkillAndReachesGrandchildren) {
  const fs::path pid_file = dir_ / "pid";
  HookRunner hooks({.timeout_s = 0.2, .max_running = 4});
  const Clock::time_point start = Clock::now();
  // The shell and its background child ignore SIGTERM; only SIGKILL to the
  // process group ends both.
  hooks.Run({"/bin/sh", "-c", "trap '' TERM; sleep 100 & echo $! > '" + pid_file.string() + "'; wait; sleep 100"},
            Occluder("start", 1));
  hooks.WaitIdle(10);
  const double elapsed = Seconds(start);
  EXPECT_EQ(hooks.running(), 0);
  EXPECT_GE(elapsed, 2.0);  // SIGTERM at 0.2 s ignored, SIGKILL 2 s later
  EXPECT_LT(elapsed, 5.0);
  EXPECT_EQ(hooks.stats().timed_out, 1);
  long grandchild = 0;
  std::ifstream(pid_file) >> grandchild;
  ASSERT_GT(grandchild, 0);
  // Gone, or a zombie waiting for a reaper that is not us.
  bool alive = false;
  for (int i = 0; i < 50; ++i) {
    std::ifstream stat("/proc/" + std::to_string(grandchild) + "/stat");
    std::string pid, comm, state;
    alive = static_cast<bool>(stat >> pid >> comm >> state) && state != "Z";
    if (!alive) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_FALSE(alive) << "grandchild " << grandchild << " survived the timeout";
}

TEST_F(HookTest, MissingProgramFailsToStartWithoutThrowing) {
  HookRunner hooks;
  EXPECT_NO_THROW(hooks.Run({"/nonexistent/umbra-hook"}, Occluder("start", 1)));
  EXPECT_NO_THROW(hooks.Run({"umbra-no-such-program-in-path"}, Occluder("start", 1)));
  EXPECT_NO_THROW(hooks.Run({}, Occluder("start", 1)));
  const HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.failed_to_start, 3);
  EXPECT_EQ(stats.started, 0);
  EXPECT_EQ(hooks.running(), 0);
}

TEST_F(HookTest, NonzeroExitIsCounted) {
  HookRunner hooks;
  hooks.Run({"/bin/sh", "-c", "exit 3"}, Occluder("end", 1));
  hooks.Run({"/bin/sh", "-c", "kill -9 $$"}, Occluder("end", 1));
  hooks.Run({"true"}, Occluder("end", 1));
  hooks.WaitIdle(10);
  EXPECT_EQ(hooks.stats().nonzero_exit, 2);
  EXPECT_EQ(hooks.stats().started, 3);
}

TEST_F(HookTest, ExcessRunsAreDropped) {
  HookRunner hooks({.timeout_s = 0.3, .max_running = 2});
  for (int i = 0; i < 5; ++i) hooks.Run({"sleep", "10"}, Occluder("update", i));
  EXPECT_EQ(hooks.running(), 2);
  HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.started, 2);
  EXPECT_EQ(stats.dropped, 3);
  hooks.WaitIdle(10);
  hooks.Run({"true"}, Occluder("update", 9));  // room again
  hooks.WaitIdle(10);
  stats = hooks.stats();
  EXPECT_EQ(stats.started, 3);
  EXPECT_EQ(stats.timed_out, 2);
}

TEST_F(HookTest, DestructorKillsHooksAfterTimeout) {
  Clock::time_point start;
  {
    HookRunner hooks({.timeout_s = 0.3, .max_running = 4});
    hooks.Run({"/bin/sh", "-c", "trap '' TERM; sleep 100"}, Occluder("update", 1));
    start = Clock::now();
  }
  // Waited the 0.3 s timeout (SIGTERM ignored), then SIGKILL: no 2 s grace at shutdown.
  const double elapsed = Seconds(start);
  EXPECT_GE(elapsed, 0.25);
  EXPECT_LT(elapsed, 2.0);
}

TEST(HookOptions, BadOptionsThrow) {
  EXPECT_THROW(HookRunner({.timeout_s = 0, .max_running = 1}), std::invalid_argument);
  EXPECT_THROW(HookRunner({.timeout_s = 1, .max_running = 0}), std::invalid_argument);
}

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

TEST(RateLimitedLog, OneLinePerIntervalPerKeyWithSuppressedCount) {
  RateLimitedLog rate(0.3);
  long suppressed = -1;
  EXPECT_TRUE(rate.ShouldLog("a", &suppressed));
  EXPECT_EQ(suppressed, 0);
  EXPECT_FALSE(rate.ShouldLog("a", &suppressed));
  EXPECT_FALSE(rate.ShouldLog("a", &suppressed));
  EXPECT_TRUE(rate.ShouldLog("b", &suppressed));  // keys are independent
  EXPECT_EQ(suppressed, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(350));
  EXPECT_TRUE(rate.ShouldLog("a", &suppressed));
  EXPECT_EQ(suppressed, 2);
  EXPECT_FALSE(rate.ShouldLog("a", nullptr));
}

}  // namespace
}  // namespace umbra
