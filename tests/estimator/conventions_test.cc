// Pins the equirectangular env-map conventions of estimator/conventions.h:
// where the axes land, texel bounds, exact solid angles and uniform sampling.
#include <cmath>
#include <random>
#include <type_traits>

#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"

namespace umbra {
namespace {

constexpr double kTight = 1e-12;

void ExpectNear3(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double tol) {
  EXPECT_NEAR(a.x(), b.x(), tol) << "a = " << a.transpose() << ", b = " << b.transpose();
  EXPECT_NEAR(a.y(), b.y(), tol) << "a = " << a.transpose() << ", b = " << b.transpose();
  EXPECT_NEAR(a.z(), b.z(), tol) << "a = " << a.transpose() << ", b = " << b.transpose();
}

int RowOf(const EnvGrid& g, const Eigen::Vector3d& d) {
  int r, c;
  g.TexelOf(d, &r, &c);
  return r;
}
int ColOf(const EnvGrid& g, const Eigen::Vector3d& d) {
  int r, c;
  g.TexelOf(d, &r, &c);
  return c;
}

TEST(Conventions, VersionExistsAndIsPositive) {
  static_assert(std::is_same_v<decltype(kConventionsVersion), const int>);
  static_assert(kConventionsVersion >= 1);
  EXPECT_GE(kConventionsVersion, 1);
  EXPECT_DOUBLE_EQ(kPi, std::acos(-1.0));
}

TEST(Conventions, DefaultGridIs32x64RowMajor) {
  EnvGrid g;
  EXPECT_EQ(g.height, 32);
  EXPECT_EQ(g.width, 64);
  EXPECT_EQ(g.size(), 32 * 64);
  EXPECT_EQ(g.Index(0, 0), 0);
  EXPECT_EQ(g.Index(0, 63), 63);
  EXPECT_EQ(g.Index(1, 0), 64);
  EXPECT_EQ(g.Index(31, 63), 32 * 64 - 1);
}

TEST(Conventions, ZenithInRowZeroNadirInLastRow) {
  for (const EnvGrid g : {EnvGrid{32, 64}, EnvGrid{16, 32}, EnvGrid{7, 13}}) {
    EXPECT_EQ(RowOf(g, Eigen::Vector3d::UnitZ()), 0);
    EXPECT_EQ(RowOf(g, -Eigen::Vector3d::UnitZ()), g.height - 1);
    // Near-zenith directions at any azimuth stay in row 0; near-nadir in the last row.
    for (int k = 0; k < 8; ++k) {
      const double phi = 2 * kPi * k / 8;
      EXPECT_EQ(RowOf(g, AnglesToDirection(1e-3, phi)), 0);
      EXPECT_EQ(RowOf(g, AnglesToDirection(kPi - 1e-3, phi)), g.height - 1);
    }
    // Row 0's top edge is the zenith, the last row's bottom edge the nadir.
    EXPECT_EQ(g.ThetaEdge(0), 0.0);
    EXPECT_NEAR(g.ThetaEdge(g.height), kPi, kTight);
    ExpectNear3(g.DirectionUniform(0, 3 % g.width, 0.0, 0.37), Eigen::Vector3d::UnitZ(), kTight);
    ExpectNear3(g.DirectionUniform(g.height - 1, 5 % g.width, 1.0, 0.81), -Eigen::Vector3d::UnitZ(), kTight);
    // Centre of row 0 points up, of the last row down.
    EXPECT_GT(g.CenterDirection(0, 0).z(), 0.5);
    EXPECT_LT(g.CenterDirection(g.height - 1, 0).z(), -0.5);
  }
}

TEST(Conventions, PlusXAtLeftEdgeOfColumnZeroOnTheHorizon) {
  for (const EnvGrid g : {EnvGrid{32, 64}, EnvGrid{16, 32}}) {
    const int h2 = g.height / 2;
    EXPECT_EQ(g.PhiEdge(0), 0.0);
    EXPECT_NEAR(g.ThetaEdge(h2), kPi / 2, kTight);
    // The corner (row H/2, col 0) is +X, and so is the bottom-left corner of (H/2-1, 0).
    ExpectNear3(AnglesToDirection(g.ThetaEdge(h2), g.PhiEdge(0)), Eigen::Vector3d::UnitX(), kTight);
    ExpectNear3(g.DirectionUniform(h2, 0, 0.0, 0.0), Eigen::Vector3d::UnitX(), kTight);
    ExpectNear3(g.DirectionUniform(h2 - 1, 0, 1.0, 0.0), Eigen::Vector3d::UnitX(), kTight);
    // And the right edge of the last column is +X again (azimuth wraps at 2 pi).
    ExpectNear3(g.DirectionUniform(h2, g.width - 1, 0.0, 1.0), Eigen::Vector3d::UnitX(), kTight);
    // Just above the horizon: row H/2-1; just below: row H/2.
    const double e = 1e-6;
    EXPECT_EQ(RowOf(g, Eigen::Vector3d(1, 0, e)), h2 - 1);
    EXPECT_EQ(RowOf(g, Eigen::Vector3d(1, 0, -e)), h2);
    // Just towards +Y: column 0; just towards -Y: the last column.
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(1, e, 0)), 0);
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(1, -e, 0)), g.width - 1);
    EXPECT_EQ(ColOf(g, Eigen::Vector3d::UnitX()), 0);
  }
}

TEST(Conventions, PlusYInColumnQuarterMinusXInColumnHalf) {
  for (const EnvGrid g : {EnvGrid{32, 64}, EnvGrid{16, 32}}) {
    const double e = 1e-6;
    const int q = g.width / 4, h = g.width / 2;
    EXPECT_NEAR(g.PhiEdge(q), kPi / 2, kTight);
    EXPECT_NEAR(g.PhiEdge(h), kPi, kTight);
    EXPECT_NEAR(g.PhiEdge(g.width), 2 * kPi, kTight);
    // phi is counter-clockwise seen from above: from +X towards +Y.
    EXPECT_EQ(ColOf(g, Eigen::Vector3d::UnitY()), q);
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(-e, 1, 0)), q);      // phi just above pi/2
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(e, 1, 0)), q - 1);   // phi just below pi/2
    EXPECT_EQ(ColOf(g, -Eigen::Vector3d::UnitX()), h);
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(-1, -e, 0)), h);     // phi just above pi
    EXPECT_EQ(ColOf(g, Eigen::Vector3d(-1, e, 0)), h - 1);  // phi just below pi
    EXPECT_EQ(ColOf(g, -Eigen::Vector3d::UnitY()), 3 * g.width / 4);
    ExpectNear3(g.DirectionUniform(g.height / 2, q, 0.0, 0.0), Eigen::Vector3d::UnitY(), kTight);
    ExpectNear3(g.DirectionUniform(g.height / 2, h, 0.0, 0.0), -Eigen::Vector3d::UnitX(), kTight);
    // The centre of a column in the first quadrant has x > 0 and y > 0.
    const Eigen::Vector3d c = g.CenterDirection(g.height / 2, 1);
    EXPECT_GT(c.x(), 0);
    EXPECT_GT(c.y(), 0);
  }
}

TEST(Conventions, TexelEdgesAndCorners) {
  const EnvGrid g{32, 64};
  for (int i = 0; i <= g.height; ++i) EXPECT_NEAR(g.ThetaEdge(i), i * kPi / g.height, kTight);
  for (int j = 0; j <= g.width; ++j) EXPECT_NEAR(g.PhiEdge(j), j * 2 * kPi / g.width, kTight);
  for (int i : {0, 5, 15, 16, 31})
    for (int j : {0, 7, 16, 32, 63}) {
      const double t0 = g.ThetaEdge(i), t1 = g.ThetaEdge(i + 1);
      const double p0 = g.PhiEdge(j), p1 = g.PhiEdge(j + 1);
      ExpectNear3(g.DirectionUniform(i, j, 0, 0), AnglesToDirection(t0, p0), kTight);
      ExpectNear3(g.DirectionUniform(i, j, 1, 0), AnglesToDirection(t1, p0), kTight);
      ExpectNear3(g.DirectionUniform(i, j, 0, 1), AnglesToDirection(t0, p1), kTight);
      ExpectNear3(g.DirectionUniform(i, j, 1, 1), AnglesToDirection(t1, p1), kTight);
      // The explicit formula d = (sin th cos ph, sin th sin ph, cos th).
      const Eigen::Vector3d d(std::sin(t0) * std::cos(p0), std::sin(t0) * std::sin(p0), std::cos(t0));
      ExpectNear3(g.DirectionUniform(i, j, 0, 0), d, kTight);
      // Centre: midpoint in theta and phi.
      ExpectNear3(g.CenterDirection(i, j), AnglesToDirection(0.5 * (t0 + t1), 0.5 * (p0 + p1)), kTight);
      // Every sample lies inside its texel.
      for (double a : {0.1, 0.5, 0.9})
        for (double b : {0.1, 0.5, 0.9}) {
          double th, ph;
          DirectionToAngles(g.DirectionUniform(i, j, a, b), &th, &ph);
          EXPECT_GT(th, t0);
          EXPECT_LT(th, t1);
          EXPECT_GT(ph, p0);
          EXPECT_LT(ph, p1);
          int r, c;
          g.TexelOf(g.DirectionUniform(i, j, a, b), &r, &c);
          EXPECT_EQ(r, i);
          EXPECT_EQ(c, j);
        }
    }
}

TEST(Conventions, DirectionsAreUnitVectors) {
  const EnvGrid g{16, 32};
  for (int i = 0; i < g.height; ++i)
    for (int j = 0; j < g.width; ++j) {
      EXPECT_NEAR(g.CenterDirection(i, j).norm(), 1.0, kTight);
      EXPECT_NEAR(g.DirectionUniform(i, j, 0.3, 0.7).norm(), 1.0, kTight);
    }
}

TEST(Conventions, CenterDirectionRoundTripsThroughTexelOf) {
  for (const EnvGrid g : {EnvGrid{32, 64}, EnvGrid{16, 32}}) {
    int mismatches = 0;
    for (int i = 0; i < g.height; ++i)
      for (int j = 0; j < g.width; ++j) {
        int r = -1, c = -1;
        g.TexelOf(g.CenterDirection(i, j), &r, &c);
        if (r != i || c != j) {
          ++mismatches;
          ADD_FAILURE() << "texel (" << i << ", " << j << ") centre maps to (" << r << ", " << c << ") on "
                        << g.height << "x" << g.width;
        }
        // TexelOf does not require a normalised direction.
        g.TexelOf(3.5 * g.CenterDirection(i, j), &r, &c);
        EXPECT_EQ(r, i);
        EXPECT_EQ(c, j);
      }
    EXPECT_EQ(mismatches, 0);
  }
}

TEST(Conventions, TexelOfRandomDirectionsContainsThem) {
  const EnvGrid g{32, 64};
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  for (int k = 0; k < 20000; ++k) {
    const Eigen::Vector3d d(n01(rng), n01(rng), n01(rng));
    int r, c;
    g.TexelOf(d, &r, &c);
    ASSERT_GE(r, 0);
    ASSERT_LT(r, g.height);
    ASSERT_GE(c, 0);
    ASSERT_LT(c, g.width);
    double th, ph;
    DirectionToAngles(d, &th, &ph);
    EXPECT_GE(th, g.ThetaEdge(r) - 1e-12);
    EXPECT_LE(th, g.ThetaEdge(r + 1) + 1e-12);
    EXPECT_GE(ph, g.PhiEdge(c) - 1e-12);
    EXPECT_LE(ph, g.PhiEdge(c + 1) + 1e-12);
  }
}

TEST(Conventions, SolidAnglesSumToFourPi) {
  for (const EnvGrid g : {EnvGrid{32, 64}, EnvGrid{64, 128}, EnvGrid{7, 13}}) {
    double sum = 0;
    for (int i = 0; i < g.height; ++i)
      for (int j = 0; j < g.width; ++j) sum += g.SolidAngle(i);
    EXPECT_NEAR(sum, 4 * kPi, 1e-12) << g.height << "x" << g.width;
    for (int i = 0; i < g.height; ++i) {
      // Exact formula and north/south symmetry.
      const double expected =
          (2 * kPi / g.width) * (std::cos(i * kPi / g.height) - std::cos((i + 1) * kPi / g.height));
      EXPECT_NEAR(g.SolidAngle(i), expected, 1e-15);
      EXPECT_GT(g.SolidAngle(i), 0);
      EXPECT_NEAR(g.SolidAngle(i), g.SolidAngle(g.height - 1 - i), 1e-14);
    }
  }
}

TEST(Conventions, SolidAngleMatchesNumericalIntegral) {
  // Integral over theta of sin(theta) dtheta dphi by the midpoint rule, per row.
  const EnvGrid g{7, 13};
  for (int i = 0; i < g.height; ++i) {
    const int n = 20000;
    const double t0 = g.ThetaEdge(i), t1 = g.ThetaEdge(i + 1);
    double s = 0;
    for (int k = 0; k < n; ++k) s += std::sin(t0 + (k + 0.5) * (t1 - t0) / n);
    s *= (t1 - t0) / n * (2 * kPi / g.width);
    EXPECT_NEAR(g.SolidAngle(i), s, 1e-9);
  }
}

TEST(Conventions, UniformSamplesAreUniformInSolidAngle) {
  // With a, b uniform, a texel is sampled uniformly in solid angle: the mean of
  // cos(theta) is (c0 + c1) / 2 and that of cos^2 (c0^2 + c0 c1 + c1^2) / 3.
  // Sampling uniform in theta instead would give sin-weighted means that differ
  // by far more than the Monte Carlo error near the poles.
  const EnvGrid g{8, 16};
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const int n = 200000;
  for (int row : {0, 1, 3, 7}) {
    const double c0 = std::cos(g.ThetaEdge(row)), c1 = std::cos(g.ThetaEdge(row + 1));
    double m1 = 0, m2 = 0, mphi = 0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector3d d = g.DirectionUniform(row, 5, u01(rng), u01(rng));
      m1 += d.z();
      m2 += d.z() * d.z();
      double th, ph;
      DirectionToAngles(d, &th, &ph);
      mphi += ph;
    }
    m1 /= n;
    m2 /= n;
    mphi /= n;
    // Standard deviation of cos theta within a row is at most |c0 - c1| / sqrt(12).
    const double se = std::abs(c0 - c1) / std::sqrt(12.0) / std::sqrt(static_cast<double>(n));
    EXPECT_NEAR(m1, 0.5 * (c0 + c1), 5 * se) << "row " << row;
    EXPECT_NEAR(m2, (c0 * c0 + c0 * c1 + c1 * c1) / 3, 10 * se) << "row " << row;
    // The uniform-in-theta mean of cos theta, to show the check has teeth.
    const double t0 = g.ThetaEdge(row), t1 = g.ThetaEdge(row + 1);
    const double wrong = (std::sin(t1) - std::sin(t0)) / (t1 - t0);
    if (row == 0) {
      EXPECT_GT(std::abs(wrong - 0.5 * (c0 + c1)), 50 * se);
    }
    // Azimuth uniform across the column.
    EXPECT_NEAR(mphi, 0.5 * (g.PhiEdge(5) + g.PhiEdge(6)), 5 * (2 * kPi / g.width) / std::sqrt(12.0 * n));
  }
}

TEST(Conventions, StratifiedSamplesIntegrateOverTheSphere) {
  // Sum over texels of SolidAngle * mean f(samples) integrates f over the
  // sphere: int z^2 = 4pi/3, int x^2 = 4pi/3, int (x + 2)^2... use polynomials.
  const EnvGrid g{16, 32};
  const int s = 8;
  double iz2 = 0, ix2 = 0, iz = 0, ixy = 0, i1 = 0;
  for (int i = 0; i < g.height; ++i)
    for (int j = 0; j < g.width; ++j) {
      double fz2 = 0, fx2 = 0, fz = 0, fxy = 0;
      for (int a = 0; a < s; ++a)
        for (int b = 0; b < s; ++b) {
          const Eigen::Vector3d d = g.DirectionUniform(i, j, (a + 0.5) / s, (b + 0.5) / s);
          fz2 += d.z() * d.z();
          fx2 += d.x() * d.x();
          fz += d.z();
          fxy += d.x() * d.y();
        }
      const double w = g.SolidAngle(i) / (s * s);
      iz2 += w * fz2;
      ix2 += w * fx2;
      iz += w * fz;
      ixy += w * fxy;
      i1 += g.SolidAngle(i);
    }
  EXPECT_NEAR(i1, 4 * kPi, 1e-12);
  EXPECT_NEAR(iz2, 4 * kPi / 3, 1e-3);
  EXPECT_NEAR(ix2, 4 * kPi / 3, 1e-3);
  EXPECT_NEAR(iz, 0, 1e-9);
  EXPECT_NEAR(ixy, 0, 1e-9);
}

TEST(Conventions, AnglesDirectionRoundTrip) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> ut(1e-6, kPi - 1e-6), up(0.0, 2 * kPi);
  for (int k = 0; k < 10000; ++k) {
    const double th = ut(rng), ph = up(rng);
    const Eigen::Vector3d d = AnglesToDirection(th, ph);
    EXPECT_NEAR(d.norm(), 1.0, 1e-14);
    double th2, ph2;
    DirectionToAngles(d, &th2, &ph2);
    EXPECT_NEAR(th2, th, 1e-7);  // acos loses digits near the poles
    EXPECT_GE(ph2, 0.0);
    EXPECT_LT(ph2, 2 * kPi);
    // Compare azimuths modulo 2 pi.
    const double dphi = std::remainder(ph2 - ph, 2 * kPi);
    EXPECT_NEAR(dphi, 0.0, 1e-9);
    // acos near the poles: an ulp of z is ~1e-16 / sin(theta) in theta.
    ExpectNear3(AnglesToDirection(th2, ph2), d, 1e-10);
  }
  // Direction -> angles -> direction for random vectors of any length.
  std::normal_distribution<double> n01;
  for (int k = 0; k < 10000; ++k) {
    const Eigen::Vector3d v(n01(rng), n01(rng), n01(rng));
    double th, ph;
    DirectionToAngles(5.0 * v, &th, &ph);
    EXPECT_GE(th, 0.0);
    EXPECT_LE(th, kPi);
    EXPECT_GE(ph, 0.0);
    EXPECT_LT(ph, 2 * kPi);
    ExpectNear3(AnglesToDirection(th, ph), v.normalized(), 1e-9);
  }
}

TEST(Conventions, AxisAngles) {
  double th, ph;
  DirectionToAngles(Eigen::Vector3d::UnitX(), &th, &ph);
  EXPECT_NEAR(th, kPi / 2, kTight);
  EXPECT_NEAR(ph, 0.0, kTight);
  DirectionToAngles(Eigen::Vector3d::UnitY(), &th, &ph);
  EXPECT_NEAR(th, kPi / 2, kTight);
  EXPECT_NEAR(ph, kPi / 2, kTight);
  DirectionToAngles(-Eigen::Vector3d::UnitX(), &th, &ph);
  EXPECT_NEAR(ph, kPi, kTight);
  DirectionToAngles(-Eigen::Vector3d::UnitY(), &th, &ph);
  EXPECT_NEAR(ph, 1.5 * kPi, kTight);
  DirectionToAngles(Eigen::Vector3d::UnitZ(), &th, &ph);
  EXPECT_NEAR(th, 0.0, kTight);
  DirectionToAngles(-Eigen::Vector3d::UnitZ(), &th, &ph);
  EXPECT_NEAR(th, kPi, kTight);
  // A tiny negative y must give phi just below 2 pi (never 2 pi itself, never negative).
  DirectionToAngles(Eigen::Vector3d(1, -1e-300, 0), &th, &ph);
  EXPECT_GE(ph, 0.0);
  EXPECT_LT(ph, 2 * kPi);
}

}  // namespace
}  // namespace umbra
