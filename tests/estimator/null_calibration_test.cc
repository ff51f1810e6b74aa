// Null calibration (estimator/null_calibration.h): on synthetic maps with
// correlated, heavy-tailed noise the calibrated threshold meets the target
// per-map false-alarm rate within 3x where the Bonferroni-Gaussian threshold
// misses it by more than 3x; the leave-one-out differences have the variance
// of a live difference.
#include "estimator/null_calibration.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>

#include <gtest/gtest.h>

#include "estimator/detector.h"
#include "estimator/random.h"

namespace umbra {
namespace {

constexpr int kTexels = 500;

// One null map's z-scores: a circular moving average over 3 texels of
// Student-t (nu = 4) draws, scaled to unit variance, so the detector's
// variance is right but the tails are heavy (t4) and neighbours correlate.
Eigen::VectorXd NullMap(Random* rng) {
  Eigen::VectorXd t(kTexels), z(kTexels);
  for (int i = 0; i < kTexels; ++i) {
    const double chi2_4 = -2.0 * std::log((1.0 - rng->Uniform()) * (1.0 - rng->Uniform()));
    t[i] = rng->Gaussian() / std::sqrt(chi2_4 / 4.0) / std::sqrt(2.0);  // Var(t4) = 2
  }
  for (int i = 0; i < kTexels; ++i)
    z[i] = (t[(i + kTexels - 1) % kTexels] + t[i] + t[(i + 1) % kTexels]) / std::sqrt(3.0);
  return z;
}

double MapMax(const Eigen::VectorXd& z) { return z.cwiseAbs().maxCoeff(); }

// The fraction of `maps` fresh null maps whose max |z| reaches `threshold`.
double RateAt(double threshold, int maps, std::uint64_t seed) {
  Random rng(seed, 17);
  int above = 0;
  for (int m = 0; m < maps; ++m) above += MapMax(NullMap(&rng)) >= threshold ? 1 : 0;
  return static_cast<double>(above) / maps;
}

struct Case {
  double false_alarm;
  int calibration_maps;
  NullCalibrator::Method method;
};

TEST(NullCalibrator, MeetsTheTargetRateOnHeavyTailedCorrelatedMapsWhereBonferroniMisses) {
  // Each rate is measured on 40 / false_alarm fresh maps (40 exceedances expected at the target).
  for (const Case& c : {Case{1e-2, 200, NullCalibrator::Method::kGumbel}, Case{1e-2, 2000, NullCalibrator::Method::kEmpirical},
                        Case{1e-3, 300, NullCalibrator::Method::kGumbel}}) {
    NullCalibrationOptions options;
    options.false_alarm = c.false_alarm;
    NullCalibrator calibrator(kTexels, options);
    EXPECT_EQ(calibrator.method(), NullCalibrator::Method::kBonferroni);
    Random rng(1000 + c.calibration_maps, 3);
    for (int m = 0; m < c.calibration_maps; ++m) calibrator.AddScores(NullMap(&rng));
    EXPECT_EQ(calibrator.method(), c.method);
    const int test_maps = static_cast<int>(40 / c.false_alarm);
    const double bonferroni_rate = RateAt(DetectionThreshold(kTexels, c.false_alarm), test_maps, 77);
    const double calibrated_rate = RateAt(calibrator.Threshold(), test_maps, 77);
    const std::string what = "target " + std::to_string(c.false_alarm) + ", " + std::to_string(c.calibration_maps) +
                             " calibration maps (" + NullCalibrationMethodName(calibrator.method()) +
                             "), threshold " + std::to_string(calibrator.Threshold()) + " against Bonferroni " +
                             std::to_string(calibrator.BonferroniThreshold());
    std::printf("%s: rate %.2e calibrated, %.2e Bonferroni\n", what.c_str(), calibrated_rate, bonferroni_rate);
    EXPECT_GT(bonferroni_rate, 3 * c.false_alarm) << what << ": Bonferroni's rate " << bonferroni_rate;
    EXPECT_LT(calibrated_rate, 3 * c.false_alarm) << what << ": calibrated rate " << calibrated_rate;
    EXPECT_GT(calibrated_rate, c.false_alarm / 3) << what << ": calibrated rate " << calibrated_rate;
    EXPECT_GE(calibrator.Threshold(), calibrator.BonferroniThreshold() - options.max_below_bonferroni);
    if (c.method == NullCalibrator::Method::kEmpirical) {
      EXPECT_NEAR(calibrator.MeasuredRate(), c.false_alarm, 0.5 * c.false_alarm);
    }
  }
}

TEST(NullCalibrator, NeverFarBelowBonferroniAndIgnoresBadSamples) {
  NullCalibrator calibrator(kTexels);
  EXPECT_EQ(calibrator.Threshold(), calibrator.BonferroniThreshold());
  EXPECT_EQ(calibrator.MeasuredRate(), 0.0);
  for (int m = 0; m < 100; ++m) calibrator.AddMaximum(0.1 + 0.001 * m);  // absurdly quiet maps
  calibrator.AddMaximum(std::numeric_limits<double>::quiet_NaN());
  calibrator.AddMaximum(-1);
  calibrator.AddScores(Eigen::VectorXd::Constant(4, std::numeric_limits<double>::quiet_NaN()));
  EXPECT_EQ(calibrator.ignored(), 3);
  EXPECT_EQ(calibrator.samples(), 100);
  calibrator.AddScores(Eigen::Vector3d(0.1, -0.3, std::numeric_limits<double>::infinity()));
  EXPECT_EQ(calibrator.samples(), 101);  // its maximum |z| over finite entries, 0.3
  EXPECT_DOUBLE_EQ(calibrator.Threshold(), calibrator.BonferroniThreshold() - 0.5);
  EXPECT_EQ(calibrator.MeasuredRate(), 0.0);
  NullCalibrationOptions bad;
  bad.false_alarm = 1;
  EXPECT_THROW(NullCalibrator(10, bad), std::invalid_argument);
}

// Each leave-one-out difference has the variance of a live frame against the
// K-frame mean, var (K + 1) / K, for K = 2 and 10.
TEST(LeaveOneOutDifferences, HaveTheVarianceOfALiveDifference) {
  const int pixels = 20000;
  for (int k : {2, 10}) {
    Random rng(k, 5);
    Eigen::MatrixXf frames(pixels, k);
    for (int f = 0; f < k; ++f)
      for (int i = 0; i < pixels; ++i) frames(i, f) = static_cast<float>(0.5 + 0.1 * rng.Gaussian());
    const Eigen::MatrixXf loo = LeaveOneOutDifferences(frames);
    ASSERT_EQ(loo.cols(), k);
    const double var = loo.cast<double>().array().square().mean();
    EXPECT_NEAR(var / (0.01 * (k + 1.0) / k), 1.0, 0.03) << "K = " << k;
  }
  EXPECT_EQ(LeaveOneOutDifferences(Eigen::MatrixXf::Zero(5, 1)).size(), 0);
  EXPECT_EQ(LeaveOneOutDifferences(Eigen::MatrixXf::Zero(5, 3), {1.0, 1.0}).size(), 0);
  // Gains divide each frame first: frames that differ only by gain give zero differences.
  Eigen::MatrixXf scaled(4, 3);
  scaled << Eigen::VectorXf::Constant(4, 0.5f), Eigen::VectorXf::Constant(4, 0.55f), Eigen::VectorXf::Constant(4, 0.45f);
  EXPECT_LT(LeaveOneOutDifferences(scaled, {1.0, 1.1, 0.9}).cwiseAbs().maxCoeff(), 1e-6f);
  EXPECT_GT(LeaveOneOutDifferences(scaled).cwiseAbs().maxCoeff(), 0.04f);
  EXPECT_DOUBLE_EQ(LeaveOneOutScale(2), std::sqrt(3.0) / 2);
}


// At capacity the oldest maxima leave: the fit follows the newest ones.
TEST(NullCalibrator, KeepsTheNewestMaximaAtCapacity) {
  NullCalibrationOptions options;
  options.min_fit_samples = 20;
  options.capacity = 50;
  options.false_alarm = 2e-2;
  options.empirical_exceedances = 1;  // 50 samples give the empirical quantile
  NullCalibrator calibrator(kTexels, options);
  for (int i = 0; i < 50; ++i) calibrator.AddMaximum(100 + i);  // far above: would dominate the threshold
  EXPECT_GT(calibrator.Threshold(), 100);
  for (int i = 0; i < 50; ++i) calibrator.AddMaximum(4 + 0.01 * i);
  EXPECT_EQ(calibrator.samples(), 50);
  EXPECT_EQ(calibrator.method(), NullCalibrator::Method::kEmpirical);
  EXPECT_NEAR(calibrator.Threshold(), 4.485, 1e-9);  // rank 0.02 * 50 = 1 from the top of 4.00 ... 4.49: between 4.49 and 4.48
  EXPECT_DOUBLE_EQ(calibrator.MeasuredRate(), 0.02);
  calibrator.Reset();
  EXPECT_EQ(calibrator.samples(), 0);
  EXPECT_EQ(calibrator.Threshold(), calibrator.BonferroniThreshold());
}

}  // namespace
}  // namespace umbra
