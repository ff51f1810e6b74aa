// umbrad's event log (daemon/outputs.h): survives a full disk, an
// unwritable directory and rotation without losing or reordering lines;
// rate-limited warnings.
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
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "daemon/logging.h"

#include "tests/support/test_support.h"

namespace umbra {
namespace {

using namespace outputs_test;  // the shared helpers and fixtures' vocabulary
using testing::ReadText;

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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

// What the daemon's logger says while this object lives.
class CapturedLog {
 public:
  CapturedLog() : sink_(std::make_shared<spdlog::sinks::ostream_sink_mt>(text_)) { DaemonLogger()->sinks().push_back(sink_); }
  ~CapturedLog() {
    auto& sinks = DaemonLogger()->sinks();
    sinks.erase(std::remove(sinks.begin(), sinks.end(), sink_), sinks.end());
  }
  std::string text() const { return text_.str(); }

 private:
  std::ostringstream text_;
  std::shared_ptr<spdlog::sinks::ostream_sink_mt> sink_;
};

TEST_F(EventLogTest, LineBeyondTheQueueGoesToTheLoggerInFull) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "skipped: no /dev/full";
  const fs::path path = dir_ / "events.jsonl";
  fs::create_symlink("/dev/full", path);
  CapturedLog captured;
  EventLog log(path.string(), false, /*max_pending=*/2);
  for (long id = 101; id <= 104; ++id) EXPECT_FALSE(log.Append(Occluder("update", id)));
  EXPECT_EQ(log.dropped(), 2);
  const std::string text = captured.text();
  // Every dropped line, whole, even within the rate limit's interval.
  EXPECT_NE(text.find(EventToJson(Occluder("update", 101))), std::string::npos) << text;
  EXPECT_NE(text.find(EventToJson(Occluder("update", 102))), std::string::npos) << text;
  EXPECT_EQ(text.find(EventToJson(Occluder("update", 103))), std::string::npos) << text;
}

TEST_F(EventLogTest, DefaultQueueHoldsAHundredThousandLines) {
  EXPECT_GE(EventLog::kDefaultMaxPending, 100000u);
}

TEST_F(EventLogTest, TornLastLineIsTruncatedBeforeAppending) {
  const fs::path path = dir_ / "events.jsonl";
  const std::string good = EventToJson(Occluder("start", 1)) + "\n";
  const std::string torn = "{\"type\":\"update\",\"id\":1,\"cam";
  std::ofstream(path, std::ios::binary) << good << torn;
  CapturedLog captured;
  {
    EventLog log(path.string());
    EXPECT_EQ(log.torn_tails_dropped(), 1);
    EXPECT_TRUE(log.Append(Occluder("end", 1)));
  }
  EXPECT_EQ(ReadText(path), good + EventToJson(Occluder("end", 1)) + "\n");
  EXPECT_NE(captured.text().find(std::to_string(torn.size()) + " byte"), std::string::npos) << captured.text();
}

TEST_F(EventLogTest, TornOnlyLineIsTruncatedToEmpty) {
  const fs::path path = dir_ / "events.jsonl";
  std::ofstream(path, std::ios::binary) << "{\"type\":";
  {
    EventLog log(path.string());
    EXPECT_TRUE(log.Append(Occluder("start", 7)));
  }
  EXPECT_EQ(IdsOf(ReadLines(path)), (std::vector<long>{7}));
}

TEST_F(EventLogTest, IntactFileIsLeftAlone) {
  const fs::path path = dir_ / "events.jsonl";
  const std::string good = EventToJson(Occluder("start", 1)) + "\n";
  std::ofstream(path, std::ios::binary) << good;
  {
    EventLog log(path.string());
    EXPECT_EQ(log.torn_tails_dropped(), 0);
  }
  EXPECT_EQ(ReadText(path), good);
}

// A log edited by hand or damaged: ids and frames that are not whole numbers
// in [0, 2^53] are not ours. Converting 1e300 to long was undefined (UBSan's
// float-cast-overflow; x86 gave LONG_MIN, an open event with that id), and an
// id near LONG_MAX made the next run's ids overflow.
TEST_F(EventLogTest, HistorySkipsIdsAndFramesThatAreNotCounts) {
  const fs::path path = dir_ / "events.jsonl";
  auto with = [](const std::string& type, const std::string& id, const std::string& frame) {
    std::string line = EventToJson(Occluder(type, 1));
    line.replace(line.find("\"id\":1,"), 7, "\"id\":" + id + ",");
    line.replace(line.find("\"frame\":1234,"), 13, "\"frame\":" + frame + ",");
    return line + "\n";
  };
  std::ofstream(path, std::ios::binary) << with("start", "7", "12") << with("start", "1e300", "1")
                                        << with("start", "9.2e18", "1") << with("start", "2.5", "1")
                                        << with("start", "-3", "1") << with("start", "8", "1e300");
  const EventLogHistory history = ReadEventLogHistory(path.string(), "porch");
  EXPECT_EQ(history.last_id, 8);
  ASSERT_EQ(history.open.size(), 2u);
  EXPECT_EQ(history.open[0].id, 7);
  EXPECT_EQ(history.open[0].frame, 12);
  EXPECT_EQ(history.open[1].id, 8);
  EXPECT_EQ(history.open[1].frame, -1) << "a frame that is not a count is unknown";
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
