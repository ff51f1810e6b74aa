#include "tests/fuzz/fuzz_input.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace umbra::fuzz {
namespace {

namespace fs = std::filesystem;

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  if (!out.good()) {
    std::fprintf(stderr, "fuzz harness: cannot write %s\n", path.c_str());
    std::abort();
  }
}

}  // namespace

const std::string& InputDir() {
  static const std::string dir = [] {
    // tmpfs when there is one: the input is rewritten for every execution.
    std::string base = "/dev/shm";
    std::error_code ec;
    if (!fs::is_directory(base, ec)) {
      const char* tmp = std::getenv("TMPDIR");
      base = tmp && *tmp ? tmp : "/tmp";
    }
    const std::string path = base + "/umbra-fuzz-" + std::to_string(getpid());
    fs::create_directories(path, ec);
    if (ec) {
      std::fprintf(stderr, "fuzz harness: cannot create %s: %s\n", path.c_str(), ec.message().c_str());
      std::abort();
    }
    // The directory goes with the process (libFuzzer exits through exit() on success and on findings).
    static const std::string to_remove = path;
    std::atexit([] {
      std::error_code ignored;
      fs::remove_all(to_remove, ignored);
    });
    return path;
  }();
  return dir;
}

std::string WriteInput(const std::uint8_t* data, std::size_t size, const std::string& name) {
  const std::string path = InputDir() + "/" + name;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f || (size && std::fwrite(data, 1, size, f) != size) || std::fclose(f) != 0) {
    std::fprintf(stderr, "fuzz harness: cannot write %s\n", path.c_str());
    std::abort();
  }
  return path;
}

void WriteSideFiles() {
  static bool done = false;
  if (done) return;
  done = true;
  const std::string& dir = InputDir();
  WriteText(dir + "/tri.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n");
  WriteText(dir + "/tri.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n0.1 0 0\n0 0.1 0\n3 0 1 2\n");
  cv::imwrite(dir + "/tex.png", cv::Mat(2, 2, CV_8UC1, cv::Scalar(128)));
  cv::imwrite(dir + "/mask.png", cv::Mat(4, 4, CV_8UC1, cv::Scalar(255)));
  cv::imwrite(dir + "/frame.png", cv::Mat(8, 8, CV_8UC1, cv::Scalar(100)));
}

}  // namespace umbra::fuzz
