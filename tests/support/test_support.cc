#include "tests/support/test_support.h"

#include <cstdlib>
#include <fstream>
#include <iterator>
#include <random>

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
