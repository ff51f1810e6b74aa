// Fixed16Matrix (estimator/fixed16.h): the 16-bit copy of an operator that
// the per-frame products stream. Its product must equal the product of the
// decoded matrix, stay within the stated rounding bound of the float matrix,
// and handle every shape (row counts that are not a multiple of the SIMD
// width, column counts that are not a multiple of the 8-column block).
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/fixed16.h"

namespace umbra {
namespace {

Eigen::MatrixXf RandomMatrix(int rows, int cols, std::uint64_t seed, bool signed_entries) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(signed_entries ? -1.0f : 0.0f, 1.0f);
  Eigen::MatrixXf a(rows, cols);
  for (int j = 0; j < cols; ++j) {
    const float column_scale = std::pow(10.0f, static_cast<float>(j % 7) - 3.0f);  // 1e-3 .. 1e3
    for (int i = 0; i < rows; ++i) a(i, j) = column_scale * u(rng);
  }
  return a;
}

Eigen::VectorXf RandomVector(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n01;
  Eigen::VectorXf y(n);
  for (int i = 0; i < n; ++i) y(i) = n01(rng);
  return y;
}

TEST(Fixed16Matrix, EntriesAreWithinAStepAndTheirErrorsDoNotAccumulate) {
  const Eigen::MatrixXf a = RandomMatrix(37, 11, 1, true);
  const Fixed16Matrix q(a);
  ASSERT_EQ(q.rows(), 37);
  ASSERT_EQ(q.cols(), 11);
  for (int j = 0; j < a.cols(); ++j) {
    const double step = Fixed16Matrix::kRelativeStep * a.col(j).cwiseAbs().maxCoeff();
    double partial = 0;
    for (int i = 0; i < a.rows(); ++i) {
      const double error = q.Decoded(i, j) - a(i, j);
      EXPECT_LE(std::fabs(error), step * 1.0001) << i << ", " << j;
      partial += error;
      // Error diffusion: every partial sum within half a step.
      EXPECT_LE(std::fabs(partial), 0.5 * step * 1.001 + 1e-6 * std::fabs(a(i, j))) << i << ", " << j;
    }
  }
}

TEST(Fixed16Matrix, RoundingOfARepeatedValueDoesNotAddUp) {
  // A column that repeats one value (open ground seeing the same sky): plain
  // rounding would repeat one error 20000 times (0.3 steps each here). The
  // sums are taken in double over the decoded entries, so that only the
  // rounding is measured (the float product is tested below).
  const int rows = 20000;
  Eigen::MatrixXf a(rows, 2);
  a.col(0).setConstant(0.123456789f);
  a(0, 0) = 1.0f;  // sets the scale: 0.1234... is 4045.3 steps
  a.col(1).setLinSpaced(rows, 0.01f, 0.02f);
  const Fixed16Matrix q(a);
  for (int j = 0; j < 2; ++j) {
    double decoded = 0, exact = 0;
    for (int i = 0; i < rows; ++i) {
      decoded += q.Decoded(i, j);
      exact += a(i, j);
    }
    const double step = Fixed16Matrix::kRelativeStep * a.col(j).cwiseAbs().maxCoeff();
    EXPECT_LE(std::fabs(decoded - exact), 0.5 * step * 1.001) << "column " << j;
  }
}

TEST(Fixed16Matrix, ProductEqualsTheDecodedMatrixsProductForEveryShape) {
  // Rows around multiples of 16 (the AVX-512 width) and 8, columns around
  // multiples of 8 (the column block).
  for (int rows : {1, 7, 8, 15, 16, 17, 31, 33, 100}) {
    for (int cols : {1, 3, 7, 8, 9, 16, 17}) {
      const Eigen::MatrixXf a = RandomMatrix(rows, cols, 100 + rows * 31 + cols, true);
      const Fixed16Matrix q(a);
      Eigen::MatrixXd decoded(rows, cols);
      for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) decoded(i, j) = q.Decoded(i, j);
      const Eigen::VectorXf y = RandomVector(rows, 7 + rows);
      Eigen::VectorXf z(cols);
      q.TransposeTimes(y.data(), z.data());
      const Eigen::VectorXd want = decoded.transpose() * y.cast<double>();
      for (int j = 0; j < cols; ++j) {
        // Float accumulation of `rows` terms: well within 1e-5 of sum |a| |y|.
        const double magnitude = decoded.col(j).cwiseAbs().dot(y.cast<double>().cwiseAbs());
        EXPECT_LE(std::fabs(z(j) - want(j)), 1e-5 * magnitude + 1e-30) << rows << " x " << cols << ", column " << j;
      }
    }
  }
}

// A x (the forward product that replaces the float A once it is released,
// estimator/model.h ReleaseFloatTransport): the decoded matrix's product to
// float accumulation, for every shape, with zero entries of x skipped, and
// several columns at once; DecodedRows are the decoded entries.
TEST(Fixed16Matrix, ForwardProductEqualsTheDecodedMatrixsProduct) {
  for (int rows : {1, 7, 16, 17, 100}) {
    for (int cols : {1, 3, 4, 5, 8, 9, 17}) {
      const Eigen::MatrixXf a = RandomMatrix(rows, cols, 300 + rows * 31 + cols, true);
      const Fixed16Matrix q(a);
      Eigen::MatrixXd decoded(rows, cols);
      for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) decoded(i, j) = q.Decoded(i, j);
      Eigen::MatrixXf x(cols, 2);
      x.col(0) = RandomVector(cols, 11 + cols);
      x.col(1) = RandomVector(cols, 13 + cols);
      x(0, 1) = 0.0f;  // a skipped column
      Eigen::MatrixXf y;
      q.Times(x, &y);
      ASSERT_EQ(y.rows(), rows);
      ASSERT_EQ(y.cols(), 2);
      const Eigen::MatrixXd want = decoded * x.cast<double>();
      const Eigen::MatrixXd magnitude = decoded.cwiseAbs() * x.cast<double>().cwiseAbs();
      for (int k = 0; k < 2; ++k)
        for (int i = 0; i < rows; ++i)
          EXPECT_LE(std::fabs(y(i, k) - want(i, k)), 1e-5 * magnitude(i, k) + 1e-30)
              << rows << " x " << cols << ", row " << i << ", column " << k;
      // And within the stated bound of the float matrix's own product: one
      // step of each column's largest entry per term.
      const Eigen::VectorXd exact = a.cast<double>() * x.col(0).cast<double>();
      Eigen::VectorXd bound = Eigen::VectorXd::Zero(rows);
      for (int j = 0; j < cols; ++j)
        bound.array() += std::fabs(x(j, 0)) * a.col(j).cwiseAbs().maxCoeff() * Fixed16Matrix::kRelativeStep;
      for (int i = 0; i < rows; ++i)
        EXPECT_LE(std::fabs(y(i, 0) - exact(i)), bound(i) + 1e-5 * magnitude(i, 0) + 1e-30) << rows << " x " << cols;
      const std::vector<int> pick = {rows - 1, 0};
      const Eigen::MatrixXd picked = q.DecodedRows(pick);
      EXPECT_EQ(picked.row(0), decoded.row(rows - 1));
      EXPECT_EQ(picked.row(1), decoded.row(0));
    }
  }
  const Fixed16Matrix q(RandomMatrix(5, 3, 9, true));
  EXPECT_THROW(q.DecodedRows({5}), std::invalid_argument);
  Eigen::MatrixXf y;
  EXPECT_THROW(q.Times(Eigen::MatrixXf::Ones(4, 1), &y), std::invalid_argument);
}

TEST(Fixed16Matrix, ProductIsWithinTheRoundingBoundOfTheFloatMatrix) {
  const int rows = 16384 + 5, cols = 45;
  const Eigen::MatrixXf a = RandomMatrix(rows, cols, 3, false);
  const Eigen::VectorXf y = RandomVector(rows, 4);
  const Fixed16Matrix q(a);
  Eigen::MatrixXf z;
  q.TransposeTimes(y, &z);
  const Eigen::VectorXd exact = a.cast<double>().transpose() * y.cast<double>();
  double worst_ratio = 0;
  for (int j = 0; j < cols; ++j) {
    // |z_j - exact_j| <= s_j * sum |y| (each entry within one step)
    //                  + float accumulation (1e-5 of sum |a| |y|).
    const double largest = a.col(j).cwiseAbs().maxCoeff();
    const double bound = Fixed16Matrix::kRelativeStep * largest * y.cwiseAbs().sum() +
                         1e-5 * a.col(j).cast<double>().cwiseAbs().dot(y.cast<double>().cwiseAbs());
    EXPECT_LE(std::fabs(z(j, 0) - exact(j)), bound) << "column " << j;
    worst_ratio = std::max(worst_ratio, std::fabs(z(j, 0) - exact(j)) / bound);
  }
  // Rounding errors of independent entries add like a random walk: far
  // below the worst case. If this fails, the product is systematically off.
  EXPECT_LT(worst_ratio, 0.1);
}

TEST(Fixed16Matrix, RelativeErrorMeasuresHowFaithfulTheCopyIs) {
  // Entries of similar size: about one step / sqrt(3) relative.
  Eigen::MatrixXf even = Eigen::MatrixXf::Constant(1000, 4, 1.0f) + 0.1f * Eigen::MatrixXf::Random(1000, 4);
  const Fixed16Matrix q(even);
  EXPECT_GT(q.relative_error(), 0.1 * Fixed16Matrix::kRelativeStep);
  EXPECT_LT(q.relative_error(), Fixed16Matrix::kRelativeStep);
  // One entry 1e4 times the rest of its column: the rest keep ~2 bits, and
  // the whole-matrix measure shows it although the spike dominates ||A||.
  Eigen::MatrixXf spiky = even;
  spiky.row(3) *= 1e4f;
  const Fixed16Matrix s(spiky);
  EXPECT_GT(s.relative_error(), 10 * q.relative_error());
  double error2 = 0, norm2 = 0;
  for (int j = 0; j < 4; ++j)
    for (int i = 0; i < 1000; ++i) {
      if (i == 3) continue;
      error2 += std::pow(s.Decoded(i, j) - spiky(i, j), 2);
      norm2 += std::pow(spiky(i, j), 2);
    }
  EXPECT_GT(std::sqrt(error2 / norm2), 1e3 * q.relative_error()) << "the ordinary entries lost their precision";
  EXPECT_EQ(Fixed16Matrix(Eigen::MatrixXf::Zero(5, 2)).relative_error(), 0.0);
}

TEST(Fixed16Matrix, RepresentableEntriesAreExact) {
  // Integers with a column maximum of 32767 are stored exactly; with integer
  // y the float sums below 2^24 are exact too.
  Eigen::MatrixXf a(40, 9);
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> k(-300, 300);
  for (int j = 0; j < a.cols(); ++j) {
    for (int i = 0; i < a.rows(); ++i) a(i, j) = static_cast<float>(k(rng));
    a(j, j) = 32767.0f;
  }
  Eigen::VectorXf y(40);
  for (int i = 0; i < 40; ++i) y(i) = static_cast<float>(i % 5 - 2);
  const Fixed16Matrix q(a);
  Eigen::VectorXf z(9);
  q.TransposeTimes(y.data(), z.data());
  const Eigen::VectorXf want = a.transpose() * y;
  for (int j = 0; j < 9; ++j) EXPECT_EQ(z(j), want(j)) << "column " << j;
}

TEST(Fixed16Matrix, ZeroColumnsAndEmptyMatrices) {
  Eigen::MatrixXf a = Eigen::MatrixXf::Ones(20, 3);
  a.col(1).setZero();
  const Fixed16Matrix q(a);
  Eigen::MatrixXf z;
  q.TransposeTimes(Eigen::VectorXf::Ones(20), &z);
  EXPECT_FLOAT_EQ(z(0, 0), 20.0f);
  EXPECT_EQ(z(1, 0), 0.0f);
  EXPECT_TRUE(Fixed16Matrix().empty());
  EXPECT_GT(q.bytes(), 0u);
}

// A column whose largest entry is a denormal so small that largest / 32767
// underflows to 0 (UBSan: NaN cast to int16 before the fix) is stored as zero.
TEST(Fixed16Matrix, ColumnsTooSmallForAScaleAreZero) {
  Eigen::MatrixXf a = Eigen::MatrixXf::Ones(20, 3);
  a.col(1).setConstant(1e-44f);
  a(4, 1) = 0.0f;
  const Fixed16Matrix q(a);
  Eigen::MatrixXf z;
  q.TransposeTimes(Eigen::VectorXf::Ones(20), &z);
  EXPECT_FLOAT_EQ(z(0, 0), 20.0f);
  EXPECT_EQ(z(1, 0), 0.0f);
  EXPECT_FLOAT_EQ(z(2, 0), 20.0f);
  EXPECT_TRUE(std::isfinite(q.relative_error()));
}

TEST(Fixed16Matrix, BadInputThrowsNamingTheProblem) {
  Eigen::MatrixXf a = Eigen::MatrixXf::Ones(4, 2);
  a(2, 1) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(Fixed16Matrix{a}, std::invalid_argument);
  const Fixed16Matrix q(Eigen::MatrixXf::Ones(4, 2));
  Eigen::MatrixXf z;
  try {
    q.TransposeTimes(Eigen::MatrixXf::Ones(5, 1), &z);
    FAIL() << "a vector of the wrong length was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("5 rows"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace umbra
