// Stage 6 of the per-frame walk (daemon/pipeline.h): z = value / sigma per
// kept texel, thresholded at the per-frame false-alarm probability
// (Bonferroni over the kept texels), grouped into same-sign blobs on the
// sphere (estimator/detector.h DetectBlobs), strongest first. Run on the
// filtered map (what is tracked) and on the single-frame map (reported for
// comparison). Const and thread-safe after construction.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "estimator/detector.h"
#include "estimator/model.h"

namespace umbra {

class DetectStage {
 public:
  // The grid and kept texels are copied from the model.
  DetectStage(const Model& model, DetectionOptions options);
  // value, variance: [kept_texels]. A size mismatch gives no blob.
  std::vector<Blob> Detect(const Eigen::VectorXd& value, const Eigen::VectorXd& variance) const;
  const DetectionOptions& options() const { return options_; }

 private:
  EnvGrid grid_;
  std::vector<int> kept_texels_;
  DetectionOptions options_;
};

}  // namespace umbra
