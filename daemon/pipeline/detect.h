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
  // Moves a blob's centre to where a finer map puts it: the |z| x solid
  // angle weighted centroid (as DetectBlobs) of the texels of value /
  // sqrt(variance) with the blob's sign, within radius_deg of its centre and
  // at least half the largest |z| there; unchanged if that largest |z| is
  // below min_z. For a coarse-scale blob: the coarse map finds a large faint
  // change, the fine map says where it is (the coarse centroid leans away
  // from the horizon, where the map is least determined).
  void Localise(Blob* blob, const Eigen::VectorXd& value, const Eigen::VectorXd& variance, double radius_deg,
                double min_z) const;
  // The blobs of `found` that another map (value, variance) confirms: it has
  // a texel of the blob's sign at |z| >= threshold_z within within_deg of the
  // blob's centre. The pipeline keeps a blob of a gain-compensated map only
  // if the map without the compensation confirms it. The frame's gain g0
  // (the image's median ratio, gain.h) cannot tell a global gain from a
  // large occluder that dims most pixels alike (a 30 x 45 deg occluder on
  // the horizon: g0 = 0.959): compensating g0 then shows the light the
  // occluder did not block as "revealed" (at the sun, the brightest texels),
  // and not compensating a real gain change shows the whole sky changed. A
  // change of the scene is in both.
  std::vector<Blob> Confirmed(std::vector<Blob> found, const Eigen::VectorXd& value, const Eigen::VectorXd& variance,
                              double threshold_z, double within_deg) const;

 private:
  EnvGrid grid_;
  std::vector<int> kept_texels_;
  DetectionOptions options_;
  double bonferroni_z_;  // DetectBlobs' own threshold at options_.false_alarm
};

// fine's blobs, then those of coarse that no fine blob of the same sign is
// within within_deg of (one change, one blob: the fine one, which localises
// better).
std::vector<Blob> MergeScales(std::vector<Blob> fine, const std::vector<Blob>& coarse, double within_deg);

}  // namespace umbra
