// The regularised model, on hand-made transports (no Embree): its normal
// matrix B = A^T A + lambda_s s D^T D + lambda_r s I, s = mean(diag(A^T A)),
// its factorisation and condition estimate, and near-singular transports.
#include "tests/estimator/model_test_support.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/model.h"
#include "estimator/regularizer.h"
#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

using namespace model_test;  // the shared transports and reference formulas

// ---------------------------------------------------------------- B and factor

TEST(BuildChannelSystem, FormsTheRegularisedNormalMatrix) {
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, 150, 1);
  const Transport t = MakeTransport(kGrid, {A});
  for (auto [ls, lr] : {std::pair{1e-2, 1e-4}, std::pair{0.0, 1e-3}, std::pair{3.0, 0.0}, std::pair{0.5, 0.25}}) {
    Regularization reg;
    reg.lambda_s = ls;
    reg.lambda_r = lr;
    const ChannelSystem sys = BuildChannelSystem(A, kGrid, t.kept_texels, reg, "test");
    double s;
    const Eigen::MatrixXd want = ExpectedB(A, kGrid, t.kept_texels, ls, lr, &s);
    EXPECT_NEAR(sys.scale, s, 1e-12 * s);
    ASSERT_EQ(sys.B.rows(), kGrid.size());
    ASSERT_EQ(sys.B.cols(), kGrid.size());
    EXPECT_LE((sys.B - want).cwiseAbs().maxCoeff(), 1e-12 * want.cwiseAbs().maxCoeff()) << ls << " " << lr;
    // Symmetric to rounding (A^T A is a general product; the factor reads the lower triangle).
    EXPECT_LE((sys.B - sys.B.transpose()).cwiseAbs().maxCoeff(), 1e-15 * want.cwiseAbs().maxCoeff());
    // The factor reproduces B.
    ASSERT_EQ(sys.factor.kind, FactorKind::kLlt);
    const Eigen::MatrixXd L = sys.factor.L.triangularView<Eigen::Lower>();
    EXPECT_LE((L * L.transpose() - sys.B).norm(), 1e-12 * sys.B.norm());
    EXPECT_GT(sys.factor.rcond, 0);
    EXPECT_LE(sys.factor.rcond, 1);
  }
}

TEST(BuildChannelSystem, LambdasAreDimensionless) {
  // Scaling A by c scales B by c^2 exactly (the regulariser scales with s).
  const Eigen::MatrixXf A = DyadicMatrix(60, kGrid.size(), 2);
  std::vector<int> kept(kGrid.size());
  std::iota(kept.begin(), kept.end(), 0);
  Regularization reg;
  reg.lambda_s = 0.1;
  reg.lambda_r = 0.01;
  const ChannelSystem a = BuildChannelSystem(A, kGrid, kept, reg, "a");
  const ChannelSystem b = BuildChannelSystem(Eigen::MatrixXf(4.0f * A), kGrid, kept, reg, "4a");
  EXPECT_NEAR(b.scale, 16 * a.scale, 1e-12 * b.scale);
  EXPECT_LE((b.B - 16 * a.B).cwiseAbs().maxCoeff(), 1e-12 * b.B.cwiseAbs().maxCoeff());
  // The factor's condition does not depend on the scale.
  EXPECT_NEAR(b.factor.rcond, a.factor.rcond, 1e-6 * a.factor.rcond);
}

TEST(BuildChannelSystem, RejectsBadRegularisationAndZeroTransport) {
  const Eigen::MatrixXf A = DyadicMatrix(40, kGrid.size(), 3);
  std::vector<int> kept(kGrid.size());
  std::iota(kept.begin(), kept.end(), 0);
  Regularization zero;
  zero.lambda_s = 0;
  zero.lambda_r = 0;
  EXPECT_THROW(BuildChannelSystem(A, kGrid, kept, zero, "z"), std::invalid_argument);
  Regularization neg;
  neg.lambda_r = -1;
  EXPECT_THROW(BuildChannelSystem(A, kGrid, kept, neg, "n"), std::invalid_argument);
  Regularization nan;
  nan.lambda_s = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(BuildChannelSystem(A, kGrid, kept, nan, "n"), std::invalid_argument);
  EXPECT_THROW(BuildModel(MakeTransport(kGrid, {A}), SceneWith(0, 0)), std::invalid_argument);
  // A = 0: nothing to solve.
  EXPECT_THROW(BuildChannelSystem(Eigen::MatrixXf::Zero(40, kGrid.size()), kGrid, kept, Regularization{}, "zero"),
               NumericalError);
  // Non-finite transport.
  Eigen::MatrixXf bad = A;
  bad(3, 4) = kNaN;
  EXPECT_THROW(BuildChannelSystem(bad, kGrid, kept, Regularization{}, "nan"), NumericalError);
}

TEST(BuildModel, OneSystemPerChannelAndConditionEstimate) {
  const Eigen::MatrixXf r = DyadicMatrix(80, kGrid.size(), 4), g = DyadicMatrix(80, kGrid.size(), 5),
                        b = 0.5f * DyadicMatrix(80, kGrid.size(), 6);
  Scene scene = SceneWith(0.05, 1e-3);
  scene.hash = "abc123";
  const Model m = BuildModel(MakeTransport(kGrid, {r, g, b}), scene);
  ASSERT_EQ(m.systems.size(), 3u);
  EXPECT_EQ(m.kept_pixels(), 80);
  EXPECT_EQ(m.kept_texels(), kGrid.size());
  EXPECT_EQ(m.scene_hash, "abc123");
  EXPECT_FALSE(m.factor_note.empty());
  const Eigen::MatrixXf* As[3] = {&r, &g, &b};
  double worst = 0;
  for (int c = 0; c < 3; ++c) {
    const Eigen::MatrixXd want = ExpectedB(*As[c], kGrid, m.transport.kept_texels, 0.05, 1e-3);
    EXPECT_LE((m.systems[c].B - want).cwiseAbs().maxCoeff(), 1e-12 * want.cwiseAbs().maxCoeff()) << c;
    worst = std::max(worst, 1.0 / m.systems[c].factor.rcond);
  }
  EXPECT_DOUBLE_EQ(m.ConditionEstimate(), worst);
  // rcond is an estimate of 1 / (||B||_1 ||B^-1||_1): within a factor of 10 of the truth.
  const Eigen::MatrixXd& B0 = m.systems[0].B;
  const double cond1 = B0.cwiseAbs().colwise().sum().maxCoeff() *
                       B0.inverse().cwiseAbs().colwise().sum().maxCoeff();
  EXPECT_GT(m.systems[0].factor.rcond, 0.1 / cond1);
  EXPECT_LT(m.systems[0].factor.rcond, 10.0 / cond1);
}

TEST(BuildModel, WithRegularizationEqualsABuildAtTheNewLambdas) {
  const Eigen::MatrixXf r = LambertianMatrix(kGrid, 150, 7), g = LambertianMatrix(kGrid, 150, 8),
                        b = LambertianMatrix(kGrid, 150, 9);
  const Model weak = BuildModel(MakeTransport(kGrid, {r, g, b}), SceneWith(1e-2, 1e-4));
  const Model strong = BuildModel(MakeTransport(kGrid, {r, g, b}), SceneWith(1.0, 1e-2));
  const Model moved = WithRegularization(weak, Regularization{1.0, 1e-2});
  EXPECT_EQ(moved.regularization.lambda_s, 1.0);
  EXPECT_EQ(moved.regularization.lambda_r, 1e-2);
  ASSERT_EQ(moved.systems.size(), 3u);
  for (int c = 0; c < 3; ++c) {
    const Eigen::MatrixXd& want = strong.systems[c].B;
    EXPECT_LE((moved.systems[c].B - want).cwiseAbs().maxCoeff(), 1e-12 * want.cwiseAbs().maxCoeff()) << c;
    EXPECT_NEAR(moved.systems[c].factor.rcond, strong.systems[c].factor.rcond, 1e-6 * strong.systems[c].factor.rcond);
    EXPECT_DOUBLE_EQ(moved.systems[c].b_norm, moved.systems[c].B.norm());
  }
  EXPECT_NE(moved.factor_note, weak.factor_note);
  // And back again; the transport and its fixed-point copy are untouched.
  const Model back = WithRegularization(moved, weak.regularization);
  EXPECT_LE((back.systems[0].B - weak.systems[0].B).cwiseAbs().maxCoeff(), 1e-12 * weak.systems[0].B.cwiseAbs().maxCoeff());
  EXPECT_EQ(back.compact_a.size(), 3u);
  Eigen::MatrixXf dy = Eigen::MatrixXf::Ones(150, 3);
  Eigen::MatrixXd x1, x2;
  ASSERT_TRUE(SolveDifferential(moved, dy, {}, &x1).ok());
  ASSERT_TRUE(SolveDifferential(strong, dy, {}, &x2).ok());
  EXPECT_LE(RelErr(x1, x2), 1e-9);
  // Bad lambdas are refused like the scene's.
  EXPECT_THROW(WithRegularization(weak, Regularization{0, 0}), std::invalid_argument);
  EXPECT_THROW(WithRegularization(weak, Regularization{-1, 1e-2}), std::invalid_argument);
}

TEST(FactorSpd, LltSolvesToBackwardErrorOfDoublePrecision) {
  for (int n : {5, 64, 200}) {
    const Eigen::MatrixXd B = RandomSpd(n, 10 + n, 0.1 * n);
    std::string note;
    const Factor f = FactorSpd(B, "spd", &note);
    EXPECT_EQ(f.kind, FactorKind::kLlt);
    EXPECT_NE(note.find("LLT"), std::string::npos) << note;
    const Eigen::MatrixXd b = RandomMatrix(n, 3, 99);
    Eigen::MatrixXd x = b;
    f.SolveInPlace(&x);
    const double backward = (B * x - b).norm() / (B.norm() * x.norm() + b.norm());
    EXPECT_LE(backward, 1e-12) << "n = " << n;
    // Forward error against an independent solver, bounded by the condition number.
    const Eigen::MatrixXd ref = B.ldlt().solve(b);
    EXPECT_LE(RelErr(x, ref), 1e-13 / f.rcond) << "n = " << n;
  }
}

TEST(FactorSpd, RcondThreshold) {
  // A diagonal matrix with condition 1e14 is accepted, 1e16 refused.
  Eigen::MatrixXd ok = Eigen::MatrixXd::Identity(4, 4);
  ok(2, 2) = 1e-14;
  const Factor f = FactorSpd(ok, "ok");
  EXPECT_NEAR(f.rcond, 1e-14, 1e-16);
  Eigen::MatrixXd bad = Eigen::MatrixXd::Identity(4, 4);
  bad(2, 2) = 1e-16;
  try {
    FactorSpd(bad, "tiny pivot");
    ADD_FAILURE() << "expected NumericalError";
  } catch (const NumericalError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("tiny pivot"), std::string::npos) << msg;
    EXPECT_NE(msg.find("lambda_r"), std::string::npos) << msg;
  }
}

TEST(FactorSpd, IndefiniteMatrixThrowsNamingLambdaR) {
  // The LLT-success / LDLT-fallback-success case needs a matrix that is
  // positive definite to LDLT's pivoted arithmetic yet fails plain Cholesky
  // with rcond >= 1e-15, which cannot be built reliably. The fallback's
  // refusal paths and the LDLT solve (below) are tested instead.
  Eigen::MatrixXd B = RandomSpd(30, 7, 1.0);
  B(12, 12) = -5.0;  // no longer positive definite
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(B);
  ASSERT_LT(eig.eigenvalues().minCoeff(), 0);
  try {
    FactorSpd(B, "indefinite system");
    ADD_FAILURE() << "expected NumericalError";
  } catch (const NumericalError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("lambda_r"), std::string::npos) << msg;
    EXPECT_NE(msg.find("indefinite system"), std::string::npos) << msg;
  }
  // Negative definite, too.
  EXPECT_THROW(FactorSpd(-Eigen::MatrixXd::Identity(5, 5), "neg"), NumericalError);
}

TEST(FactorSpd, SingularMatrixThrows) {
  // Rank-deficient B = A^T A with duplicate columns (lambda_r = lambda_s = 0 is
  // refused by Check, so FactorSpd is called directly).
  Eigen::MatrixXd A = RandomMatrix(50, 20, 3);
  A.col(7) = A.col(3);
  A.col(15) = A.col(3);
  const Eigen::MatrixXd B = A.transpose() * A;
  try {
    FactorSpd(B, "singular system");
    ADD_FAILURE() << "expected NumericalError";
  } catch (const NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("lambda_r"), std::string::npos) << e.what();
  }
  // Rank one, and exactly zero.
  const Eigen::VectorXd v = RandomMatrix(6, 1, 4);
  EXPECT_THROW(FactorSpd(v * v.transpose(), "rank one"), NumericalError);
  EXPECT_THROW(FactorSpd(Eigen::MatrixXd::Zero(6, 6), "zero"), NumericalError);
  // Non-finite entries.
  Eigen::MatrixXd inf = Eigen::MatrixXd::Identity(3, 3);
  inf(1, 2) = inf(2, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(FactorSpd(inf, "inf"), NumericalError);
}

TEST(Factor, LdltSolveMatchesInverse) {
  // A well-conditioned SPD matrix whose diagonal is far from sorted, so
  // Eigen's pivoting permutes.
  const int n = 40;
  Eigen::MatrixXd B = RandomSpd(n, 21, 1.0);
  for (int i = 0; i < n; ++i) {
    const double w = 1.0 + 10.0 * ((i * 7) % n);
    B.row(i) *= std::sqrt(w);
    B.col(i) *= std::sqrt(w);
  }
  Eigen::LDLT<Eigen::MatrixXd> ldlt(B);
  ASSERT_EQ(ldlt.info(), Eigen::Success);
  Factor f;
  f.kind = FactorKind::kLdlt;
  f.L = ldlt.matrixL();
  f.d = ldlt.vectorD();
  f.transpositions = ldlt.transpositionsP().indices();
  f.rcond = ldlt.rcond();
  // Pivoting is really exercised.
  bool permuted = false;
  for (int i = 0; i < n; ++i) permuted |= f.transpositions(i) != i;
  ASSERT_TRUE(permuted);
  const Eigen::MatrixXd b = RandomMatrix(n, 4, 22);
  Eigen::MatrixXd x = b;
  f.SolveInPlace(&x);
  const Eigen::MatrixXd ref = B.inverse() * b;
  EXPECT_LE(RelErr(x, ref), 1e-10);
  EXPECT_LE((B * x - b).norm() / (B.norm() * x.norm()), 1e-13);
  // And the same factor kind/solve for a single column.
  Eigen::MatrixXd x1 = b.col(2);
  f.SolveInPlace(&x1);
  EXPECT_LE(RelErr(x1, ref.col(2)), 1e-10);
  // An LLT factor built by hand solves the same system.
  Factor g;
  g.kind = FactorKind::kLlt;
  g.L = B.llt().matrixL();
  Eigen::MatrixXd x2 = b;
  g.SolveInPlace(&x2);
  EXPECT_LE(RelErr(x2, ref), 1e-10);
}

// ---------------------------------------------------------- near-singular

TEST(Model, TinyRidgeOnRankDeficientTransportIsFiniteOrRefused) {
  const int m = 100;
  Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 91);
  A.col(10) = A.col(3);
  A.col(11) = A.col(3);
  A.col(50) = A.col(49);
  const Scene scene = SceneWith(0.0, 1e-12);
  bool built = false, refused = false;
  Model model;
  try {
    model = BuildModel(MakeTransport(kGrid, {A}), scene);
    built = true;
  } catch (const NumericalError& e) {
    refused = true;
    EXPECT_NE(std::string(e.what()).find("lambda_r"), std::string::npos) << e.what();
  }
  EXPECT_NE(built, refused);
  if (built) {
    EXPECT_TRUE(std::isfinite(model.ConditionEstimate()));
    for (const ChannelSystem& s : model.systems) {
      EXPECT_TRUE(s.B.allFinite());
      EXPECT_TRUE(s.factor.L.allFinite());
    }
    Eigen::MatrixXd dx;
    const SolveStatus st = SolveDifferential(model, IntegerFrame(m, 3, 92), {}, &dx);
    EXPECT_TRUE(st.ok()) << st.message;
    EXPECT_TRUE(dx.allFinite());
    // Duplicate columns get equal shares (the ridge picks the minimum-norm
    // split), to the few digits a condition number near 1e15 leaves.
    EXPECT_NEAR(dx(3, 0), dx(10, 0), 1e-2 * dx.cwiseAbs().maxCoeff());
    // With excluded pixels, too.
    std::vector<std::uint8_t> valid(m, 1);
    valid[0] = valid[1] = 0;
    const SolveStatus st2 = SolveDifferential(model, IntegerFrame(m, 3, 93), valid, &dx);
    EXPECT_TRUE(st2.ok() || st2.code == SolveCode::kSingular) << st2.message;
    EXPECT_TRUE(dx.allFinite());
  }
}

TEST(Model, MoreTexelsThanPixelsNeedsTheRegulariser) {
  // M < N: A^T A is singular; the ridge alone makes B invertible.
  const int m = 40;
  const Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 95);
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(0.0, 1e-3));
  Eigen::MatrixXd dx;
  const Eigen::MatrixXf dy = IntegerFrame(m, 1, 96);
  ASSERT_TRUE(SolveDifferential(model, dy, {}, &dx).ok());
  const Eigen::MatrixXd B = ExpectedB(A, kGrid, model.transport.kept_texels, 0.0, 1e-3);
  EXPECT_LE(RelErr(dx, B.ldlt().solve(A.cast<double>().transpose() * dy.cast<double>())), 1e-9);
  // Ridge-regression identity: B^-1 A^T = A^T (A A^T + lambda I)^-1.
  const Eigen::MatrixXd a = A.cast<double>();
  const double lam = 1e-3 * model.systems[0].scale;
  Eigen::MatrixXd aat = a * a.transpose();
  aat.diagonal().array() += lam;
  EXPECT_LE(RelErr(dx, a.transpose() * aat.ldlt().solve(dy.cast<double>())), 1e-8);
}


}  // namespace
}  // namespace umbra
