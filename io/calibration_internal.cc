#include "io/calibration_internal.h"

#include <filesystem>
#include <stdexcept>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>

#include "io/atomic_file.h"
#include "io/image_codec.h"
#include "io/image_header.h"

namespace umbra::calibration_internal {

namespace fs = std::filesystem;

std::string Join(const std::vector<std::string>& items, const std::string& separator) {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : separator) + s;
  return out;
}

// Rotation about +Z by `radians` (counter-clockwise seen from above).
Eigen::Matrix3d RotationZ(double radians) { return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

// Grey image as float in [0, 1] (full precision of 8- and 16-bit inputs).
cv::Mat GreyFloat(const cv::Mat& image, const std::string& source) {
  double full_scale = 0;
  if (image.depth() == CV_8U) {
    full_scale = 255.0;
  } else if (image.depth() == CV_16U) {
    full_scale = 65535.0;
  } else {
    throw std::runtime_error(source + ": unsupported pixel depth (8- or 16-bit images only)");
  }
  cv::Mat grey;
  if (image.channels() == 1) {
    grey = image;
  } else if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  } else {
    throw std::runtime_error(source + ": unsupported channel count " + std::to_string(image.channels()));
  }
  cv::Mat out;
  grey.convertTo(out, CV_32F, 1.0 / full_scale);
  return out;
}

cv::Mat ToBgr8(const cv::Mat& image) {
  cv::Mat eight;
  if (image.depth() == CV_16U)
    image.convertTo(eight, CV_8U, 1.0 / 257.0);
  else if (image.depth() == CV_32F)
    image.convertTo(eight, CV_8U, 255.0);
  else
    eight = image;
  cv::Mat bgr;
  if (eight.channels() == 1)
    cv::cvtColor(eight, bgr, cv::COLOR_GRAY2BGR);
  else if (eight.channels() == 4)
    cv::cvtColor(eight, bgr, cv::COLOR_BGRA2BGR);
  else
    bgr = eight.clone();
  return bgr;
}

void WritePngAtomically(const std::string& path, const cv::Mat& image) {
  const std::vector<std::uint8_t> bytes = EncodePng(image, path);
  WriteFileAtomically(path, bytes.data(), bytes.size());
}

cv::Mat ReadImage(const std::string& path) {
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": no such file");
  return DecodeImageFile(path, ImageColour::kUnchanged, "image");
}

cv::Mat CameraMatrix(const CameraModel& c) {
  return (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
}

cv::Mat DistortionVector(const CameraModel& c) {
  if (c.distortion.empty()) return cv::Mat::zeros(1, 4, CV_64F);
  cv::Mat d(1, static_cast<int>(c.distortion.size()), CV_64F);
  for (size_t k = 0; k < c.distortion.size(); ++k) d.at<double>(0, static_cast<int>(k)) = c.distortion[k];
  return d;
}

std::string Num(double v) { return fmt::format("{:.10g}", v == 0 ? 0.0 : v); }

std::string NumList(const std::vector<double>& v) {
  std::vector<std::string> items;
  for (double x : v) items.push_back(Num(x));
  return "[" + Join(items, ", ") + "]";
}

int FindObject(const Scene& scene, const std::string& name) {
  std::vector<std::string> names;
  std::vector<int> meshes;
  for (size_t i = 0; i < scene.surfaces.size(); ++i) {
    names.push_back("'" + scene.surfaces[i].name + "'");
    if (scene.surfaces[i].positions.size() > 4) meshes.push_back(static_cast<int>(i));
  }
  if (name.empty()) {
    if (meshes.size() == 1) return meshes[0];
    throw std::invalid_argument(fmt::format("{}: name the object to align (surfaces: {})", scene.source, Join(names, ", ")));
  }
  for (size_t i = 0; i < scene.surfaces.size(); ++i)
    if (scene.surfaces[i].name == name) return static_cast<int>(i);
  throw std::invalid_argument(
      fmt::format("{}: no surface named '{}' (surfaces: {})", scene.source, name, Join(names, ", ")));
}

}  // namespace umbra::calibration_internal
