// The environment light: lookup in the equirect convention, rotation, and
// importance sampling whose Sample and Pdf agree (normalisation, histogram,
// a single bright pixel, the black-map fallback).
#include "estimator/environment.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/random.h"

namespace umbra {
namespace {

// A positive map with structure in both angles and a colour cast.
std::vector<float> TestMap(int h, int w) {
  std::vector<float> data(static_cast<size_t>(h) * w * 3);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const double theta = kPi * (r + 0.5) / h, phi = 2 * kPi * (c + 0.5) / w;
      const double base = 0.2 + 1.5 * std::max(0.0, std::cos(theta)) + 0.8 * (1 + std::sin(3 * phi)) +
                          (r == 2 && c == 5 ? 40.0 : 0.0);
      for (int k = 0; k < 3; ++k) data[(static_cast<size_t>(r) * w + c) * 3 + k] = static_cast<float>(base * (1 + 0.3 * k));
    }
  return data;
}

Eigen::Vector3d UniformSphere(Random& rng) {
  const double z = 1 - 2 * rng.Uniform(), phi = 2 * kPi * rng.Uniform();
  const double r = std::sqrt(std::max(0.0, 1 - z * z));
  return {r * std::cos(phi), r * std::sin(phi), z};
}

TEST(EnvironmentLight, RadianceFollowsTheEquirectConvention) {
  // One bright pixel: row 3 of 8, column 5 of 16. Its centre direction reads
  // its value exactly (bilinear weights 1 at centres).
  const int h = 8, w = 16;
  std::vector<float> data(h * w, 0.0f);
  data[3 * w + 5] = 10.0f;
  const EnvironmentLight env(h, w, 1, data);
  const EnvGrid grid{h, w};
  EXPECT_FLOAT_EQ(env.Radiance(grid.CenterDirection(3, 5)).x(), 10.0f);
  EXPECT_FLOAT_EQ(env.Radiance(grid.CenterDirection(3, 5)).z(), 10.0f);  // grey replicated
  EXPECT_FLOAT_EQ(env.Radiance(grid.CenterDirection(3, 6)).x(), 0.0f);
  // Half-way between centres in phi: half the value.
  const Eigen::Vector3d halfway = AnglesToDirection(kPi * 3.5 / h, 2 * kPi * 6.0 / w);
  EXPECT_NEAR(env.Radiance(halfway).x(), 5.0f, 1e-5);
  // Nearest lookup: constant over the pixel.
  const EnvironmentLight nearest(h, w, 1, data, 0.0, EnvLookup::kNearest);
  EXPECT_FLOAT_EQ(nearest.Radiance(grid.DirectionUniform(3, 5, 0.9, 0.1)).x(), 10.0f);
  EXPECT_FLOAT_EQ(nearest.Radiance(grid.DirectionUniform(3, 6, 0.01, 0.01)).x(), 0.0f);
}

TEST(EnvironmentLight, BilinearWrapsInAzimuthAndClampsInTheta) {
  const int h = 4, w = 8;
  std::vector<float> data(h * w, 0.0f);
  for (int r = 0; r < h; ++r) data[r * w + 0] = 2.0f;  // column 0 (phi in [0, 45 deg])
  const EnvironmentLight env(h, w, 1, data);
  // phi = 0 lies between the centres of the last column and column 0.
  EXPECT_NEAR(env.Radiance(AnglesToDirection(kPi / 2 - 0.1, 0.0)).x(), 1.0f, 1e-5);
  // Near the zenith (above row 0's centre) the value is row 0's: clamped.
  EXPECT_NEAR(env.Radiance(AnglesToDirection(0.01, 2 * kPi * 0.5 / w)).x(), 2.0f, 1e-5);
}

TEST(EnvironmentLight, RotationMovesContentTowardsPositivePhi) {
  const int h = 8, w = 16;
  std::vector<float> data(h * w, 0.0f);
  data[4 * w + 0] = 1.0f;  // centre at phi = 11.25 deg, just below the horizon
  const EnvGrid grid{h, w};
  const EnvironmentLight rotated(h, w, 1, data, 90.0);
  // Content at phi moves to phi + 90 deg: column 0 now appears at column 4.
  EXPECT_FLOAT_EQ(rotated.Radiance(grid.CenterDirection(4, 4)).x(), 1.0f);
  EXPECT_FLOAT_EQ(rotated.Radiance(grid.CenterDirection(4, 0)).x(), 0.0f);
}

TEST(EnvironmentLight, PdfIntegratesToOneOverTheSphere) {
  const int h = 16, w = 32;
  for (double rotation : {0.0, 37.0}) {
    const EnvironmentLight env(h, w, 3, TestMap(h, w), rotation);
    Random rng(7, 0);
    const int n = 400000;
    double sum = 0;
    for (int i = 0; i < n; ++i) sum += env.Pdf(UniformSphere(rng));
    // MC estimate of integral pdf dw = 4 pi E[pdf] over uniform directions.
    EXPECT_NEAR(4 * kPi * sum / n, 1.0, 0.02) << "rotation " << rotation;
  }
}

TEST(EnvironmentLight, SampleAndPdfAgree) {
  const int h = 8, w = 16;
  const std::vector<float> data = TestMap(h, w);
  const EnvironmentLight env(h, w, 3, data, 0.0);
  const EnvironmentLight rotated(h, w, 3, data, 123.0);
  // Sampled pdf and radiance are what Pdf and Radiance say at that direction.
  Random check(3, 1);
  for (int i = 0; i < 2000; ++i) {
    const EnvSample s = rotated.Sample(check.Uniform(), check.Uniform());
    ASSERT_GT(s.pdf, 0);
    EXPECT_NEAR(s.dir.norm(), 1.0, 1e-12);
    EXPECT_NEAR(rotated.Pdf(s.dir), s.pdf, 1e-9 * s.pdf);
    EXPECT_TRUE(rotated.Radiance(s.dir).isApprox(s.radiance, 1e-6f));
  }
  // Histogram on a grid twice as fine as the map: the probability of a
  // sub-cell is the integral of Pdf over it, p(pixel) / 4 (the density is
  // uniform in (theta, phi) within a pixel), with p(pixel) ~ lum sin(theta).
  const EnvGrid fine{2 * h, 2 * w};
  std::vector<double> counts(fine.size(), 0.0);
  Random rng(11, 2);
  const int n = 1000000;
  for (int i = 0; i < n; ++i) {
    const EnvSample s = env.Sample(rng.Uniform(), rng.Uniform());
    int r, c;
    fine.TexelOf(s.dir, &r, &c);
    counts[fine.Index(r, c)] += 1;
  }
  double total_weight = 0;
  std::vector<double> weight(h * w);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const Eigen::Vector3f& p = env.Pixel(r, c);
      weight[r * w + c] = (0.2126 * p.x() + 0.7152 * p.y() + 0.0722 * p.z()) * std::sin(kPi * (r + 0.5) / h);
      total_weight += weight[r * w + c];
    }
  double chi2 = 0;
  for (int r = 0; r < fine.height; ++r)
    for (int c = 0; c < fine.width; ++c) {
      const double expected = n * weight[(r / 2) * w + c / 2] / total_weight / 4;
      // The same probability from Pdf: integral of Pdf sin(theta) dtheta dphi
      // over the sub-cell by the midpoint rule (exact: Pdf sin(theta) is
      // constant inside a pixel).
      const double t0 = fine.ThetaEdge(r), t1 = fine.ThetaEdge(r + 1);
      const double p0 = fine.PhiEdge(c), p1 = fine.PhiEdge(c + 1);
      double integral = 0;
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b) {
          const double theta = t0 + (a + 0.5) / 4 * (t1 - t0), phi = p0 + (b + 0.5) / 4 * (p1 - p0);
          integral += env.Pdf(AnglesToDirection(theta, phi)) * std::sin(theta);
        }
      integral *= (t1 - t0) * (p1 - p0) / 16;
      EXPECT_NEAR(integral * n, expected, 1e-6 * expected + 1e-9) << "cell " << r << "," << c;
      const double d = counts[fine.Index(r, c)] - expected;
      chi2 += d * d / expected;
      EXPECT_NEAR(counts[fine.Index(r, c)], expected, 5 * std::sqrt(expected) + 1) << "cell " << r << "," << c;
    }
  // 511 degrees of freedom: mean 511, sd 32.
  EXPECT_LT(chi2, 511 + 6 * 32);
}

TEST(EnvironmentLight, SingleBrightPixelIsSampledInItsDirection) {
  const int h = 32, w = 64, row = 5, col = 10;
  std::vector<float> data(h * w * 3, 0.0f);
  for (int k = 0; k < 3; ++k) data[(row * w + col) * 3 + k] = 100.0f;
  for (double rotation : {0.0, 90.0}) {
    const EnvironmentLight env(h, w, 3, data, rotation);
    const EnvGrid grid{h, w};
    const int shifted = (col + static_cast<int>(rotation / 360 * w)) % w;
    Random rng(5, 3);
    for (int i = 0; i < 1000; ++i) {
      const EnvSample s = env.Sample(rng.Uniform(), rng.Uniform());
      int r, c;
      grid.TexelOf(s.dir, &r, &c);
      ASSERT_EQ(r, row);
      ASSERT_EQ(c, shifted) << "rotation " << rotation;
      // Density of a single pixel: 1 / (dtheta dphi sin theta).
      double theta, phi;
      DirectionToAngles(s.dir, &theta, &phi);
      EXPECT_NEAR(s.pdf, h * w / (2 * kPi * kPi * std::sin(theta)), 1e-9 * s.pdf);
    }
    EXPECT_FLOAT_EQ(env.Radiance(grid.CenterDirection(row, shifted)).y(), 100.0f);
    EXPECT_EQ(env.Pdf(grid.CenterDirection(row + 1, shifted)), 0.0);
  }
}

TEST(EnvironmentLight, BlackMapFallsBackToUniformSphereSampling) {
  const EnvironmentLight env(4, 8, 3, std::vector<float>(4 * 8 * 3, 0.0f));
  EXPECT_TRUE(env.uniform_fallback());
  Random rng(1, 1);
  double z_sum = 0;
  for (int i = 0; i < 10000; ++i) {
    const EnvSample s = env.Sample(rng.Uniform(), rng.Uniform());
    EXPECT_NEAR(s.pdf, 1 / (4 * kPi), 1e-15);
    EXPECT_NEAR(s.dir.norm(), 1.0, 1e-12);
    EXPECT_EQ(s.radiance.maxCoeff(), 0.0f);
    z_sum += s.dir.z();
  }
  EXPECT_NEAR(z_sum / 10000, 0.0, 0.03);
  EXPECT_NEAR(env.Pdf(Eigen::Vector3d(0.3, -0.2, 0.9)), 1 / (4 * kPi), 1e-15);
}

TEST(EnvironmentLight, PolesAndExtremeUniformsNeverGiveNaN) {
  const EnvironmentLight env(8, 16, 3, TestMap(8, 16));
  for (double u1 : {0.0, 1e-300, 0.5, std::nextafter(1.0, 0.0), 1.0})
    for (double u2 : {0.0, 0.5, 1.0}) {
      const EnvSample s = env.Sample(u1, u2);
      EXPECT_TRUE(std::isfinite(s.pdf) && s.pdf >= 0) << u1 << " " << u2;
      EXPECT_TRUE(s.dir.allFinite() && s.radiance.allFinite());
    }
  EXPECT_EQ(env.Pdf(Eigen::Vector3d(0, 0, 1)), 0.0);
  EXPECT_EQ(env.Pdf(Eigen::Vector3d(0, 0, -1)), 0.0);
  EXPECT_TRUE(env.Radiance(Eigen::Vector3d(0, 0, -1)).allFinite());
}

TEST(EnvironmentLight, BadInputIsRejectedWithAReason) {
  EXPECT_THROW(EnvironmentLight(0, 8, 3, {}), std::invalid_argument);
  EXPECT_THROW(EnvironmentLight(2, 4, 2, std::vector<float>(16, 1.0f)), std::invalid_argument);
  EXPECT_THROW(EnvironmentLight(2, 4, 3, std::vector<float>(23, 1.0f)), std::invalid_argument);
  std::vector<float> bad(2 * 4 * 3, 1.0f);
  bad[7] = -1.0f;
  try {
    EnvironmentLight env(2, 4, 3, bad);
    FAIL() << "negative radiance accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(">= 0"), std::string::npos) << e.what();
  }
  bad[7] = NAN;
  EXPECT_THROW(EnvironmentLight(2, 4, 3, bad), std::invalid_argument);
  EXPECT_THROW(EnvironmentLight(2, 4, 3, std::vector<float>(24, 1.0f), INFINITY), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
