#include "io/cv_plugin.h"

#include <dlfcn.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <stdexcept>

namespace umbra {
namespace {

namespace fs = std::filesystem;

// Set by io/CMakeLists.txt.
#ifndef UMBRA_CV_PLUGIN_BUILD_PATH
#error "UMBRA_CV_PLUGIN_BUILD_PATH must be defined (io/CMakeLists.txt)"
#endif

bool InsideBuildTree() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return false;
  const std::string build = UMBRA_BUILD_DIR "/";
  return exe.string().compare(0, build.size(), build) == 0;
}

struct Loaded {
  std::once_flag once;
  const CvPluginApi* api = nullptr;
  std::string error;  // why it did not load
};

Loaded& State() {
  static Loaded state;
  return state;
}

const CvPluginApi& Api(const std::string& what) {
  Loaded& s = State();
  std::call_once(s.once, [&s] {
    const std::string path = CvPluginPath();
    // Never closed: frames and streams decoded by it live on.
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
      const char* e = dlerror();
      s.error = "cannot load OpenCV's codec module '" + path + "': " + (e ? e : "unknown error");
      return;
    }
    using Entry = const CvPluginApi* (*)();
    auto entry = reinterpret_cast<Entry>(dlsym(handle, kCvPluginEntry));
    const CvPluginApi* api = entry ? entry() : nullptr;
    if (!api || api->version != kCvPluginApiVersion) {
      s.error = "'" + path + "' is not umbra's OpenCV codec module of this version (" + kCvPluginEntry + ")";
      return;
    }
    s.api = api;
  });
  if (!s.api)
    throw std::runtime_error(what + ": " + s.error +
                             " (PNG and JPEG need no module; set UMBRA_CV_PLUGIN to the module's path if it moved)");
  return *s.api;
}

}  // namespace

std::string CvPluginPath() {
  if (const char* env = std::getenv("UMBRA_CV_PLUGIN"); env && *env) return env;
  return InsideBuildTree() ? UMBRA_CV_PLUGIN_BUILD_PATH : UMBRA_CV_PLUGIN_INSTALL_PATH;
}

bool CvPluginLoaded() { return State().api != nullptr; }

cv::Mat PluginImread(const std::string& path, int flags) {
  std::string error;
  cv::Mat image = Api("'" + path + "'").imread(path, flags, &error);
  if (!error.empty()) throw std::runtime_error("'" + path + "': " + error);
  return image;
}

cv::Mat PluginImdecode(const std::vector<std::uint8_t>& bytes, int flags, const std::string& name) {
  std::string error;
  cv::Mat image = Api(name).imdecode(bytes, flags, &error);
  if (!error.empty()) throw std::runtime_error(name + ": " + error);
  return image;
}

std::unique_ptr<VideoStream> NewVideoStream(const std::string& what) {
  return std::unique_ptr<VideoStream>(Api(what).new_video_stream());
}

}  // namespace umbra
