// Stage 6 of the per-frame walk (daemon/pipeline.h): z = value / sigma per
// kept texel, thresholded at the per-map threshold the calibration stage
// gives (calibrate.h; the Bonferroni threshold over the kept texels at the
// configured false-alarm rate until null maps say otherwise), grouped into same-sign blobs on the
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
  // value, variance: [kept_texels]; threshold_z > 0: |z| at which a texel is
  // significant. A size mismatch gives no blob. Blob scores are in z.
  std::vector<Blob> Detect(const Eigen::VectorXd& value, const Eigen::VectorXd& variance, double threshold_z) const;
  const DetectionOptions& options() const { return options_; }

 private:
  EnvGrid grid_;
  std::vector<int> kept_texels_;
  DetectionOptions options_;
  double bonferroni_z_;  // DetectBlobs' own threshold at options_.false_alarm
};

}  // namespace umbra
