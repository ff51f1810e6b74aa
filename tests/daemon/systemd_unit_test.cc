// The installed systemd unit: `systemd-analyze verify` passes and
// `systemd-analyze security` rates it at most 1.5 on an instance of
// umbrad@.service as `cmake --install` put it
// (scripts/setup.sh installs). Without an installation the test skips
// locally and fails under CI, like a missing asset.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {
namespace fs = std::filesystem;

std::string RunShell(const std::string& command, int* status) {
  std::string out;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) {
    *status = -1;
    return out;
  }
  char buffer[512];
  while (std::fgets(buffer, sizeof buffer, pipe)) out += buffer;
  *status = pclose(pipe);
  return out;
}

TEST(SystemdUnit, InstalledUnitVerifies) {
  const fs::path unit = fs::path(UMBRA_INSTALL_PREFIX) / "lib/systemd/system/umbrad@.service";
  if (!fs::exists(unit)) {
    const std::string why = unit.string() + " is not installed: run `bash scripts/setup.sh` (cmake --install build)";
    if (std::getenv("CI")) FAIL() << why;
    GTEST_SKIP() << why;
  }
  int status = 0;
  const std::string where = RunShell("command -v systemd-analyze", &status);
  ASSERT_EQ(status, 0) << "systemd-analyze is missing (Debian package systemd); scripts/setup.sh installs it";
  // A template verifies as an instance.
  const fs::path dir = testing::ScratchDir("systemd_unit");
  fs::copy_file(unit, dir / "umbrad@demo.service");
  const std::string out = RunShell("systemd-analyze verify " + (dir / "umbrad@demo.service").string(), &status);
  EXPECT_EQ(status, 0) << out;
  EXPECT_EQ(out.find("umbrad@demo.service"), std::string::npos) << "systemd-analyze complains:\n" << out;
  // The unit names the installed binary, which exists.
  std::ifstream in(unit);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_NE(text.str().find("ExecStart=" UMBRA_INSTALL_PREFIX "/bin/umbrad --config"), std::string::npos) << text.str();
  EXPECT_TRUE(fs::exists(fs::path(UMBRA_INSTALL_PREFIX) / "bin/umbrad"));
  EXPECT_NE(text.str().find("Type=notify"), std::string::npos);
  EXPECT_NE(text.str().find("WatchdogSec="), std::string::npos);
  // The hardening holds: systemd's own exposure score at most 1.5 (--threshold is in tenths).
  const std::string security =
      RunShell("systemd-analyze security --offline=true --threshold=15 " + (dir / "umbrad@demo.service").string(), &status);
  EXPECT_EQ(status, 0) << "exposure above 1.5:\n" << security;
  EXPECT_NE(security.find("Overall exposure level"), std::string::npos) << security;
}

}  // namespace
}  // namespace umbra
