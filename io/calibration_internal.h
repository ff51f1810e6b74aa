// Helpers shared by the files behind io/calibration.h (chessboard.cc,
// calibration.cc, alignment.cc, scene_edit.cc); not part of io's interface.
// Thread-compatible.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "estimator/scene.h"

namespace umbra::calibration_internal {

std::string Join(const std::vector<std::string>& items, const std::string& separator);

// Rotation about +Z by `radians` (counter-clockwise seen from above).
Eigen::Matrix3d RotationZ(double radians);

// Grey image as CV_32F in [0, 1] (full precision of 8- and 16-bit inputs;
// BGR and BGRA converted). Throws std::runtime_error naming `source` for
// another depth or channel count.
cv::Mat GreyFloat(const cv::Mat& image, const std::string& source);

// An 8-bit BGR copy of an 8/16-bit or float ([0, 1]) image, for overlays.
cv::Mat ToBgr8(const cv::Mat& image);

// PNG, atomic (PATH.tmp + rename); throws std::runtime_error naming the path.
void WritePngAtomically(const std::string& path, const cv::Mat& image);

// The image as stored (cv::IMREAD_UNCHANGED); throws std::runtime_error naming the path.
cv::Mat ReadImage(const std::string& path);

// OpenCV's K (3x3 CV_64F) and distortion row (zeros k1 k2 p1 p2 when the camera has none).
cv::Mat CameraMatrix(const CameraModel& c);
cv::Mat DistortionVector(const CameraModel& c);

// Numbers as written into YAML files: "%.10g", negative zero as 0; lists as "[a, b, ...]".
std::string Num(double v);
std::string NumList(const std::vector<double>& v);

// Index into scene.surfaces of the surface named `name`, or of the scene's
// only mesh surface when `name` is empty. Throws std::invalid_argument
// naming the scene file and listing the surfaces otherwise.
int FindObject(const Scene& scene, const std::string& name);

}  // namespace umbra::calibration_internal
