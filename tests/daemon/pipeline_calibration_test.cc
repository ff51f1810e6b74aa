// daemon/pipeline/calibrate.h with the stages around it (reference, gain,
// solve, filter, detect), on frames whose noise the global a y + b model does
// not describe: 6x the variance in a shadowed third of the image, heavier
// tails than Gaussian (kurtosis ~5.5) and a 3% global flicker. Today's chain
// (PixelNoiseModel's global fit, Bonferroni threshold) alarms on noise-only
// maps far above the configured per-map rate; the pipeline's chain
// (per-pixel noise, the threshold measured on the reference's leave-one-out
// maps and event-free frames) stays within 3x of it and still finds a real
// change. Also: the guard that keeps an event's run-up out of the null maps,
// the solve's robust step (clip) keeping hot pixels from starting events,
// the map without the gain compensation that tells a gain from a large
// occluder, and the two scales of the matched filter.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <filesystem>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/pipeline.h"
#include "daemon/pipeline/calibrate.h"
#include "daemon/pipeline/detect.h"
#include "daemon/pipeline/filter.h"
#include "daemon/pipeline/gain.h"
#include "daemon/pipeline/reference.h"
#include "daemon/pipeline/solve.h"
#include "daemon/pipeline/track.h"
#include "estimator/detector.h"
#include "estimator/random.h"
#include "io/model_file.h"
#include "tests/estimator/shadow_world.h"
#include "tests/estimator/small_model.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

constexpr int kSide = 40;  // 1600 pixels
constexpr int kReference = 20;
constexpr double kFalseAlarm = 1e-2;

using World = testing::ShadowWorld;

World MakeWorld() { return testing::MakeShadowWorld(kSide); }

Eigen::MatrixXf Frame(const World& w, std::uint64_t index, const Eigen::VectorXd* change = nullptr) {
  return testing::ShadowWorldFrame(w, index, change);
}

ReferenceOptions FixedOptions() {
  ReferenceOptions o;
  o.policy = ReferencePolicy::kFixed;
  o.frames = kReference;
  return o;
}

// The pipeline's stages for one camera (policy fixed, no temporal filter, no smoothing), as CameraPipeline wires them.
struct Stages {
  explicit Stages(World* w, RobustMode robust = RobustMode::kClip)
      : reference(FixedOptions(), w->model.kept_pixels()),
        solve(&w->model, "test", robust, 4),
        filter(w->model, 0, [] {
          FilterOptions o;
          o.kind = FilterOptions::Kind::kNone;
          return o;
        }()),
        calibration(w->model.kept_texels(), [] {
          NullCalibrationOptions o;
          o.false_alarm = kFalseAlarm;
          return o;
        }(), true, 0),
        detect(w->model, [] {
          DetectionOptions o;
          o.false_alarm = kFalseAlarm;
          return o;
        }()) {}

  void Finish() {
    solve.Fold(reference.base_valid());
    Eigen::VectorXd var_frame, var_common;
    reference.TexelVariances(filter.noise(), reference.PixelVariance(), &var_frame, &var_common);
    filter.SetVariances(var_frame, var_common);
    solve.SetPixelVariance(reference.PixelVariance() * reference.DifferenceVarianceFactor());
    calibration.Seed(reference, solve, filter);
  }
  // One live frame: its blobs at the calibrated threshold.
  std::vector<Blob> Detect(const Eigen::MatrixXf& y) {
    std::vector<std::uint8_t> valid(static_cast<size_t>(y.rows()), 1);
    const GainResult gain = MeasureGain(y, reference.reference(), valid, GainOptions{});
    const SolveOutcome solved = solve.Solve(y, reference.reference(), gain.applied, &valid);
    EXPECT_TRUE(solved.ok) << solved.failure;
    filter.Update(solved.luminance);
    last_variance = filter.variance();
    return detect.Detect(filter.mean(), last_variance, calibration.Threshold());
  }

  ReferenceStage reference;
  SolveStage solve;
  FilterStage filter;
  CalibrationStage calibration;
  DetectStage detect;
  Eigen::VectorXd last_variance;
};

TEST(PipelineCalibration, NoiseOnlyMapsAlarmNearTheConfiguredRateWhereTodaysChainDoesNot) {
  World w = MakeWorld();
  const int m = w.model.kept_pixels(), n = w.model.kept_texels();
  Stages stages(&w);
  // Today's chain: the global fit over the same reference frames, Bonferroni.
  PixelNoiseModel global(m);
  const TexelNoise texel_noise(w.model);
  for (int k = 0; k < kReference; ++k) {
    const Eigen::MatrixXf y = Frame(w, 1000 + k);
    global.Add(y.col(0), {});
    stages.reference.Collect(y, std::vector<std::uint8_t>(m, 1), 10);
  }
  ASSERT_TRUE(stages.reference.ready());
  stages.Finish();
  EXPECT_EQ(stages.calibration.Status().maps, kReference);  // the leave-one-out maps
  const Eigen::VectorXd old_var = texel_noise.Variance(global.Variance() * (1.0 + 1.0 / kReference));
  const double bonferroni = DetectionThreshold(n, kFalseAlarm);

  // 100 event-free frames join the null maps (the pipeline feeds them as they come).
  for (int t = 0; t < 100; ++t) {
    stages.Detect(Frame(w, 5000 + t));
    stages.calibration.AddFrame(stages.filter.mean(), stages.last_variance, /*event_near=*/false);
  }
  const double threshold = stages.calibration.Threshold();
  int old_alarms = 0, new_alarms = 0;
  const int frames = 1500;  // 15 alarms expected at the configured rate
  const Eigen::VectorXd ref = stages.reference.reference().col(0).cast<double>();
  for (int t = 0; t < frames; ++t) {
    const Eigen::MatrixXf y = Frame(w, 9000 + t);
    const Eigen::VectorXd old_dx = testing::SolveWith(w.model, y.col(0).cast<double>() - ref);
    old_alarms += ZScores(old_dx, old_var).cwiseAbs().maxCoeff() >= bonferroni ? 1 : 0;
    new_alarms += stages.Detect(y).empty() ? 0 : 1;
  }
  const double old_rate = double(old_alarms) / frames, new_rate = double(new_alarms) / frames;
  const CalibrationStatus status = stages.calibration.Status();
  std::printf("per-map false alarms at %g: today's chain %.4f, the pipeline's %.4f (|z| >= %.2f by %s over %d maps, "
              "measured %.4f; Bonferroni %.2f)\n",
              kFalseAlarm, old_rate, new_rate, threshold, status.method.c_str(), status.maps,
              status.measured_false_alarm, bonferroni);
  EXPECT_GT(old_rate, 3 * kFalseAlarm);
  EXPECT_LE(new_rate, 3 * kFalseAlarm);
  EXPECT_GE(new_rate, kFalseAlarm / 3);
  EXPECT_EQ(status.configured_false_alarm, kFalseAlarm);
  EXPECT_EQ(status.threshold_z, threshold);

  // A real change (a lobe of light blocked) is still found.
  int found = 0;
  for (int t = 0; t < 20; ++t) {
    const Eigen::VectorXd change = testing::Forward(w.model, testing::Lobe(w.model, 10 + t, 0.15, 20.0));
    found += stages.Detect(Frame(w, 20000 + t, &change)).empty() ? 0 : 1;
  }
  EXPECT_GE(found, 19);
}

// Frames within guard_frames of an event never become null maps; older quiet ones do.
TEST(PipelineCalibration, TheGuardKeepsAnEventsRunUpAndTailOutOfTheNullMaps) {
  CalibrationStage stage(10, NullCalibrationOptions{}, true, 3);
  const Eigen::VectorXd variance = Eigen::VectorXd::Ones(10);
  auto map = [](double peak) {
    Eigen::VectorXd v = Eigen::VectorXd::Zero(10);
    v[0] = peak;
    return v;
  };
  for (int t = 0; t < 3; ++t) stage.AddFrame(map(1), variance, false);  // 3 quiet frames: still held
  EXPECT_EQ(stage.Status().maps, 0);
  stage.AddFrame(map(9), variance, true);  // an event: the held run-up is dropped
  for (int t = 0; t < 6; ++t) stage.AddFrame(map(2), variance, false);  // 3 of tail, then 3 held
  EXPECT_EQ(stage.Status().maps, 0);
  stage.AddFrame(map(2), variance, false);
  EXPECT_EQ(stage.Status().maps, 1);  // the first frame past the guard on both sides
  CalibrationStage off(10, NullCalibrationOptions{}, false, 0);
  off.AddFrame(map(1), variance, false);
  EXPECT_EQ(off.Status().maps, 0);
  EXPECT_EQ(off.Threshold(), DetectionThreshold(10, NullCalibrationOptions{}.false_alarm));
  EXPECT_EQ(off.Status().method, "bonferroni");
}

// Cameras of one model file share its noise propagation (as large as A):
// the second FilterStage of the same model and smoothing holds the first's
// matrix, another smoothing or a model not from a file gets its own, and
// one is formed again once no camera holds it.
TEST(PipelineFilter, CamerasOfOneModelShareTheNoisePropagation) {
  World w = MakeWorld();
  const FilterOptions options;
  // Not from a file (no checksum to key it by): never shared.
  {
    const FilterStage a(w.model, 5, options), b(w.model, 5, options);
    EXPECT_NE(a.noise().shared_gain_squared().get(), b.noise().shared_gain_squared().get());
  }
  w.model.content_hash = 0x5eed;  // as if loaded from a file
  const FilterStage a(w.model, 5, options), b(w.model, 5, options), other(w.model, 8, options);
  EXPECT_EQ(a.noise().shared_gain_squared().get(), b.noise().shared_gain_squared().get());
  EXPECT_NE(a.noise().shared_gain_squared().get(), other.noise().shared_gain_squared().get());
  EXPECT_EQ(b.noise_note(), "shared with another camera of this model");
  std::weak_ptr<const Bf16Matrix> gone;
  {
    const FilterStage only(w.model, 3, options);
    gone = only.noise().shared_gain_squared();
  }
  EXPECT_TRUE(gone.expired()) << "the registry keeps no propagation alive by itself";
  const FilterStage again(w.model, 3, options);
  EXPECT_NE(again.noise_note(), "shared with another camera of this model");
}

// Cameras of one model file hold one A (daemon/pipeline.cc LoadSharedModel):
// the second load takes the first one's matrices; a camera that writes its
// copy gets a private one (copy on write) and the other keeps the file's;
// the registry keeps no A alive by itself.
TEST(PipelineModel, CamerasOfOneModelFileShareTheTransport) {
  World w = MakeWorld();
  const fs::path dir = fs::temp_directory_path() / ("umbra_shared_model_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "small.umbramdl").string();
  w.model.camera.width = w.model.transport.image_width;  // (a model file states its camera)
  w.model.camera.height = w.model.transport.image_height;
  w.model.camera.fx = w.model.camera.fy = 40;
  w.model.camera.cx = w.model.camera.cy = 20;
  SaveModel(w.model, path);
  CameraConfig camera;
  camera.name = "a";
  camera.model = path;
  camera.lambda_s = camera.lambda_r = -1;  // the model's own lambdas: nothing refactored
  std::weak_ptr<std::vector<Eigen::MatrixXf>> first_storage;
  {
    Model a = LoadOrBuildModel(camera, dir.string(), {});
    camera.name = "b";
    Model b = LoadOrBuildModel(camera, dir.string(), {});
    EXPECT_TRUE(a.transport.A.SharesWith(b.transport.A));
    ASSERT_EQ(a.transport.A[0].rows(), w.model.kept_pixels());
    EXPECT_EQ(a.transport.A[0], w.model.transport.A[0]);
    first_storage = a.transport.A.WeakHandle();
    // A write goes to a private copy.
    b.transport.A.Mutable()[0](0, 0) += 1.0f;
    EXPECT_FALSE(a.transport.A.SharesWith(b.transport.A));
    EXPECT_EQ(a.transport.A[0], w.model.transport.A[0]);
    EXPECT_NE(b.transport.A[0](0, 0), a.transport.A[0](0, 0));
  }
  EXPECT_TRUE(first_storage.expired()) << "the registry keeps no transport alive by itself";
  const Model again = LoadOrBuildModel(camera, dir.string(), {});
  EXPECT_EQ(again.transport.A[0], w.model.transport.A[0]);
  fs::remove_all(dir);
}

// The propagated variance overstates the map's noise 6x (z has sd 0.4, as a
// conservative filter or an over-estimated per-pixel variance gives) and one
// texel keeps an offset of -2 (what a clip does to skewed noise): in the
// model's units no threshold at the configured rate can be reached, and a
// change of 7.5 sd of the real noise stays below the Bonferroni threshold.
// The empirical null measures both on the event-free maps, standardises, and
// the per-map false-alarm rate on new noise-only maps is then the configured
// one (within 3x) while that change is found.
TEST(PipelineCalibration, TheEmpiricalNullStandardisesAMapWhoseVarianceIsOverstated) {
  constexpr int kTexels = 500;
  constexpr double kSd = 0.4, kOffset = -2.0;
  NullCalibrationOptions options;
  options.false_alarm = 1e-2;
  options.max_below_bonferroni = 0;
  CalibrationStage stage(kTexels, options, true, 0);
  const Eigen::VectorXd variance = Eigen::VectorXd::Ones(kTexels);
  Random rng(2026, 12);
  auto null_map = [&] {
    Eigen::VectorXd v(kTexels);
    for (int i = 0; i < kTexels; ++i) v[i] = kSd * rng.Gaussian();
    v[7] += kOffset;
    return v;
  };
  const double bonferroni = DetectionThreshold(kTexels, options.false_alarm);
  for (int t = 0; t < EmpiricalNullOptions{}.min_maps - 1; ++t) stage.AddFrame(null_map(), variance, false);
  EXPECT_FALSE(stage.standardising());  // one map short
  Eigen::VectorXd unchanged = null_map(), unchanged_var = variance;
  stage.Standardise(&unchanged, &unchanged_var);
  EXPECT_EQ(unchanged_var, variance);
  for (int t = 0; t < 450; ++t) stage.AddFrame(null_map(), variance, false);
  ASSERT_TRUE(stage.standardising());
  const CalibrationStatus status = stage.Status();
  EXPECT_NEAR(status.null_sd, kSd, 0.04);
  EXPECT_NEAR(status.null_mean_max, std::abs(kOffset), 0.3);
  // New noise-only maps, standardised and thresholded as the pipeline does.
  const double threshold = stage.Threshold();
  EXPECT_GE(threshold, bonferroni);
  int alarms = 0, raw_alarms = 0;
  double sum = 0, sum2 = 0, offset_texel = 0;
  constexpr int kMaps = 3000;
  for (int t = 0; t < kMaps; ++t) {
    Eigen::VectorXd v = null_map(), var = variance;
    double raw_max = 0;
    for (int i = 0; i < kTexels; ++i) raw_max = std::max(raw_max, std::abs(v[i]));
    raw_alarms += raw_max >= bonferroni ? 1 : 0;
    stage.Standardise(&v, &var);
    const Eigen::VectorXd z = ZScores(v, var);
    alarms += z.cwiseAbs().maxCoeff() >= threshold ? 1 : 0;
    sum += z.sum();
    sum2 += z.squaredNorm();
    offset_texel += z[7];
  }
  const double n = static_cast<double>(kMaps) * kTexels, mean = sum / n;
  EXPECT_NEAR(std::sqrt(sum2 / n - mean * mean), 1.0, 0.1);
  EXPECT_NEAR(offset_texel / kMaps, 0.0, 0.3);  // the offset is gone
  const double rate = static_cast<double>(alarms) / kMaps;
  EXPECT_GE(rate, options.false_alarm / 3) << "threshold " << threshold;
  EXPECT_LE(rate, options.false_alarm * 3) << "threshold " << threshold;
  EXPECT_EQ(raw_alarms, 0);  // in the model's units the rate is suppressed, not controlled
  // A change of 3 model units (7.5 sd of the real noise) at texel 100: below
  // Bonferroni in the model's units, found once standardised.
  Eigen::VectorXd change = null_map(), var = variance;
  change[100] += 3.0;
  EXPECT_LT(3.0, bonferroni);
  stage.Standardise(&change, &var);
  EXPECT_GE(ZScores(change, var)[100], threshold);
  // A new reference forgets the null (its offsets were the old reference's).
  stage.Reset();
  EXPECT_FALSE(stage.standardising());
}

// Ten hot pixels (a sensor defect appearing after the reference) in every
// frame: without a robust step they start an event; clipped at 4 sigma of
// their neighbourhood they do not, and a real change is still found.
TEST(PipelineRobust, TenHotPixelsNoLongerStartAnEvent) {
  for (const RobustMode mode : {RobustMode::kNone, RobustMode::kClip, RobustMode::kIrls}) {
    World w = MakeWorld();
    const int m = w.model.kept_pixels();
    Stages stages(&w, mode);
    for (int k = 0; k < kReference; ++k) stages.reference.Collect(Frame(w, 1000 + k), std::vector<std::uint8_t>(m, 1), 10);
    stages.Finish();
    TrackStage track{TrackerOptions{}};
    Random rng(77, 3);
    std::vector<int> hot;
    for (int k = 0; k < 10; ++k) hot.push_back(static_cast<int>(rng.Uniform() * m) % m);
    int starts = 0;
    for (int t = 0; t < 20; ++t) {
      Eigen::MatrixXf y = Frame(w, 3000 + t);
      for (int i : hot) y(i, 0) += 0.5f;  // 125 sigma of the lit pixels' noise
      for (const TrackEvent& e : track.Update(t, 0.1 * t, stages.Detect(y), true))
        starts += e.type == TrackEvent::Type::kStart ? 1 : 0;
    }
    if (mode == RobustMode::kNone) {
      EXPECT_GE(starts, 1) << "the hot pixels must matter without a robust step, or this test shows nothing";
    } else {
      EXPECT_EQ(starts, 0) << RobustModeName(mode);
      int found = 0;
      for (int t = 0; t < 20; ++t) {
        const Eigen::VectorXd change = testing::Forward(w.model, testing::Lobe(w.model, 10 + t, 0.15, 20.0));
        found += stages.Detect(Frame(w, 21000 + t, &change)).empty() ? 0 : 1;
      }
      EXPECT_GE(found, 19) << RobustModeName(mode);
    }
  }
}

// Skewed, heavy-tailed noise as Monte Carlo light sampling gives it: most
// samples a little dark, now and then a bright one (zero mean; 0.04 of the
// time a bright one). Lit pixels only; the shadowed third keeps the
// world's noise.
Eigen::MatrixXf SkewedFrame(const World& w, std::uint64_t index) {
  Random rng(index, 9);
  Eigen::MatrixXf y(w.scene.size(), 1);
  for (Eigen::Index i = 0; i < y.rows(); ++i) {
    const bool lit = w.scene[i] >= 0.3;
    // A bright sample with probability 0.04 of 25 sigma_g, else -1 sigma_g
    // (mean 0.04 * 25 - 0.96 * 1.0417 = 0), plus a Gaussian of sigma_g.
    const double s = w.sigma[i];
    const double spike = rng.Uniform() < 0.04 ? 25.0 : -1.0417;
    const double noise = lit ? s * (spike + rng.Gaussian()) : s * testing::HeavyNoise(&rng);
    y(i, 0) = static_cast<float>(w.scene[i] + noise);
  }
  return y;
}

// The reference's leave-one-out differences measure how far each pixel's mean
// square exceeds its robust variance: the skewed lit pixels several times,
// Gaussian pixels not at all (the sampling scatter does not count).
TEST(PipelineTails, TailFactorsMeasureHeavyNoiseAndLeaveGaussianNoiseAlone) {
  World w = MakeWorld();
  const int m = w.model.kept_pixels();
  ReferenceStage skewed(FixedOptions(), m), gaussian(FixedOptions(), m);
  Random rng(3, 3);
  for (int k = 0; k < kReference; ++k) {
    skewed.Collect(SkewedFrame(w, 100 + k), std::vector<std::uint8_t>(m, 1), 10);
    Eigen::MatrixXf g(m, 1);
    for (int i = 0; i < m; ++i) g(i, 0) = static_cast<float>(w.scene[i] + w.sigma[i] * rng.Gaussian());
    gaussian.Collect(g, std::vector<std::uint8_t>(m, 1), 10);
  }
  ASSERT_TRUE(skewed.ready() && gaussian.ready());
  const Transport& t = w.model.transport;
  auto factors = [&](const ReferenceStage& r) {
    return MeasureTailFactors(r.LeaveOneOutFrames(), t.kept_pixels, t.image_width, t.image_height,
                              r.PixelVariance() * r.DifferenceVarianceFactor(), 2.0);
  };
  const TailFactors s = factors(skewed), g = factors(gaussian);
  EXPECT_EQ(s.differences, kReference);
  double lit_sum = 0;
  // Lit pixels away from the shadow's edge (the shadow's robust variance,
  // shrunk towards the global fit, understates its 6x noise: factors > 1
  // there are right).
  int lit = 0, gaussian_ones = 0, gaussian_ones_no_margin = 0;
  const TailFactors g0 = MeasureTailFactors(gaussian.LeaveOneOutFrames(), t.kept_pixels, t.image_width, t.image_height,
                                            gaussian.PixelVariance() * gaussian.DifferenceVarianceFactor(), 0.0);
  for (int i = 0; i < m; ++i) {
    if (w.scene[i] < 0.3 || (i % kSide) <= kSide / 3 + 1) continue;
    lit_sum += s.factor[i];
    ++lit;
    gaussian_ones += g.factor[i] == 1.0 ? 1 : 0;
    gaussian_ones_no_margin += g0.factor[i] == 1.0 ? 1 : 0;
  }
  std::printf("tail factors on %d lit pixels: skewed noise mean %.2f (kurtosis %.1f); Gaussian noise %d at 1 (%d "
              "without the margin)\n",
              lit, lit_sum / lit, s.kurtosis, gaussian_ones, gaussian_ones_no_margin);
  EXPECT_GT(lit_sum / lit, 3.0);  // the mean square is ~25x the robust variance of the -1 / +25 mixture's body
  EXPECT_GT(s.kurtosis, 10.0);
  EXPECT_GT(gaussian_ones, 0.8 * lit);  // (the robust variance itself scatters too: 875 measured)
  // Without the significance margin the Gaussian pixels' scatter lifts many above 1.
  EXPECT_LT(gaussian_ones_no_margin, 0.7 * lit);
}

// Clipping skewed noise (bright outliers cut, the dark body kept) leaves a
// negative mean in every differential frame, which the map adds up over
// thousands of pixels into a lasting "blocked" blob. CalibrateClip measures
// that mean on the reference's differences and RightHandSide removes it.
TEST(PipelineTails, CalibrateClipRemovesTheClipsMeanOffsetOnSkewedNoise) {
  World w = MakeWorld();
  const int m = w.model.kept_pixels();
  Stages stages(&w, RobustMode::kClip);
  for (int k = 0; k < kReference; ++k)
    stages.reference.Collect(SkewedFrame(w, 200 + k), std::vector<std::uint8_t>(m, 1), 10);
  ASSERT_TRUE(stages.reference.ready());
  stages.Finish();
  auto mean_dy = [&](int frames) {
    double sum = 0;
    long n = 0;
    for (int f = 0; f < frames; ++f) {
      std::vector<std::uint8_t> valid(static_cast<size_t>(m), 1);
      int clipped = 0;
      const Eigen::MatrixXf dy = stages.solve.RightHandSide(SkewedFrame(w, 5000 + f), stages.reference.reference(), 1.0f,
                                                            &valid, &clipped);
      for (int i = 0; i < m; ++i)
        if (w.scene[i] >= 0.3) sum += dy(i, 0) / w.sigma[i], ++n;
    }
    return sum / n;  // in units of the lit pixels' Gaussian sigma
  };
  const double before = mean_dy(40);
  const std::vector<Eigen::MatrixXf> cleaned =
      stages.solve.CalibrateClip(stages.reference.LeaveOneOutFrames(), stages.reference.base_valid());
  ASSERT_EQ(static_cast<int>(cleaned.size()), kReference);
  const double after = mean_dy(40);
  std::printf("mean of the clipped dy on lit pixels: %.3f sigma before, %.3f after CalibrateClip\n", before, after);
  EXPECT_LT(before, -0.3);  // the clip's offset is real
  EXPECT_LT(std::abs(after), 0.3 * std::abs(before));
  // Without the clip there is nothing to remove.
  Stages plain(&w, RobustMode::kNone);
  for (int k = 0; k < kReference; ++k) plain.reference.Collect(SkewedFrame(w, 200 + k), std::vector<std::uint8_t>(m, 1), 10);
  plain.Finish();
  const std::vector<Eigen::MatrixXf> raw = plain.solve.CalibrateClip(plain.reference.LeaveOneOutFrames(), plain.reference.base_valid());
  ASSERT_EQ(static_cast<int>(raw.size()), kReference);
  std::vector<std::uint8_t> valid(static_cast<size_t>(m), 1);
  int clipped = 0;
  const Eigen::MatrixXf y = SkewedFrame(w, 9);
  EXPECT_EQ(plain.solve.RightHandSide(y, plain.reference.reference(), 1.0f, &valid, &clipped),
            y - plain.reference.reference());
}

// A world whose image is A x of a sky (0.3 everywhere, a sun of 20x at one
// texel) on a 16 x 32 env, 40 x 40 pixels, Gaussian noise; the pipeline's
// solve (no robust step: linear), filter (no temporal filter) and detection
// at the Bonferroni threshold, with the uncompensated map
// (FilterStage::SetReferenceMap) as CameraPipeline wires it.
struct SkyWorld {
  SkyWorld() : model(testing::SmallLambertianModel(EnvGrid{16, 32}, 8, 40, 40, 5)) {
    const auto& kept = model.transport.kept_texels;
    sky = Eigen::VectorXd::Constant(static_cast<Eigen::Index>(kept.size()), 0.3);
    sun = static_cast<int>(std::find(kept.begin(), kept.end(), model.transport.grid.Index(4, 20)) - kept.begin());
    sky[sun] = 6.0;
    scene = testing::Forward(model, sky);
  }
  // The texels within radius_deg of texel `centre`, dimmed by `fraction` of their light.
  Eigen::VectorXd Occluder(int centre, double radius_deg, double fraction) const {
    const EnvGrid& g = model.transport.grid;
    const auto& kept = model.transport.kept_texels;
    const Eigen::Vector3d c = g.CenterDirection(kept[centre] / g.width, kept[centre] % g.width);
    Eigen::VectorXd dx = Eigen::VectorXd::Zero(sky.size());
    for (size_t k = 0; k < kept.size(); ++k) {
      const Eigen::Vector3d d = g.CenterDirection(kept[k] / g.width, kept[k] % g.width);
      if (std::acos(std::clamp(c.dot(d), -1.0, 1.0)) * 180 / kPi <= radius_deg)
        dx[static_cast<Eigen::Index>(k)] = -fraction * sky[static_cast<Eigen::Index>(k)];
    }
    return dx;
  }
  Eigen::MatrixXf Frame(std::uint64_t index, double gain, const Eigen::VectorXd& change) const {
    Random rng(index, 4);
    Eigen::MatrixXf y(scene.size(), 1);
    const Eigen::VectorXd clean = scene + testing::Forward(model, change);
    for (Eigen::Index i = 0; i < y.rows(); ++i)
      y(i, 0) = static_cast<float>(gain * (clean[i] + 0.001 * rng.Gaussian()));
    return y;
  }
  Model model;
  Eigen::VectorXd sky, scene;
  int sun = 0;
};

// The image's median gain cannot tell a global gain from a large occluder
// that dims most pixels alike; the map can. A real gain change: the
// compensated map is clean, the uncompensated one shows the whole sky (the
// sun) changed. A large occluder: the compensated map shows the light it
// did not block as revealed (the sun), the uncompensated one only the
// occluder. DetectStage::Confirmed keeps what both show: the occluder, and
// nothing for the gain. The uncompensated map is the solve of y - y_ref itself.
TEST(PipelineGain, TheMapWithoutTheCompensationTellsAGainFromALargeOccluder) {
  SkyWorld w;
  const int m = w.model.kept_pixels(), n = w.model.kept_texels();
  ReferenceStage reference(FixedOptions(), m);
  for (int k = 0; k < kReference; ++k)
    reference.Collect(w.Frame(100 + k, 1, Eigen::VectorXd::Zero(n)), std::vector<std::uint8_t>(m, 1), 10);
  ASSERT_TRUE(reference.ready());
  SolveStage solve(&w.model, "test", RobustMode::kNone, 4);
  solve.Fold(reference.base_valid());
  FilterOptions none;
  none.kind = FilterOptions::Kind::kNone;
  FilterStage filter(w.model, 0, none);
  Eigen::VectorXd var_frame, var_common;
  reference.TexelVariances(filter.noise(), reference.PixelVariance(), &var_frame, &var_common);
  filter.SetVariances(var_frame, var_common);
  Eigen::MatrixXd ref_map;
  ASSERT_TRUE(solve.SolveLinear(reference.reference(), reference.reference_valid(), &ref_map));
  filter.SetReferenceMap(ref_map.col(0));
  ASSERT_TRUE(filter.has_uncompensated());
  const DetectStage detect(w.model, DetectionOptions{});
  const double threshold = DetectionThreshold(n, 1e-3);
  struct Maps {
    double gain = 1;
    std::vector<Blob> compensated, uncompensated, kept;
  };
  auto run = [&](const Eigen::MatrixXf& y) {
    std::vector<std::uint8_t> valid(static_cast<size_t>(m), 1);
    Maps out;
    const GainResult gain = MeasureGain(y, reference.reference(), valid, GainOptions{});
    out.gain = gain.gain;
    const SolveOutcome solved = solve.Solve(y, reference.reference(), gain.applied, &valid);
    EXPECT_TRUE(solved.ok) << solved.failure;
    filter.Update(solved.luminance, gain.applied - 1.0);
    const Eigen::VectorXd plain = testing::SolveWith(w.model, (y - reference.reference()).col(0).cast<double>());
    // (equal up to the float32 right-hand sides, which the condition number
    // of this model, about 1e4, amplifies: 1.2e-4 measured with clang -O1)
    EXPECT_LT((filter.uncompensated_mean() - plain).norm(), 1e-3 * plain.norm());
    out.compensated = detect.Detect(filter.mean(), filter.variance(), threshold);
    out.uncompensated = detect.Detect(filter.uncompensated_mean(), filter.variance(), threshold);
    out.kept = detect.Confirmed(out.compensated, filter.uncompensated_mean(), filter.variance(), threshold, 25);
    return out;
  };
  const Eigen::VectorXd nothing = Eigen::VectorXd::Zero(n);
  // A global gain of 10%.
  const Maps gain = run(w.Frame(1, 1.10, nothing));
  EXPECT_NEAR(gain.gain, 1.10, 0.005);
  EXPECT_TRUE(gain.compensated.empty());
  EXPECT_FALSE(gain.uncompensated.empty()) << "without compensation a gain change is the whole sky's";
  EXPECT_TRUE(gain.kept.empty());
  // A large occluder (60 deg around a texel 90 deg of azimuth from the sun, all its light).
  const int far = static_cast<int>(
      std::find(w.model.transport.kept_texels.begin(), w.model.transport.kept_texels.end(),
                w.model.transport.grid.Index(4, 4)) - w.model.transport.kept_texels.begin());
  const Maps occluder = run(w.Frame(2, 1, w.Occluder(far, 60, 1.0)));
  EXPECT_LT(occluder.gain, 0.99) << "the occluder must move the image's median, or this shows nothing";
  auto count = [](const std::vector<Blob>& blobs, int sign) {
    return std::count_if(blobs.begin(), blobs.end(), [&](const Blob& b) { return b.sign == sign; });
  };
  EXPECT_GE(count(occluder.compensated, +1), 1) << "compensating the occluder's gain shows revealed light";
  EXPECT_EQ(count(occluder.kept, +1), 0);
  ASSERT_GE(count(occluder.kept, -1), 1);
  const Eigen::Vector3d centre = w.model.transport.grid.CenterDirection(4, 4);
  const double centre_az = std::atan2(centre.y(), centre.x()) * 180 / kPi,
               centre_el = 90 - std::acos(centre.z()) * 180 / kPi;
  EXPECT_LT(AngularDistanceDeg(occluder.kept.front().azimuth_deg, occluder.kept.front().elevation_deg, centre_az,
                               centre_el),
            30);
  // A compact occluder under a 3% gain: in both maps, kept.
  const Maps both = run(w.Frame(3, 1.03, w.Occluder(far, 12, 1.0)));
  EXPECT_GE(count(both.kept, -1), 1);
}

// Why a coarse scale: a matched filter gains the more, the larger the
// change. Expected z (the noise-free map over its propagated sd) of the same
// change at smoothing 0 and 20 deg: a 50 deg cap gains far more than one
// texel (which the fine scale localises better).
TEST(PipelineScales, TheCoarseScaleGainsMostOnALargeChange) {
  SkyWorld w;
  const int n = w.model.kept_texels();
  FilterOptions none;
  none.kind = FilterOptions::Kind::kNone;
  FilterStage fine(w.model, 0, none), coarse(w.model, 20, none);
  const Eigen::VectorXd pixel_var = Eigen::VectorXd::Constant(w.model.kept_pixels(), 1e-6);
  auto peak_z = [&](FilterStage& f, const Eigen::VectorXd& change) {
    const Eigen::VectorXd map = f.Smooth(testing::SolveWith(w.model, testing::Forward(w.model, change)));
    const Eigen::VectorXd sd = f.noise().Variance(pixel_var).cwiseSqrt();
    double best = 0;
    for (Eigen::Index i = 0; i < map.size(); ++i) best = std::max(best, std::abs(map[i]) / sd[i]);
    return best;
  };
  const int far = static_cast<int>(
      std::find(w.model.transport.kept_texels.begin(), w.model.transport.kept_texels.end(),
                w.model.transport.grid.Index(4, 4)) - w.model.transport.kept_texels.begin());
  const Eigen::VectorXd large = w.Occluder(far, 50, 0.05), compact = Eigen::VectorXd::Unit(n, far) * -0.05;
  const double large_ratio = peak_z(coarse, large) / peak_z(fine, large);
  const double compact_ratio = peak_z(coarse, compact) / peak_z(fine, compact);
  std::printf("coarse / fine peak z: large change %.2f, compact change %.2f\n", large_ratio, compact_ratio);
  EXPECT_GT(large_ratio, 2.0);
  EXPECT_GT(large_ratio, 1.5 * compact_ratio);
}

// The coarse scale's blobs join the fine ones unless a fine blob of the same
// sign is near.
TEST(PipelineScales, MergeScalesKeepsOneBlobPerChange) {
  auto blob = [](double az, double el, int sign) {
    Blob b;
    b.azimuth_deg = az;
    b.elevation_deg = el;
    b.sign = sign;
    return b;
  };
  const std::vector<Blob> fine = {blob(10, 20, -1)};
  const std::vector<Blob> merged =
      MergeScales(fine, {blob(25, 20, -1), blob(25, 20, +1), blob(120, 20, -1)}, 40);
  ASSERT_EQ(merged.size(), 3u);
  EXPECT_EQ(merged[0].azimuth_deg, 10);
  EXPECT_EQ(merged[1].sign, +1);
  EXPECT_EQ(merged[2].azimuth_deg, 120);
}

}  // namespace
}  // namespace umbra

namespace umbra {
namespace {

// Fold removes the reference's unusable pixels from the model's systems in
// place and Restore adds them back, with no copy of the systems kept: the
// folded solve is the solve without those pixels, the restored model solves
// as the original did (to rounding).
TEST(PipelineSolve, FoldAndRestoreChangeTheSystemsInPlaceAndBack) {
  World w = MakeWorld();
  const Model original = w.model;
  const int m = w.model.kept_pixels();
  std::vector<std::uint8_t> ref_valid(static_cast<size_t>(m), 1);
  for (int i : {5, 77, 400, 1599}) ref_valid[static_cast<size_t>(i)] = 0;
  SolveStage solve(&w.model, "test", RobustMode::kNone, 4);
  const std::uint64_t v0 = solve.version();
  solve.Fold(ref_valid);
  EXPECT_NE(solve.version(), v0);
  ASSERT_EQ(solve.folded().size(), static_cast<size_t>(m));
  EXPECT_EQ(std::count(solve.folded().begin(), solve.folded().end(), 1), 4);
  const Eigen::MatrixXf y = Frame(w, 3);
  // Folded: the original model's exact exclusion of those pixels (the
  // folded model gets them as the pipeline passes them: zero, valid).
  Eigen::MatrixXf y_folded = y;
  for (int i = 0; i < m; ++i)
    if (!ref_valid[static_cast<size_t>(i)]) y_folded.row(i).setZero();
  Eigen::MatrixXd folded_dx, excluded_dx;
  ASSERT_TRUE(SolveDifferential(w.model, y_folded, {}, &folded_dx).ok());
  ASSERT_TRUE(SolveDifferential(original, y, ref_valid, &excluded_dx).ok());
  EXPECT_LE((folded_dx - excluded_dx).norm(), 1e-9 * excluded_dx.norm());
  // Restored: B back to rounding, and the solves with it.
  solve.Restore();
  EXPECT_TRUE(solve.folded().empty());
  EXPECT_LE((w.model.systems[0].B - original.systems[0].B).norm(), 1e-13 * original.systems[0].B.norm());
  Eigen::MatrixXd restored_dx, original_dx;
  ASSERT_TRUE(SolveDifferential(w.model, y, {}, &restored_dx).ok());
  ASSERT_TRUE(SolveDifferential(original, y, {}, &original_dx).ok());
  EXPECT_LE((restored_dx - original_dx).norm(), 1e-9 * original_dx.norm());
  // Restore without a fold changes nothing; a second Fold is the first one.
  solve.Restore();
  EXPECT_LE((w.model.systems[0].B - original.systems[0].B).norm(), 1e-13 * original.systems[0].B.norm());
  solve.Fold(ref_valid);
  Eigen::MatrixXd again;
  ASSERT_TRUE(SolveDifferential(w.model, y_folded, {}, &again).ok());
  EXPECT_LE((again - folded_dx).norm(), 1e-9 * folded_dx.norm());
  // All but one pixel folded away (B is then little more than the
  // regulariser, still SPD), and back.
  solve.Restore();
  std::vector<std::uint8_t> almost_none(static_cast<size_t>(m), 0);
  almost_none[0] = 1;
  solve.Fold(almost_none);
  EXPECT_EQ(std::count(solve.folded().begin(), solve.folded().end(), 1), m - 1);
  solve.Restore();
  EXPECT_LE((w.model.systems[0].B - original.systems[0].B).norm(), 1e-12 * original.systems[0].B.norm());
}

}  // namespace
}  // namespace umbra
