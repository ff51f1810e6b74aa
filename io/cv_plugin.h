// OpenCV's imgcodecs and videoio, behind a module loaded on first use
// (libumbra_cv_codecs.so, io/cv_plugin_module.cc). umbra decodes PNG and
// JPEG itself (io/image_codec.h); this serves the rarer formats (PNM, BMP,
// TIFF) and video files and streams. Until one of those comes, a process
// never loads the two libraries and the ~230 they depend on.
//
// Where the module is looked for: $UMBRA_CV_PLUGIN (a path) when set; else,
// for a program inside the build tree, the build tree's module; else the
// installed one (LIBDIR/umbra/). A module that cannot be loaded gives a
// std::runtime_error saying which path and why, naming the file or stream
// that needed it. Thread-safe: the module is loaded once and stays loaded.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace umbra {

// cv::imread(path, flags) and cv::imdecode(bytes, flags) through the module.
// An empty Mat when OpenCV cannot decode it; std::runtime_error when the
// module is missing, or for OpenCV's own exceptions (message kept).
cv::Mat PluginImread(const std::string& path, int flags);
cv::Mat PluginImdecode(const std::vector<std::uint8_t>& bytes, int flags, const std::string& name);

// cv::VideoCapture through the module.
class VideoStream {
 public:
  virtual ~VideoStream() = default;
  // capture.open(source, api, params) && capture.isOpened().
  virtual bool Open(const std::string& source, int api, const std::vector<int>& params) = 0;
  virtual bool IsOpened() const = 0;
  virtual bool Read(cv::Mat* frame) = 0;
  virtual double Get(int property) const = 0;
  virtual std::string BackendName() const = 0;
  virtual void Release() = 0;
};
// Throws std::runtime_error if the module cannot be loaded (`what` names the
// file or stream in the message).
std::unique_ptr<VideoStream> NewVideoStream(const std::string& what);

// The path the module is (or would be) loaded from.
std::string CvPluginPath();
// True once the module has been loaded in this process (tests).
bool CvPluginLoaded();

// The module's entry point: one table of functions, by version.
struct CvPluginApi {
  int version;
  cv::Mat (*imread)(const std::string& path, int flags, std::string* error);
  cv::Mat (*imdecode)(const std::vector<std::uint8_t>& bytes, int flags, std::string* error);
  VideoStream* (*new_video_stream)();
};
constexpr int kCvPluginApiVersion = 1;
constexpr const char* kCvPluginEntry = "umbra_cv_plugin_api_v1";

}  // namespace umbra
