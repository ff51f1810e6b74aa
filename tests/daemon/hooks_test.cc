// umbrad's event hooks (daemon/outputs.h: HookRunner): no shell, the event
// in the environment, time-limited, never blocking.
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

TEST_F(HookTest, RunsBeyondTheLimitWaitTheirTurnAndAllRun) {
  // 8 on_start hooks with room for 4 at once: each leaves a file, none is lost.
  HookRunner hooks({.timeout_s = 10, .max_running = 4});
  for (int i = 0; i < 8; ++i)
    hooks.Run({"/bin/sh", "-c", "sleep 0.2; touch \"$0/hook_$UMBRA_EVENT_ID\"", dir_.string()},
              Occluder("start", i));
  EXPECT_EQ(hooks.running(), 4);
  EXPECT_EQ(hooks.queued(), 4);
  hooks.WaitIdle(20);
  const HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.started, 8);
  EXPECT_EQ(stats.queued, 4);
  EXPECT_EQ(stats.dropped, 0);
  EXPECT_EQ(stats.nonzero_exit, 0);
  for (int i = 0; i < 8; ++i) EXPECT_TRUE(fs::exists(dir_ / ("hook_" + std::to_string(i)))) << "hook " << i;
}

TEST_F(HookTest, QueueIsBoundedAndOverflowIsCounted) {
  HookRunner hooks({.timeout_s = 0.3, .max_running = 2, .max_queued = 1});
  for (int i = 0; i < 5; ++i) hooks.Run({"sleep", "10"}, Occluder("update", i));
  EXPECT_EQ(hooks.running(), 2);
  EXPECT_EQ(hooks.queued(), 1);
  HookRunner::Stats stats = hooks.stats();
  EXPECT_EQ(stats.started, 2);
  EXPECT_EQ(stats.dropped, 2);
  hooks.WaitIdle(10);  // the two time out, the queued one starts and times out too
  stats = hooks.stats();
  EXPECT_EQ(stats.started, 3);
  EXPECT_EQ(stats.timed_out, 3);
  hooks.Run({"true"}, Occluder("update", 9));  // room again
  hooks.WaitIdle(10);
  EXPECT_EQ(hooks.stats().started, 4);
  EXPECT_EQ(hooks.stats().dropped, 2);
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
  EXPECT_THROW(HookRunner({.timeout_s = 1, .max_running = 1, .max_queued = -1}), std::invalid_argument);
  EXPECT_THROW(HookRunner({.timeout_s = 1, .max_running = 0}), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
