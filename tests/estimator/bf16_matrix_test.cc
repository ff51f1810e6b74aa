// bfloat16 storage (estimator/bf16_matrix.h): the rounding, and M v against
// the float product, in every remainder of the 8-row and 4-column blocks.
#include "estimator/bf16_matrix.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

#include "estimator/random.h"

namespace umbra {
namespace {

std::uint32_t Bits(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}

float FromBits(std::uint32_t u) {
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

TEST(Bfloat16, RoundsToNearestTiesToEven) {
  EXPECT_EQ(FromBfloat16(ToBfloat16(1.0f)), 1.0f);
  EXPECT_EQ(FromBfloat16(ToBfloat16(-2.5f)), -2.5f);
  EXPECT_EQ(FromBfloat16(ToBfloat16(0.0f)), 0.0f);
  // Halfway between 1 and 1 + 2^-7: ties to the even one, 1.
  EXPECT_EQ(FromBfloat16(ToBfloat16(FromBits(0x3F808000u))), 1.0f);
  // Halfway between 1 + 2^-7 (odd) and 1 + 2^-6: up to the even one.
  EXPECT_EQ(ToBfloat16(FromBits(0x3F818000u)), 0x3F82u);
  // Just above halfway: up.
  EXPECT_EQ(ToBfloat16(FromBits(0x3F808001u)), 0x3F81u);
  // Relative error at most 2^-8 (8 significant bits) over many magnitudes, subnormals aside.
  Random rng(7, 0);
  for (int i = 0; i < 100000; ++i) {
    const float x = static_cast<float>(std::exp(rng.Uniform() * 120 - 60));
    EXPECT_LE(std::abs(FromBfloat16(ToBfloat16(x)) - x), std::ldexp(x, -8)) << x;
  }
}

TEST(Bfloat16, KeepsInfinityAndNaNAndNeverOverflowsAFiniteValue) {
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_EQ(FromBfloat16(ToBfloat16(inf)), inf);
  EXPECT_EQ(FromBfloat16(ToBfloat16(-inf)), -inf);
  EXPECT_TRUE(std::isnan(FromBfloat16(ToBfloat16(std::numeric_limits<float>::quiet_NaN()))));
  // A NaN whose payload is only in the low 16 bits must not become infinity.
  EXPECT_TRUE(std::isnan(FromBfloat16(ToBfloat16(FromBits(0x7F800001u)))));
  const float big = std::numeric_limits<float>::max();
  EXPECT_TRUE(std::isfinite(FromBfloat16(ToBfloat16(big))));
  EXPECT_TRUE(std::isfinite(FromBfloat16(ToBfloat16(-big))));
  EXPECT_LT(FromBfloat16(ToBfloat16(-big)), 0);
  EXPECT_EQ(Bits(FromBfloat16(ToBfloat16(big))), 0x7F7F0000u);
}

TEST(Bf16Matrix, MultiplyMatchesTheFloatProductOfTheRoundedEntries) {
  Random rng(11, 0);
  for (const auto& [rows, cols] : {std::pair{1, 1}, std::pair{7, 3}, std::pair{8, 4}, std::pair{17, 9},
                                   std::pair{1088, 130}, std::pair{13, 0}}) {
    Eigen::MatrixXf m(rows, cols);
    for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(rng.Uniform() * 3);
    Eigen::VectorXf v(cols);
    for (int j = 0; j < cols; ++j) v[j] = (j % 5 == 2) ? 0.0f : static_cast<float>(rng.Uniform());  // some zero weights
    const Bf16Matrix b(m);
    ASSERT_EQ(b.rows(), rows);
    ASSERT_EQ(b.cols(), cols);
    EXPECT_EQ(b.bytes(), static_cast<std::size_t>(rows) * cols * 2);
    const Eigen::MatrixXf rounded = b.ToFloat();
    const Eigen::VectorXd want = rounded.cast<double>() * v.cast<double>();
    const Eigen::VectorXf got = b.Multiply(v);
    ASSERT_EQ(got.size(), rows);
    for (int i = 0; i < rows; ++i) EXPECT_NEAR(got[i], want[i], 1e-5 * (1 + std::abs(want[i]))) << rows << "x" << cols << " row " << i;
    // And within 2^-8 of the unrounded float product (non-negative terms).
    const Eigen::VectorXd exact = m.cast<double>() * v.cast<double>();
    for (int i = 0; i < rows; ++i) EXPECT_LE(std::abs(got[i] - exact[i]), 4e-3 * exact[i] + 1e-6);
  }
}

TEST(Bf16Matrix, AZeroWeightNeverMeetsItsColumn) {
  Eigen::MatrixXf m = Eigen::MatrixXf::Ones(9, 6);
  m.col(2).setConstant(std::numeric_limits<float>::infinity());
  const Bf16Matrix b(m);
  Eigen::VectorXf v = Eigen::VectorXf::Ones(6);
  v[2] = 0;
  const Eigen::VectorXf y = b.Multiply(v);
  EXPECT_TRUE(y.allFinite());
  EXPECT_FLOAT_EQ(y[8], 5.0f);
  EXPECT_THROW(b.Multiply(Eigen::VectorXf::Ones(5)), std::invalid_argument);
}

TEST(Bf16Matrix, SetColumnsRefusesABlockThatDoesNotFit) {
  Bf16Matrix b(4, 3);
  EXPECT_FLOAT_EQ(b(3, 2), 0.0f);
  b.SetColumns(1, Eigen::MatrixXf::Constant(4, 2, 0.5f));
  EXPECT_FLOAT_EQ(b(0, 0), 0.0f);
  EXPECT_FLOAT_EQ(b(3, 2), 0.5f);
  EXPECT_THROW(b.SetColumns(2, Eigen::MatrixXf::Ones(4, 2)), std::invalid_argument);
  EXPECT_THROW(b.SetColumns(0, Eigen::MatrixXf::Ones(3, 1)), std::invalid_argument);
}

}  // namespace
}  // namespace umbra
