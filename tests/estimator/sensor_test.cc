// The sensor model on flat frames: quantisation grids, Poisson and Gaussian
// noise statistics, clipping, vignetting, determinism, option checks.
#include "estimator/sensor.h"

#include <cmath>

#include <gtest/gtest.h>
#include <tbb/global_control.h>

namespace umbra {
namespace {

CameraModel Camera(int width, int height) {
  return MakeLookAtCamera({0, 0, 1}, {0, 0, 0}, width, height, 0.8 * width);
}

Eigen::MatrixXf Flat(int width, int height, float value, int channels = 3) {
  return Eigen::MatrixXf::Constant(static_cast<Eigen::Index>(width) * height, channels, value);
}

struct Moments {
  double mean = 0, variance = 0;
};

Moments MomentsOf(const Eigen::MatrixXf& m) {
  const double mean = m.cast<double>().mean();
  const double variance = (m.cast<double>().array() - mean).square().sum() / (m.size() - 1);
  return {mean, variance};
}

TEST(Sensor, QuantisesToTheBitDepthGrid) {
  const int w = 64, h = 4;
  Eigen::MatrixXf ramp(w * h, 3);
  for (Eigen::Index i = 0; i < ramp.rows(); ++i) ramp.row(i).setConstant(static_cast<float>(i) / (ramp.rows() - 1));
  for (int bits : {8, 12, 16})
    for (bool srgb : {false, true}) {
      SensorOptions options;
      options.bits = bits;
      options.srgb = srgb;
      const Eigen::MatrixXf out = ApplySensor(ramp, w, h, Camera(w, h), options);
      const double levels = std::ldexp(1.0, bits) - 1;
      for (Eigen::Index i = 0; i < out.rows(); ++i) {
        const double code = out(i, 0) * levels;
        EXPECT_NEAR(code, std::round(code), 1e-3 * (bits == 16 ? 8 : 1)) << bits << " bits, value " << i;
        const double v = ramp(i, 0);
        const double expected = std::round((srgb ? LinearToSrgbCurve(v) : v) * levels) / levels;
        EXPECT_NEAR(out(i, 0), expected, 1e-6) << bits << " bits, srgb " << srgb << ", value " << v;
      }
      EXPECT_EQ(out.minCoeff(), 0.0f);
      EXPECT_EQ(out.maxCoeff(), 1.0f);
    }
  // Known sRGB points: 0.5 linear -> 0.7354 encoded, 0.0031308 -> 0.04045.
  EXPECT_NEAR(LinearToSrgbCurve(0.5), 0.735357, 1e-5);
  EXPECT_NEAR(LinearToSrgbCurve(0.0031308), 0.04045, 1e-5);
}

TEST(Sensor, ShotNoiseHasPoissonMeanAndVariance) {
  const int w = 128, h = 128;
  for (double photons_per_unit : {12.0, 400.0}) {  // mean counts 3 (inversion) and 100 (PTRS)
    SensorOptions options;
    options.bits = 0;
    options.photons_per_unit = photons_per_unit;
    const double value = 0.25;
    const Moments m = MomentsOf(ApplySensor(Flat(w, h, static_cast<float>(value)), w, h, Camera(w, h), options));
    EXPECT_NEAR(m.mean, value, 0.01 * value) << photons_per_unit;
    // Var(N / P) = value P / P^2 = value / P.
    EXPECT_NEAR(m.variance, value / photons_per_unit, 0.05 * value / photons_per_unit) << photons_per_unit;
  }
}

TEST(Sensor, ReadNoiseHasTheConfiguredSigma) {
  const int w = 128, h = 128;
  SensorOptions options;
  options.bits = 0;
  options.read_noise = 0.01;
  const Moments m = MomentsOf(ApplySensor(Flat(w, h, 0.5f), w, h, Camera(w, h), options));
  EXPECT_NEAR(m.mean, 0.5, 1e-3);
  EXPECT_NEAR(std::sqrt(m.variance), 0.01, 0.03 * 0.01);
}

TEST(Sensor, PoissonPlusGaussianVarianceAddsUp) {
  // A flat grey frame's measured mean and
  // variance match the configured model within 5%, also after 16-bit
  // quantisation (whose variance 1/(12 n^2) is negligible here).
  const int w = 128, h = 128;
  SensorOptions options;
  options.bits = 16;
  options.srgb = false;
  options.exposure = 0.5;
  options.photons_per_unit = 2000;
  options.read_noise = 0.005;
  const double value = 0.6 * options.exposure;
  const Moments m = MomentsOf(ApplySensor(Flat(w, h, 0.6f), w, h, Camera(w, h), options));
  const double expected = value / options.photons_per_unit + options.read_noise * options.read_noise;
  EXPECT_NEAR(m.mean, value, 0.002 * value);
  EXPECT_NEAR(m.variance, expected, 0.05 * expected);
}

TEST(Sensor, ClipsAtSaturationAndAtZero) {
  const int w = 16, h = 16;
  SensorOptions options;
  options.bits = 0;
  options.saturation = 0.8;
  EXPECT_EQ(ApplySensor(Flat(w, h, 2.0f), w, h, Camera(w, h), options).maxCoeff(), 0.8f);
  options.read_noise = 0.05;
  const Eigen::MatrixXf dark = ApplySensor(Flat(w, h, 0.0f), w, h, Camera(w, h), options);
  EXPECT_EQ(dark.minCoeff(), 0.0f);
  EXPECT_GT(dark.maxCoeff(), 0.0f);
  // Integer outputs clip at full scale whatever the saturation.
  options.read_noise = 0;
  options.saturation = 4.0;
  options.bits = 8;
  EXPECT_EQ(ApplySensor(Flat(w, h, 3.0f), w, h, Camera(w, h), options).maxCoeff(), 1.0f);
  // Non-finite and negative inputs are 0.
  Eigen::MatrixXf odd = Flat(w, h, 0.5f);
  odd(0, 0) = NAN;
  odd(1, 1) = -INFINITY;
  odd(2, 2) = -0.3f;
  const Eigen::MatrixXf out = ApplySensor(odd, w, h, Camera(w, h), options);
  EXPECT_TRUE(out.allFinite());
  EXPECT_EQ(out(0, 0), 0.0f);
  EXPECT_EQ(out(1, 1), 0.0f);
  EXPECT_EQ(out(2, 2), 0.0f);
}

TEST(Sensor, ExposureAndVignetting) {
  const int w = 101, h = 81;
  CameraModel camera = Camera(w, h);
  SensorOptions options;
  options.bits = 0;
  options.exposure = 0.5;
  options.vignetting = 1.0;
  const Eigen::MatrixXf out = ApplySensor(Flat(w, h, 0.8f, 1), w, h, camera, options);
  const int centre = 40 * w + 50;  // the principal point (cx = 50, cy = 40)
  EXPECT_NEAR(out(centre, 0), 0.4, 1e-6);
  const double x = (0 - camera.cx) / camera.fx, y = (0 - camera.cy) / camera.fy;
  const double cos2 = 1 / (1 + x * x + y * y);
  EXPECT_NEAR(out(0, 0), 0.4 * cos2 * cos2, 1e-6);
  options.vignetting = 0.5;
  const Eigen::MatrixXf half = ApplySensor(Flat(w, h, 0.8f, 1), w, h, camera, options);
  EXPECT_NEAR(half(0, 0), 0.4 * (0.5 + 0.5 * cos2 * cos2), 1e-6);
}

TEST(Sensor, DeterministicPerSeedAndThreadCount) {
  const int w = 64, h = 48;
  SensorOptions options;
  options.photons_per_unit = 300;
  options.read_noise = 0.01;
  options.bits = 12;
  options.seed = 9;
  Eigen::MatrixXf one, two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = ApplySensor(Flat(w, h, 0.3f), w, h, Camera(w, h), options);
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = ApplySensor(Flat(w, h, 0.3f), w, h, Camera(w, h), options);
  }
  EXPECT_TRUE(one == two);
  options.seed = 10;
  EXPECT_FALSE(one == ApplySensor(Flat(w, h, 0.3f), w, h, Camera(w, h), options));
}

TEST(Sensor, BadOptionsAndShapesAreRejected) {
  SensorOptions options;
  options.bits = 10;
  options.exposure = 0;
  options.vignetting = 2;
  options.read_noise = -1;
  options.photons_per_unit = -5;
  options.saturation = 0;
  EXPECT_EQ(options.Check().size(), 6u);
  try {
    ApplySensor(Flat(4, 4, 0.5f), 4, 4, Camera(4, 4), options);
    FAIL() << "bad options accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("bits must be 8, 12, 16 or 0"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ApplySensor(Flat(4, 4, 0.5f), 4, 4, Camera(8, 4), SensorOptions{}), std::invalid_argument);
  EXPECT_THROW(ApplySensor(Flat(4, 4, 0.5f), 5, 4, Camera(5, 4), SensorOptions{}), std::invalid_argument);
}


// PRNU: a fixed gain per pixel with the stated relative sigma, the same in
// every frame (whatever the noise seed), another for another pattern seed.
TEST(Sensor, PrnuIsAFixedPerPixelGainWithTheGivenSigma) {
  const int w = 128, h = 64;
  SensorOptions options;
  options.bits = 0;
  options.prnu = 0.02;
  const Eigen::MatrixXf flat = Flat(w, h, 0.5f);
  options.seed = 1;
  const Eigen::MatrixXf a = ApplySensor(flat, w, h, Camera(w, h), options);
  options.seed = 2;
  const Eigen::MatrixXf b = ApplySensor(flat, w, h, Camera(w, h), options);
  EXPECT_EQ((a - b).cwiseAbs().maxCoeff(), 0.0f) << "no per-frame noise: the pattern alone, identical";
  const Moments m = MomentsOf(a.col(0) / 0.5f);
  EXPECT_NEAR(m.mean, 1.0, 0.002);
  EXPECT_NEAR(std::sqrt(m.variance) / 0.02, 1.0, 0.05);
  EXPECT_EQ(a.col(0), a.col(2)) << "channels of a pixel share its gain";
  const Eigen::VectorXf gain = FixedPatternGain(w * h, options);
  EXPECT_NEAR((a.col(0) - 0.5f * gain).cwiseAbs().maxCoeff(), 0.0f, 1e-7f);
  options.pattern_seed = 9;
  const Eigen::MatrixXf c = ApplySensor(flat, w, h, Camera(w, h), options);
  EXPECT_GT((a - c).cwiseAbs().maxCoeff(), 0.01f);
  // With shot noise on top, the pattern still shows in the mean of many frames.
  options.pattern_seed = 1;
  options.photons_per_unit = 1e4;
  Eigen::MatrixXf sum = Eigen::MatrixXf::Zero(w * h, 3);
  for (std::uint64_t s = 1; s <= 16; ++s) {
    options.seed = s;
    sum += ApplySensor(flat, w, h, Camera(w, h), options);
  }
  const Eigen::VectorXf mean = sum.col(0) / 16.0f;
  const double corr = ((mean.array() - mean.mean()) * (gain.array() - gain.mean())).sum() /
                      std::sqrt((mean.array() - mean.mean()).square().sum() * (gain.array() - gain.mean()).square().sum());
  EXPECT_GT(corr, 0.9);
}

TEST(Sensor, HotPixelsSitAtFixedPositionsWithAHighDarkLevel) {
  const int w = 64, h = 32;
  SensorOptions options;
  options.bits = 0;
  options.hot_pixels = 12;
  options.hot_pixel_level = 0.3;
  const std::vector<int> hot = HotPixelIndices(w * h, options);
  ASSERT_EQ(hot.size(), 12u);
  for (size_t i = 1; i < hot.size(); ++i) EXPECT_LT(hot[i - 1], hot[i]) << "distinct and sorted";
  const Eigen::MatrixXf dark = Flat(w, h, 0.0f);
  for (std::uint64_t seed : {1, 2}) {
    options.seed = seed;
    const Eigen::MatrixXf out = ApplySensor(dark, w, h, Camera(w, h), options);
    int lit = 0;
    for (Eigen::Index p = 0; p < out.rows(); ++p)
      if (out(p, 1) > 0) ++lit;
    EXPECT_EQ(lit, 12);
    for (int p : hot) EXPECT_FLOAT_EQ(out(p, 1), 0.3f) << p;
  }
  options.pattern_seed = 5;
  EXPECT_NE(HotPixelIndices(w * h, options), hot);
  options.hot_pixels = w * h + 1;
  EXPECT_THROW(ApplySensor(dark, w, h, Camera(w, h), options), std::invalid_argument);
  options.hot_pixels = -1;
  EXPECT_FALSE(options.Check().empty());
}

TEST(Sensor, FlickerMultipliesTheSceneAndTheExposureAveragesIt) {
  const int w = 16, h = 8;
  SensorOptions options;
  options.bits = 0;
  options.flicker_depth = 0.2;
  options.flicker_hz = 100;
  const Eigen::MatrixXf flat = Flat(w, h, 0.5f);
  // Instantaneous, a quarter period in: the peak 1 + m.
  options.time_s = 0.0025;
  EXPECT_NEAR(FlickerFactor(options), 1.2, 1e-12);
  EXPECT_NEAR(ApplySensor(flat, w, h, Camera(w, h), options)(3, 0), 0.6f, 1e-6f);
  // A whole period of exposure averages it out; half a period from t = 0 gives 1 + 2 m / pi.
  options.exposure_time_s = 0.01;
  EXPECT_NEAR(FlickerFactor(options), 1.0, 1e-12);
  options.time_s = 0;
  options.exposure_time_s = 0.005;
  EXPECT_NEAR(FlickerFactor(options), 1.0 + 0.4 / 3.141592653589793, 1e-12);
  EXPECT_NEAR(ApplySensor(flat, w, h, Camera(w, h), options)(0, 2), 0.5f * (1.0f + 0.4f / 3.14159265f), 1e-6f);
  // Frames at 30 fps with a 1/120 s exposure sample the 100 Hz flicker at aliased phases: the level varies frame to frame.
  options.exposure_time_s = 1.0 / 120;
  double lo = 10, hi = 0;
  for (int k = 0; k < 10; ++k) {
    options.time_s = k / 30.0;
    const double f = FlickerFactor(options);
    lo = std::min(lo, f);
    hi = std::max(hi, f);
  }
  // The exposure averages the sine down to amplitude m sin(pi f T) / (pi f T) = 0.2 * 0.5 / (5 pi / 6) = 0.0382.
  const double amplitude = 0.2 * std::sin(3.141592653589793 * 100 / 120) / (3.141592653589793 * 100 / 120);
  EXPECT_GT(hi - lo, 1.3 * amplitude);
  EXPECT_LE(hi, 1 + amplitude + 1e-12);
  EXPECT_GE(lo, 1 - amplitude - 1e-12);
  options.flicker_depth = 1;
  EXPECT_FALSE(options.Check().empty());
}

}  // namespace
}  // namespace umbra
