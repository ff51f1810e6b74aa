// Helpers shared by the tests: where the source tree and the converted assets
// are, and scratch directories.
#pragma once

#include <filesystem>
#include <string>

namespace umbra::testing {

// The source tree (UMBRA_SOURCE_DIR set by ctest, else the compiled-in path).
std::filesystem::path SourceDir();
// An asset made by scripts/setup.sh (e.g. "bunny.ply", "hdri/park.exr") under
// SourceDir()/assets. If it is missing: with CI set, the test fails loudly
// (ADD_FAILURE naming the file and the set-up command); otherwise it returns
// an empty path and the caller should GTEST_SKIP() with the returned reason.
std::filesystem::path AssetPath(const std::string& relative, std::string* skip_reason);
// A file's whole contents (binary-safe); "" if it cannot be read.
std::string ReadText(const std::filesystem::path& path);
// A fresh empty directory under the system temp dir, removed by the caller if wanted.
std::filesystem::path ScratchDir(const std::string& name);
// How many times slower than a normal build this one runs (UMBRA_TEST_TIME_SCALE,
// which ctest sets to the build's UMBRA_TEST_TIMEOUT_FACTOR: 4 under the
// sanitizers; 1 if unset). Tests scale what they wait for by it (a process's
// exit, a condition), never what they check.
double TimeScale();
// A child process the test started (umbrad, a broker, a server): if it is
// still running when the test ends (a failed ASSERT returned before the
// test stopped it), it gets SIGKILL and is reaped then, so that it cannot
// loop on for the rest of the run holding a core.
void KillAtTestEnd(int pid);
// The demo scene's model that ctest's demo_model fixture built
// (UMBRA_TEST_DEMO_MODEL), read by several test programs and written by none;
// empty if unset or missing, and the test then builds its own.
std::filesystem::path PrebuiltDemoModel();

}  // namespace umbra::testing

// Use in a TEST body: resolves an asset or skips (locally) / fails (CI).
#define UMBRA_REQUIRE_ASSET(var, relative)                                   \
  std::filesystem::path var;                                                 \
  {                                                                          \
    std::string umbra_skip_reason_;                                          \
    var = ::umbra::testing::AssetPath(relative, &umbra_skip_reason_);        \
    if (var.empty()) {                                                       \
      if (umbra_skip_reason_.empty()) return;                                \
      GTEST_SKIP() << umbra_skip_reason_;                                    \
    }                                                                        \
  }
