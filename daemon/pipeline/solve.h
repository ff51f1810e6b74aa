// Stage 4 of the per-frame walk (daemon/pipeline.h): the differential map
// dx = B^-1 A^T (y - g y_ref) with the prefactored model (estimator/model.h
// SolveDifferential), pixels unusable in this frame removed exactly.
//
// Pixels the reference cannot use (saturated or invalid in it) are removed
// from the model once, by refactoring B - A_bad^T A_bad (about 0.1 s; Fold),
// instead of by a Woodbury update in every frame (about 2 N^2 k per frame);
// Restore puts the unmodified systems back. Not thread-safe; the stage
// modifies the Model it is given (its systems), which must outlive it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "estimator/model.h"

namespace umbra {

struct SolveOutcome {
  bool ok = false;
  std::string failure;   // !ok: why (the solver's message, or "non-finite map")
  int excluded_pixels = 0;
  double solve_ms = 0;   // SolveDifferential alone, milliseconds
  Eigen::VectorXd luminance;  // ok: dx as luminance at kept texels (Rec. 709 of 3 channels)
};

class SolveStage {
 public:
  // camera_name: for log lines. model: the pipeline's (modified by Fold / Restore).
  SolveStage(Model* model, std::string camera_name);
  // Removes the pixels with ref_valid 0 from the model (after Restore). On a
  // factorisation failure the full model stays (logged): the pixels are then
  // excluded frame by frame.
  void Fold(const std::vector<std::uint8_t>& ref_valid);
  void Restore();
  // Per kept pixel: 1 = removed from the model (empty when nothing is folded).
  const std::vector<std::uint8_t>& folded() const { return folded_; }
  // y, reference: [kept_pixels x C]; *valid: this frame's usable pixels
  // (already combined with the reference's), on return also 1 at folded
  // pixels (they are out of the model); gain: the factor on the reference.
  SolveOutcome Solve(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                     std::vector<std::uint8_t>* valid) const;

 private:
  Model* model_;
  std::string camera_name_;
  std::vector<std::uint8_t> folded_;
  std::vector<ChannelSystem> original_systems_;  // the unmodified systems while a reduced one is in use
};

}  // namespace umbra
