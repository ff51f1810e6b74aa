#include "daemon/pipeline/detect.h"

#include <utility>

namespace umbra {

DetectStage::DetectStage(const Model& model, DetectionOptions options)
    : grid_(model.transport.grid), kept_texels_(model.transport.kept_texels), options_(std::move(options)) {}

std::vector<Blob> DetectStage::Detect(const Eigen::VectorXd& value, const Eigen::VectorXd& variance) const {
  return DetectBlobs(grid_, kept_texels_, value, variance, options_);
}

}  // namespace umbra
