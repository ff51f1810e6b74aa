#include "daemon/pipeline/detect.h"

#include <cmath>
#include <utility>

namespace umbra {

DetectStage::DetectStage(const Model& model, DetectionOptions options)
    : grid_(model.transport.grid),
      kept_texels_(model.transport.kept_texels),
      options_(std::move(options)),
      bonferroni_z_(DetectionThreshold(static_cast<int>(kept_texels_.size()), options_.false_alarm)) {}

std::vector<Blob> DetectStage::Detect(const Eigen::VectorXd& value, const Eigen::VectorXd& variance,
                                      double threshold_z) const {
  // DetectBlobs thresholds at its Bonferroni z; scaling the variance by
  // (threshold / bonferroni)^2 moves that cut to |z| = threshold exactly, and
  // the blobs' z are scaled back. Centroids weigh |z| alike: unchanged.
  if (!(threshold_z > 0) || !std::isfinite(threshold_z) || !(bonferroni_z_ > 0) || !std::isfinite(bonferroni_z_))
    return DetectBlobs(grid_, kept_texels_, value, variance, options_);
  const double ratio = threshold_z / bonferroni_z_;
  std::vector<Blob> blobs = DetectBlobs(grid_, kept_texels_, value, variance * (ratio * ratio), options_);
  for (Blob& b : blobs) {
    b.score *= ratio;
    b.sum_z *= ratio;
  }
  return blobs;
}

}  // namespace umbra
