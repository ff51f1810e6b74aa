// Stage 4 of the per-frame walk (daemon/pipeline.h): the differential map
// dx = B^-1 A^T (y - g y_ref) with the prefactored model (estimator/model.h
// SolveDifferential), pixels unusable in this frame removed exactly.
//
// Pixels the reference cannot use (saturated or invalid in it) are removed
// from the model once, by refactoring B - A_bad^T A_bad (about 0.1 s; Fold),
// instead of by a Woodbury update in every frame (about 2 N^2 k per frame);
// Restore adds them back (both in place: no copy of the systems is kept).
//
// Robustness (detection.robust): a pixel far outside its noise (hot pixel,
// firefly, glint) must not reach the map. clip (the default, O(pixels)):
// where |dy_i| > c sigma_i, dy_i is winsorised to within c sigma_i of the
// median of its kept 3x3 image neighbours - the Huber weight under the
// hypothesis that the pixel agrees with its neighbourhood, so an isolated
// outlier is cut while a shadow, smooth across pixels, passes unchanged.
// irls: estimator/robust.h RobustSolve (Huber at c) on each channel, about
// two more solves per pass (three times that with an RGB transport, whose
// channels are solved together). sigma_i: the luminance's Var(dy_i), for
// every channel. Not thread-safe; the stage
// modifies the Model it is given (its systems), which must outlive it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "daemon/config.h"
#include "estimator/model.h"

namespace umbra {

struct SolveOutcome {
  bool ok = false;
  std::string failure;   // !ok: why (the solver's message, or "non-finite map")
  int excluded_pixels = 0;
  int clipped_pixels = 0;  // robust clip: pixel values winsorised; irls: pixels downweighted (last pass)
  double solve_ms = 0;   // the right-hand side, robust step and SolveDifferential, milliseconds
  bool batched = false;  // the map came from a batch solved ahead (BatchedSolve)
  Eigen::VectorXd luminance;  // ok: dx as luminance at kept texels (Rec. 709 of 3 channels)
  Eigen::MatrixXd dx;         // ok: [kept_texels x C] per channel
  Eigen::MatrixXf dy;         // ok: [kept_pixels x C] what was solved (after the clip; folded pixels 0)
};

// A frame solved ahead in a batch (CameraPipeline::Prefetch): the
// right-hand side it was solved for and the stage's version then. Solve
// uses dx only if the frame's own right-hand side is the same bits and the
// stage has not changed since (SolveDifferentialBatch: the same map).
struct BatchedSolve {
  std::uint64_t version = 0;
  Eigen::VectorXf dy;  // [kept_pixels], every pixel valid
  Eigen::VectorXd dx;  // [kept_texels]
};

class SolveStage {
 public:
  // camera_name: for log lines. model: the pipeline's (modified by Fold / Restore).
  SolveStage(Model* model, std::string camera_name, RobustMode robust = RobustMode::kNone, double robust_sigma = 4);
  // Var(dy_i) per kept pixel for the robust step ([kept_pixels]; until set,
  // or with a wrong size, no pixel is clipped or downweighted).
  void SetPixelVariance(const Eigen::VectorXd& dy_variance);
  RobustMode robust() const { return robust_; }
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
  // batched: this frame solved ahead (or null): its dx is used when it still applies.
  SolveOutcome Solve(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                     std::vector<std::uint8_t>* valid, const BatchedSolve* batched = nullptr) const;
  // The plain linear map of y itself (no gain, no clip; folded pixels
  // zeroed): for the reference frame, the map a change of gain adds (the
  // pipeline's map without the gain compensation,
  // FilterStage::SetReferenceMap). false on a failed solve.
  bool SolveLinear(const Eigen::MatrixXf& y, std::vector<std::uint8_t> valid, Eigen::MatrixXd* dx) const;
  // What Solve solves: dy = y - gain reference, folded pixels zeroed (and
  // marked valid), the robust clip applied; *clipped counts its pixels.
  Eigen::MatrixXf RightHandSide(const Eigen::MatrixXf& y, const Eigen::MatrixXf& reference, float gain,
                                std::vector<std::uint8_t>* valid, int* clipped) const;
  // Changes with every Fold and Restore (the model's systems): a
  // BatchedSolve made at another version does not apply.
  std::uint64_t version() const { return version_; }
  // The clip's expected effect per kept pixel (the mean of what it removes
  // from noise-only differences, measured on the reference's leave-one-out
  // differences): subtracted after the clip so that clipping a skewed noise
  // (Monte Carlo light sampling: rare bright samples) adds no mean offset to
  // the map. Empty: none. Wrong size: ignored.
  void SetClipBias(Eigen::VectorXf bias) { clip_bias_ = std::move(bias); }
  // differences: noise-only differential frames [kept_pixels x C] (the
  // reference's leave-one-out differences); valid: the pixels usable in all.
  // With the clip on, measures its bias (the mean of what it removes, per
  // pixel over its kept 3x3 neighbours and all differences) and keeps it
  // (SetClipBias). Returns the differences as RightHandSide now makes them
  // (folded pixels zero, clipped, de-biased; unusable pixels NaN).
  std::vector<Eigen::MatrixXf> CalibrateClip(std::vector<Eigen::MatrixXf> differences,
                                             const std::vector<std::uint8_t>& valid);

 private:
  void Clip(Eigen::MatrixXf* dy, const std::vector<std::uint8_t>& valid, int* clipped) const;
  bool SolveIrls(const Eigen::MatrixXf& dy, const std::vector<std::uint8_t>& valid, Eigen::MatrixXd* dx,
                 int* downweighted, std::string* failure) const;

  Model* model_;
  std::string camera_name_;
  RobustMode robust_;
  double robust_sigma_;
  Eigen::VectorXf sigma_;               // sqrt(Var(dy_i)); empty = no robust step
  Eigen::VectorXf clip_bias_;           // SetClipBias (empty: none)
  std::vector<int> neighbours_;         // [kept_pixels x 8] kept 3x3 neighbours (row-major), -1 = none
  // sign * A_rows^T A_rows added to every system's B, each refactored; throws NumericalError.
  void Refold(const std::vector<int>& rows, double sign, const std::string& what);

  std::vector<std::uint8_t> folded_;
  std::vector<int> folded_rows_;  // the kept pixels removed from the model's systems (Fold)
  std::uint64_t version_ = 0;
};

}  // namespace umbra
