// libumbra_cv_codecs.so: OpenCV's imgcodecs and videoio behind the table of
// io/cv_plugin.h, for the loader in io/cv_plugin.cc. Nothing else of umbra
// links these two libraries.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "io/cv_plugin.h"

namespace umbra {
namespace {

cv::Mat Imread(const std::string& path, int flags, std::string* error) {
  try {
    return cv::imread(path, flags);
  } catch (const cv::Exception& e) {
    *error = e.what();
    return cv::Mat();
  }
}

cv::Mat Imdecode(const std::vector<std::uint8_t>& bytes, int flags, std::string* error) {
  try {
    return cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<std::uint8_t*>(bytes.data())),
                        flags);
  } catch (const cv::Exception& e) {
    *error = e.what();
    return cv::Mat();
  }
}

class CvVideoStream final : public VideoStream {
 public:
  bool Open(const std::string& source, int api, const std::vector<int>& params) override {
    try {
      return capture_.open(source, api, params) && capture_.isOpened();
    } catch (const cv::Exception&) {
      return false;
    }
  }
  bool IsOpened() const override { return capture_.isOpened(); }
  bool Read(cv::Mat* frame) override {
    try {
      return capture_.read(*frame);
    } catch (const cv::Exception&) {
      return false;
    }
  }
  double Get(int property) const override { return capture_.get(property); }
  std::string BackendName() const override {
    try {
      return capture_.getBackendName();
    } catch (const cv::Exception&) {
      return "unknown";
    }
  }
  void Release() override { capture_.release(); }

 private:
  cv::VideoCapture capture_;
};

VideoStream* NewVideoStream() { return new CvVideoStream(); }

const CvPluginApi kApi = {kCvPluginApiVersion, &Imread, &Imdecode, &NewVideoStream};

}  // namespace
}  // namespace umbra

extern "C" __attribute__((visibility("default"))) const umbra::CvPluginApi* umbra_cv_plugin_api_v1() {
  return &umbra::kApi;
}
