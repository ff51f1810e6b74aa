// The simplex minimiser behind `umbra align` (estimator/nelder_mead.h):
// it finds the minimum of smooth functions to the stated tolerance, counts
// every evaluation it makes, and stops at its evaluation budget.
#include "estimator/nelder_mead.h"

#include <cmath>

#include <gtest/gtest.h>

namespace umbra {
namespace {

TEST(NelderMead, FindsTheMinimumOfAnAnisotropicQuadratic) {
  const Eigen::Vector3d centre(0.7, -2.5, 4.0);
  const Eigen::Vector3d weight(1.0, 10.0, 0.3);
  int calls = 0;
  auto f = [&](const Eigen::VectorXd& x) {
    ++calls;
    return (weight.array() * (x - centre).array().square()).sum() + 3.0;
  };
  const NelderMeadMinimum m = MinimizeNelderMead(f, Eigen::Vector3d::Zero(), 1.0, 1e-6, 5000);
  ASSERT_EQ(m.x.size(), 3);
  EXPECT_LT((m.x - centre).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_NEAR(m.f, 3.0, 1e-7);
  EXPECT_EQ(m.evaluations, calls);
  EXPECT_LT(m.evaluations, 5000);  // stopped by the tolerance, not the budget
}

TEST(NelderMead, FollowsTheRosenbrockValley) {
  auto f = [](const Eigen::VectorXd& x) { return std::pow(1 - x[0], 2) + 100 * std::pow(x[1] - x[0] * x[0], 2); };
  Eigen::VectorXd x0(2);
  x0 << -1.2, 1.0;
  const NelderMeadMinimum m = MinimizeNelderMead(f, x0, 0.5, 1e-8, 10000);
  EXPECT_NEAR(m.x[0], 1.0, 1e-3);
  EXPECT_NEAR(m.x[1], 1.0, 2e-3);
  EXPECT_LT(m.f, 1e-6);
}

TEST(NelderMead, StopsAtItsEvaluationBudget) {
  int calls = 0;
  auto f = [&](const Eigen::VectorXd& x) {
    ++calls;
    return x.squaredNorm();
  };
  Eigen::VectorXd x0 = Eigen::VectorXd::Constant(4, 100.0);
  const NelderMeadMinimum m = MinimizeNelderMead(f, x0, 1.0, 1e-12, 30);
  EXPECT_EQ(m.evaluations, calls);
  EXPECT_GE(m.evaluations, 30);
  EXPECT_LE(m.evaluations, 30 + 4);  // a shrink finishes its n evaluations
  EXPECT_LT(m.f, x0.squaredNorm());  // and it has still improved on the start
  EXPECT_DOUBLE_EQ(m.f, f(m.x));
}

}  // namespace
}  // namespace umbra
