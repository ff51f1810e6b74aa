// Runs the `umbra` command in-process for the CLI tests (they link umbra_app).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "cli/commands.h"

namespace umbra::testing {

// `umbra ARGS...`: its exit code and everything it printed (stderr, then stdout).
inline std::pair<int, std::string> UmbraCaptured(std::vector<std::string> args) {
  args.insert(args.begin(), "umbra");
  ::testing::internal::CaptureStderr();
  ::testing::internal::CaptureStdout();
  const int code = RunUmbra(args);
  std::string out = ::testing::internal::GetCapturedStderr();
  out += ::testing::internal::GetCapturedStdout();
  return {code, out};
}

}  // namespace umbra::testing
