#include "tests/support/test_support.h"

#include <signal.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <mutex>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace umbra::testing {

std::filesystem::path SourceDir() {
  if (const char* dir = std::getenv("UMBRA_SOURCE_DIR")) return dir;
  return std::filesystem::path(__FILE__).parent_path().parent_path().parent_path();
}

std::filesystem::path AssetPath(const std::string& relative, std::string* skip_reason) {
  const std::filesystem::path path = SourceDir() / "assets" / relative;
  if (std::filesystem::exists(path)) return path;
  const char* ci = std::getenv("CI");
  if (ci && *ci) {
    ADD_FAILURE() << "asset " << path << " is missing and CI is set: run scripts/setup.sh first";
    skip_reason->clear();
  } else {
    *skip_reason = "skipped: asset " + path.string() + " missing (run scripts/setup.sh)";
  }
  return {};
}

namespace {

std::mutex children_mutex;
std::vector<int> children;  // started by the running test, maybe reaped since

// waitpid only ever reports this process's own children, so a pid that was
// reaped (and perhaps reused by someone else) is never signalled.
class ChildReaper : public ::testing::EmptyTestEventListener {
  void OnTestEnd(const ::testing::TestInfo& test) override {
    std::lock_guard<std::mutex> lock(children_mutex);
    for (const int pid : children) {
      int status = 0;
      if (waitpid(pid, &status, WNOHANG) != 0) continue;  // exited and reaped now, or not ours any more
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      std::fprintf(stderr, "[test support] %s.%s left child %d running: killed\n", test.test_suite_name(),
                   test.name(), pid);
    }
    children.clear();
  }
};

const bool reaper_installed = [] {
  ::testing::UnitTest::GetInstance()->listeners().Append(new ChildReaper);
  return true;
}();

}  // namespace

void KillAtTestEnd(int pid) {
  if (pid <= 0) return;
  std::lock_guard<std::mutex> lock(children_mutex);
  children.push_back(pid);
}

double TimeScale() {
  const char* s = std::getenv("UMBRA_TEST_TIME_SCALE");
  if (!s || !*s) return 1;
  char* end = nullptr;
  const double v = std::strtod(s, &end);
  return (end && *end == '\0' && v >= 1 && v <= 100) ? v : 1;
}

std::filesystem::path PrebuiltDemoModel() {
  const char* p = std::getenv("UMBRA_TEST_DEMO_MODEL");
  if (!p || !*p || !std::filesystem::is_regular_file(p)) return {};
  return p;
}

std::string ReadText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

std::filesystem::path ScratchDir(const std::string& name) {
  std::random_device rd;
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("umbra_test_" + name + "_" + std::to_string(rd()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace umbra::testing
