#include "estimator/batched_product.h"

#include <cstring>
#include <random>

#include <Eigen/Core>
#include <gtest/gtest.h>

namespace umbra {
namespace {

Eigen::MatrixXf Random(Eigen::Index rows, Eigen::Index cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  Eigen::MatrixXf m(rows, cols);
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) m(i, j) = normal(rng);
  return m;
}

bool BitEqual(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0;
}

// Rows not a multiple of the chunk nor of 16, texels not a multiple of 4:
// every partial block is exercised.
TEST(ReproducibleTransposeTimes, MatchesDoubleProduct) {
  const Eigen::MatrixXf A = Random(2 * kProductChunkRows + 37, 23, 1), Y = Random(A.rows(), 5, 2);
  Eigen::MatrixXd z;
  ReproducibleTransposeTimes(A, Y, &z);
  const Eigen::MatrixXd exact = A.cast<double>().transpose() * Y.cast<double>();
  ASSERT_EQ(z.rows(), 23);
  ASSERT_EQ(z.cols(), 5);
  // float products and lane sums over 64 terms: a few 1e-7 of sum |a||y|
  const Eigen::MatrixXd bound = A.cwiseAbs().cast<double>().transpose() * Y.cwiseAbs().cast<double>();
  EXPECT_LE(((z - exact).array() / bound.array()).abs().maxCoeff(), 1e-6);
}

// The property the batched replay rests on: a column's result is the same
// bits alone, in a batch of any size, at any position and with threads.
TEST(ReproducibleTransposeTimes, ColumnIndependentOfBatch) {
  const Eigen::MatrixXf A = Random(3 * kProductChunkRows + 5, 41, 3), Y = Random(A.rows(), 13, 4);
  Eigen::MatrixXd all, threaded;
  ReproducibleTransposeTimes(A, Y, &all);
  ReproducibleTransposeTimes(A, Y, &threaded, true);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    Eigen::MatrixXd one, pair;
    ReproducibleTransposeTimes(A, Y.col(k), &one);
    EXPECT_TRUE(BitEqual(all.col(k), one.col(0))) << "column " << k;
    EXPECT_TRUE(BitEqual(threaded.col(k), one.col(0))) << "column " << k << " (threads)";
    const Eigen::Index other = (k + 1) % Y.cols();
    Eigen::MatrixXf two(Y.rows(), 2);
    two << Y.col(other), Y.col(k);
    ReproducibleTransposeTimes(A, two, &pair);
    EXPECT_TRUE(BitEqual(pair.col(1), one.col(0))) << "column " << k << " second of two";
  }
}

TEST(ReproducibleTransposeTimes, RefusesMismatchedRows) {
  Eigen::MatrixXd z;
  EXPECT_THROW(ReproducibleTransposeTimes(Eigen::MatrixXf::Ones(10, 3), Eigen::MatrixXf::Ones(9, 1), &z),
               std::invalid_argument);
}

}  // namespace
}  // namespace umbra
