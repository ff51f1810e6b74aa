// Stage 1 of the per-frame walk (daemon/pipeline.h): a source frame to the
// model's kept pixels. Linearises, undistorts and area-averages the image to
// the model image (io/image_io.h PrepareModelFrame), gathers the kept pixels
// (luminance when the model has one channel) and marks unusable ones
// (saturated, masked, non-finite). Frames that cannot be used at all (empty,
// undecodable, wrong size, a repeated timestamp, a channel count other than
// the stream's first, most pixels unusable, all black) are refused with a
// reason; nothing here throws for a bad frame. Not thread-safe (it remembers
// the last timestamp and the stream's channel count).
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "daemon/source.h"
#include "estimator/model.h"

namespace umbra {

// The Rec. 709 luminance weights (conventions.h) as float, the precision every stage applies them in.
const Eigen::Vector3f& Rec709Weights();
// [rows x C] -> [rows] Rec. 709 luminance (C = 1: the channel itself).
Eigen::VectorXf Luminance(const Eigen::MatrixXf& m);

// The kept pixels of one usable frame.
struct PreparedFrame {
  Eigen::MatrixXf y;                // [kept_pixels x C] linear values, C = 1 or 3
  std::vector<std::uint8_t> valid;  // [kept_pixels]: 0 = unusable in this frame
};

class Preprocessor {
 public:
  // True and *out filled for a usable frame; false and *why_invalid set otherwise.
  // check_timestamp false: the repeated-timestamp check is skipped (the
  // frame passed it when it was first prepared).
  bool Prepare(const SourceFrame& frame, const Model& model, PreparedFrame* out, std::string* why_invalid,
               bool check_timestamp = true);

 private:
  double last_timestamp_s_ = std::numeric_limits<double>::quiet_NaN();
  int channels_ = 0;  // of the stream (1 or 3), fixed by its first usable-sized frame
};

}  // namespace umbra
