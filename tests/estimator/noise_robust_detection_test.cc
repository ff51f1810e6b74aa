// End to end on frames whose noise the a y + b model does not describe (the
// shape seen on path-traced frames): 6x the variance in the shadowed third
// of the image, heavier tails than Gaussian (kurtosis ~5.5) and a global
// flicker of a few percent. With today's chain (PixelNoiseModel, plain solve,
// Bonferroni-Gaussian threshold) noise-only frames raise detections far above
// the configured rate; with the new pieces (PixelNoise with gain
// compensation, RobustSolve, NullCalibrator on leave-one-out and event-free
// maps) the rate stays within 3x of it, and a real change is still found.
#include <cmath>
#include <cstdint>
#include <cstdio>

#include <gtest/gtest.h>

#include "estimator/detector.h"
#include "estimator/null_calibration.h"
#include "estimator/pixel_noise.h"
#include "estimator/random.h"
#include "estimator/robust.h"
#include "tests/estimator/shadow_world.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

using testing::Forward;
using testing::Lobe;
using testing::SmallLambertianModel;
using testing::SolveWith;

constexpr int kSide = 40;  // 1600 pixels
constexpr int kReference = 20;
constexpr double kFalseAlarm = 1e-2;

using World = testing::ShadowWorld;

const World& TheWorld() {
  static const World world = testing::MakeShadowWorld(kSide);
  return world;
}

Eigen::VectorXf Frame(const World& w, std::uint64_t index, const Eigen::VectorXd* change = nullptr) {
  return testing::ShadowWorldFrame(w, index, change);
}

double MaxAbs(const Eigen::VectorXd& v) { return v.cwiseAbs().maxCoeff(); }

TEST(NoiseRobustDetection, NoiseOnlyFramesStayNearTheTargetRateWhereTodaysChainDoesNot) {
  const World& w = TheWorld();
  const Model& model = w.model;
  const int m = model.kept_pixels(), n = model.kept_texels();
  Eigen::MatrixXf reference(m, kReference);
  for (int k = 0; k < kReference; ++k) reference.col(k) = Frame(w, 1000 + k);
  const TexelNoise texel_noise(model);
  const auto solve = [&](const Eigen::VectorXd& dy) { return SolveWith(model, dy); };
  const auto forward = [&](const Eigen::VectorXd& dx) { return Forward(model, dx); };

  // Today's chain.
  PixelNoiseModel global(m);
  for (int k = 0; k < kReference; ++k) global.Add(reference.col(k), {});
  const Eigen::VectorXd ref_mean = reference.cast<double>().rowwise().mean();
  const Eigen::VectorXd old_var_dx = texel_noise.Variance(global.Variance() * (1.0 + 1.0 / kReference));
  const double bonferroni = DetectionThreshold(n, kFalseAlarm);

  // The new pieces.
  PixelNoise noise(m);
  noise.Initialise(reference);
  const Eigen::VectorXd var_dy = noise.DifferenceVariance();
  const Eigen::VectorXd var_dx = texel_noise.Variance(var_dy);
  NullCalibrationOptions calibration;
  calibration.false_alarm = kFalseAlarm;
  NullCalibrator calibrator(n, calibration);
  const auto robust_z = [&](const Eigen::VectorXd& dy) {
    Eigen::VectorXd dx;
    RobustSolve(dy, var_dy, solve, forward, RobustOptions{}, &dx);
    return ZScores(dx, var_dx);
  };
  const Eigen::MatrixXf loo = LeaveOneOutDifferences(reference, noise.reference_gains());
  for (int k = 0; k < kReference; ++k) calibrator.AddScores(robust_z(loo.col(k).cast<double>()));
  const auto new_dy = [&](const Eigen::VectorXf& y) {
    return (y.cast<double>() / RobustGain(y, noise.reference()) - noise.reference()).eval();
  };
  // 100 event-free frames join the calibration; the next 1500 are scored.
  for (int t = 0; t < 100; ++t) calibrator.AddScores(robust_z(new_dy(Frame(w, 5000 + t))));
  const double threshold = calibrator.Threshold();

  int old_alarms = 0, new_alarms = 0;
  const int frames = 1500;  // 15 alarms expected at the target
  for (int t = 0; t < frames; ++t) {
    const Eigen::VectorXf y = Frame(w, 9000 + t);
    const Eigen::VectorXd old_dx = solve(y.cast<double>() - ref_mean);
    old_alarms += MaxAbs(ZScores(old_dx, old_var_dx)) >= bonferroni ? 1 : 0;
    new_alarms += MaxAbs(robust_z(new_dy(y))) >= threshold ? 1 : 0;
  }
  const double old_rate = static_cast<double>(old_alarms) / frames, new_rate = static_cast<double>(new_alarms) / frames;
  std::printf("per-map false alarms at target %g: today's chain %.4f, new %.4f (threshold %.2f by %s, Bonferroni %.2f)\n",
              kFalseAlarm, old_rate, new_rate, threshold, NullCalibrationMethodName(calibrator.method()), bonferroni);
  EXPECT_GT(old_rate, 3 * kFalseAlarm);
  EXPECT_LE(new_rate, 3 * kFalseAlarm);
  EXPECT_GE(new_rate, kFalseAlarm / 3);

  // A real change (a person blocking a lobe of light) is still detected by the new chain.
  int found = 0;
  for (int t = 0; t < 20; ++t) {
    const Eigen::VectorXd change = Forward(model, Lobe(model, 10 + t, 0.15, 20.0));
    found += MaxAbs(robust_z(new_dy(Frame(w, 20000 + t, &change)))) >= threshold ? 1 : 0;
  }
  EXPECT_GE(found, 19);
}

}  // namespace
}  // namespace umbra
