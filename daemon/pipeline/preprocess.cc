#include "daemon/pipeline/preprocess.h"

#include <algorithm>

#include <spdlog/fmt/fmt.h>

#include "estimator/conventions.h"
#include "io/image_io.h"
#include "io/model_images.h"

namespace umbra {

const Eigen::Vector3f& Rec709Weights() {
  static const Eigen::Vector3f weights = Eigen::Vector3d(kLuminanceR, kLuminanceG, kLuminanceB).cast<float>();
  return weights;
}

Eigen::VectorXf Luminance(const Eigen::MatrixXf& m) {
  if (m.cols() == 3) return m * Rec709Weights();
  return m.col(0);
}

bool Preprocessor::Prepare(const SourceFrame& frame, const Model& model, PreparedFrame* out,
                           std::string* why_invalid, bool check_timestamp) {
  auto invalid = [&](std::string why) {
    *why_invalid = std::move(why);
    return false;
  };
  if (frame.image.empty()) return invalid("empty image");
  if (check_timestamp && frame.timestamp_s == last_timestamp_s_)
    return invalid(fmt::format("repeated timestamp {:.6f} s", frame.timestamp_s));
  ModelFrame mf;
  try {
    mf = PrepareModelFrame(frame.image, frame.is_linear_float, model.camera, model.input,
                           model.transport.image_width, model.transport.image_height, frame.name);
  } catch (const std::exception& e) {
    return invalid(e.what());
  }
  std::vector<std::uint8_t> valid;
  Eigen::MatrixXf y = GatherKeptPixels(model.transport, mf, &valid);
  if (model.transport.channels == 1 && y.cols() == 3) y = Luminance(y);
  if (channels_ == 0) channels_ = static_cast<int>(y.cols());
  if (y.cols() != channels_)
    return invalid(fmt::format("{} channels, but the stream started with {}", y.cols(), channels_));
  long usable = 0;
  float peak = 0;
  for (Eigen::Index i = 0; i < y.rows(); ++i) {
    if (!valid[i]) continue;
    if (!y.row(i).allFinite()) {
      valid[i] = 0;
      continue;
    }
    ++usable;
    peak = std::max(peak, y.row(i).maxCoeff());
  }
  if (usable * 2 < y.rows())
    return invalid(fmt::format("only {:.0f}% of the model pixels are usable (saturated, non-finite or masked)",
                               100.0 * usable / std::max<Eigen::Index>(1, y.rows())));
  if (!(peak > 1e-6)) return invalid("all black");
  last_timestamp_s_ = frame.timestamp_s;
  out->y = std::move(y);
  out->valid = std::move(valid);
  return true;
}

}  // namespace umbra
