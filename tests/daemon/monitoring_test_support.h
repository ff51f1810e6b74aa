// Helpers for the monitoring tests (mqtt_test, metrics_test): free ports,
// child processes (umbrad, mosquitto), the demo model, and a tool check that
// fails under CI and skips otherwise.
#pragma once

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "cli/commands.h"
#include "tests/support/test_support.h"

extern char** environ;

namespace umbra::testing {

// A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then closed).
inline int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  int port = -1;
  if (fd >= 0 && bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0)
    port = ntohs(addr.sin_port);
  if (fd >= 0) close(fd);
  return port;
}

// The absolute path of `program` in PATH (or /usr/sbin, where Debian puts mosquitto), or "".
inline std::string FindProgram(const std::string& program) {
  std::string path = std::getenv("PATH") ? std::getenv("PATH") : "";
  path += ":/usr/sbin:/usr/local/sbin";
  std::size_t start = 0;
  while (start <= path.size()) {
    const std::size_t end = std::min(path.find(':', start), path.size());
    const std::filesystem::path candidate = std::filesystem::path(path.substr(start, end - start)) / program;
    if (end > start && access(candidate.c_str(), X_OK) == 0) return candidate.string();
    start = end + 1;
  }
  return "";
}

// Starts argv (argv[0] an absolute path) with stdout+stderr into `log`; -1 on failure.
inline pid_t SpawnProcess(std::vector<std::string> args, const std::filesystem::path& log) {
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) return -1;
  KillAtTestEnd(pid);
  return pid;
}

// Waits for the process; its exit status, or -1 if it is still running after
// `seconds` (times TimeScale(): the sanitizer build runs slower).
inline int WaitExit(pid_t pid, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds * TimeScale());
  while (true) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (std::chrono::steady_clock::now() >= deadline) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

// SIGTERM, then SIGKILL after `seconds`; reaps the process.
inline void StopProcess(pid_t pid, double seconds = 10) {
  if (pid <= 0) return;
  kill(pid, SIGTERM);
  if (WaitExit(pid, seconds) == -1) {
    kill(pid, SIGKILL);
    WaitExit(pid, 5);
  }
}

// Polls `condition` until it holds or `seconds` (times TimeScale()) have passed.
inline bool WaitFor(const std::function<bool()>& condition, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds * TimeScale());
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return condition();
}

inline std::filesystem::path UmbradBinary() {
  const char* dir = std::getenv("UMBRA_BINARY_DIR");
  return std::filesystem::absolute(std::filesystem::path(dir ? dir : ".") / "daemon" / "umbrad");
}

inline std::filesystem::path DemoRecording(const std::string& name) { return SourceDir() / "recordings" / "demo" / name; }

// The demo model: ctest's demo_model fixture's, else built once per test program
// into a scratch directory; "" (with a failure recorded) if that fails.
inline std::filesystem::path DemoModel() {
  static const std::filesystem::path model = [] {
    if (std::filesystem::path prebuilt = PrebuiltDemoModel(); !prebuilt.empty()) return prebuilt;
    const std::filesystem::path out = ScratchDir("monitoring_model") / "demo.model";
    const int rc = RunUmbra({"umbra", "build", (SourceDir() / "scenes/demo/scene.yaml").string(), "-o", out.string(), "-q"});
    return rc == 0 ? out : std::filesystem::path();
  }();
  return model;
}

}  // namespace umbra::testing

// Resolves a program the test needs into `var`: with CI set a missing program is a
// failure (the test stops), otherwise the test is skipped with the reason.
#define UMBRA_REQUIRE_PROGRAM(var, program)                                                         \
  const std::string var = ::umbra::testing::FindProgram(program);                                   \
  if (var.empty()) {                                                                                \
    const char* umbra_ci_ = std::getenv("CI");                                                      \
    if (umbra_ci_ && *umbra_ci_) FAIL() << program << " is not installed and CI is set (scripts/setup.sh)"; \
    GTEST_SKIP() << program << " is not installed (scripts/setup.sh installs it)";                  \
  }
