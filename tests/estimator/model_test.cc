// The regularised model and its solves, on hand-made transports (no Embree):
//   B = A^T A + lambda_s s D^T D + lambda_r s I,  s = mean(diag(A^T A)),
//   dx = B^-1 A^T (dy over valid pixels),  x >= 0 by ADMM.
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

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

double RelErr(const Eigen::MatrixXd& got, const Eigen::MatrixXd& want) {
  return (got - want).norm() / std::max(want.norm(), 1e-300);
}

// A transport over all texels of `grid` and pixels 0..M-1.
Transport MakeTransport(const EnvGrid& grid, std::vector<Eigen::MatrixXf> A) {
  Transport t;
  t.grid = grid;
  t.channels = static_cast<int>(A.size());
  const auto m = static_cast<int>(A.front().rows());
  t.image_width = m;
  t.image_height = 1;
  t.kept_texels.resize(A.front().cols());
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  t.kept_pixels.resize(m);
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  t.A = std::move(A);
  return t;
}

Scene SceneWith(double lambda_s, double lambda_r) {
  Scene s;
  s.regularization.lambda_s = lambda_s;
  s.regularization.lambda_r = lambda_r;
  return s;
}

// Entries k/16 with k in 0..15: every float product and sum in A^T y (for
// small-integer y) and every double entry of A^T A is exact, so comparisons
// with a double reference test the solve itself, not float rounding.
Eigen::MatrixXf DyadicMatrix(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> k(0, 15);
  Eigen::MatrixXf a(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) a(i, j) = static_cast<float>(k(rng)) / 16.0f;
  return a;
}

Eigen::MatrixXf IntegerFrame(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> k(-8, 8);
  Eigen::MatrixXf y(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) y(i, j) = static_cast<float>(k(rng));
  return y;
}

// A Lambertian transport: pixel p is a surface point with normal n_p (upper
// hemisphere, albedo 0.5, no occlusion); A(p, t) = rho/pi * int_texel max(0, n.w) dw.
// Smooth and ill-conditioned, like a real transport.
Eigen::MatrixXf LambertianMatrix(const EnvGrid& grid, int pixels, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXf a(pixels, grid.size());
  const int s = 4;
  for (int p = 0; p < pixels; ++p) {
    Eigen::Vector3d n;
    do n = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized() + Eigen::Vector3d(0, 0, 0.3);
    while (n.norm() < 1e-3);
    n.normalize();
    for (int r = 0; r < grid.height; ++r)
      for (int c = 0; c < grid.width; ++c) {
        double sum = 0;
        for (int i = 0; i < s; ++i)
          for (int j = 0; j < s; ++j)
            sum += std::max(0.0, n.dot(grid.DirectionUniform(r, c, (i + 0.5) / s, (j + 0.5) / s)));
        a(p, grid.Index(r, c)) = static_cast<float>(0.5 / kPi * sum / (s * s) * grid.SolidAngle(r));
      }
  }
  return a;
}

Eigen::MatrixXd ExpectedB(const Eigen::MatrixXf& A, const EnvGrid& grid, const std::vector<int>& kept, double ls,
                          double lr, double* scale_out = nullptr) {
  const Eigen::MatrixXd a = A.cast<double>();
  Eigen::MatrixXd ata = a.transpose() * a;
  const double s = ata.diagonal().mean();
  if (scale_out) *scale_out = s;
  Eigen::MatrixXd B = ata + ls * s * SmoothnessGram(grid, kept);
  B.diagonal().array() += lr * s;
  return B;
}

Eigen::MatrixXd RandomSpd(int n, std::uint64_t seed, double ridge) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXd m(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) m(i, j) = n01(rng);
  Eigen::MatrixXd b = m * m.transpose();
  b.diagonal().array() += ridge;
  return b;
}

Eigen::MatrixXd RandomMatrix(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  Eigen::MatrixXd m(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) m(i, j) = n01(rng);
  return m;
}

const EnvGrid kGrid{8, 16};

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

// ------------------------------------------------------------ differential

// The tests with dyadic A and integer dy check the algebra to 1e-9: their
// float products are exact, while the fixed-point copy of A that the solve
// uses for well-conditioned models rounds A (tested separately below).
SolveOptions FloatProducts() {
  SolveOptions o;
  o.product = ProductPrecision::kFloat32;
  return o;
}

TEST(SolveDifferential, EqualsDirectFormula) {
  const int m = 200;
  const Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 31);
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-2, 1e-4));
  const Eigen::MatrixXf dy = IntegerFrame(m, 1, 32);
  Eigen::MatrixXd dx;
  const SolveStatus st = SolveDifferential(model, dy, {}, &dx, FloatProducts());
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(st.excluded_pixels, 0);
  EXPECT_TRUE(st.message.empty());
  ASSERT_EQ(dx.rows(), kGrid.size());
  ASSERT_EQ(dx.cols(), 1);
  const Eigen::MatrixXd B = ExpectedB(A, kGrid, model.transport.kept_texels, 1e-2, 1e-4);
  const Eigen::MatrixXd a = A.cast<double>();
  const Eigen::MatrixXd want = B.ldlt().solve(a.transpose() * dy.cast<double>());
  EXPECT_LE(RelErr(dx, want), 1e-9);
  // The normal equations hold.
  EXPECT_LE((B * dx - a.transpose() * dy.cast<double>()).norm() / (B.norm() * dx.norm()), 1e-12);
  // Linear: zero in, zero out; 2 dy -> 2 dx.
  Eigen::MatrixXd dx0, dx2;
  ASSERT_TRUE(SolveDifferential(model, Eigen::MatrixXf::Zero(m, 1), {}, &dx0, FloatProducts()).ok());
  EXPECT_EQ(dx0.cwiseAbs().maxCoeff(), 0.0);
  ASSERT_TRUE(SolveDifferential(model, Eigen::MatrixXf(2.0f * dy), {}, &dx2, FloatProducts()).ok());
  EXPECT_LE(RelErr(dx2, 2 * dx), 1e-12);
}

TEST(SolveDifferential, SmoothTransportMatchesDoubleReference) {
  // A realistic (smooth, ill-conditioned) transport: the frame product is in
  // float, so compare at a float-level tolerance.
  const int m = 300;
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, 33);
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-2, 1e-4));
  std::mt19937_64 rng(34);
  std::normal_distribution<float> n01;
  Eigen::MatrixXf dy(m, 1);
  for (int i = 0; i < m; ++i) dy(i) = 0.01f * n01(rng);
  Eigen::MatrixXd dx;
  ASSERT_TRUE(SolveDifferential(model, dy, {}, &dx).ok());
  const Eigen::MatrixXd B = ExpectedB(A, kGrid, model.transport.kept_texels, 1e-2, 1e-4);
  const Eigen::MatrixXd want = B.ldlt().solve(A.cast<double>().transpose() * dy.cast<double>());
  EXPECT_LE(RelErr(dx, want), 1e-4);
  EXPECT_TRUE(dx.allFinite());
}

TEST(SolveDifferential, PrecisionOfTheFrameProductFollowsTheCondition) {
  // kAuto: the fixed-point copy of A for well-conditioned models, float32
  // products in between, double accumulation for ill-conditioned ones.
  const int m = 300;
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, 35);
  const Model good = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1.0, 1e-1));
  const Model middle = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-3, 1e-5));
  const Model bad = BuildModel(MakeTransport(kGrid, {A}), SceneWith(0, 1e-9));
  ASSERT_GE(good.systems[0].factor.rcond, kFixed16Rcond);
  ASSERT_LT(middle.systems[0].factor.rcond, kFixed16Rcond);
  ASSERT_GE(middle.systems[0].factor.rcond, kDoubleAccumulationRcond);
  ASSERT_LT(bad.systems[0].factor.rcond, kDoubleAccumulationRcond);
  EXPECT_EQ(ResolvePrecision(good, 0, ProductPrecision::kAuto), ProductPrecision::kFixed16);
  EXPECT_EQ(ResolvePrecision(middle, 0, ProductPrecision::kAuto), ProductPrecision::kFloat32);
  EXPECT_EQ(ResolvePrecision(bad, 0, ProductPrecision::kAuto), ProductPrecision::kFloat64);
  // An explicit request is honoured; fixed point needs the compact copy.
  EXPECT_EQ(ResolvePrecision(bad, 0, ProductPrecision::kFloat32), ProductPrecision::kFloat32);
  Model stripped = good;
  stripped.compact_a.clear();
  EXPECT_EQ(ResolvePrecision(stripped, 0, ProductPrecision::kAuto), ProductPrecision::kFloat32);
  EXPECT_EQ(ResolvePrecision(stripped, 0, ProductPrecision::kFixed16), ProductPrecision::kFloat32);
  // A transport whose columns are dominated by one bright pixel (1e3 times
  // the rest) would keep too few bits of the others: float32 instead.
  Eigen::MatrixXf spiky = A;
  spiky.row(7) *= 1000.0f;
  const Model dominated = BuildModel(MakeTransport(kGrid, {spiky}), SceneWith(1.0, 1e-1));
  ASSERT_GE(dominated.systems[0].factor.rcond, kFixed16Rcond);
  EXPECT_GT(dominated.compact_a[0].relative_error(), kFixed16MaxRelativeError);
  EXPECT_LT(good.compact_a[0].relative_error(), kFixed16MaxRelativeError);
  EXPECT_EQ(ResolvePrecision(dominated, 0, ProductPrecision::kAuto), ProductPrecision::kFloat32);

  // The fixed-point solve against the exact one, on a noise-like frame (the
  // hard case: A^T dy cancels). Its rounding (~1e-5 of sum |A| |dy|) is
  // amplified by at most the condition number; the report's agreement
  // target is 1e-3.
  std::mt19937_64 rng(36);
  std::normal_distribution<float> n01;
  Eigen::MatrixXf dy(m, 1);
  for (int i = 0; i < m; ++i) dy(i) = 0.01f * n01(rng);
  const Eigen::MatrixXd B = ExpectedB(A, kGrid, good.transport.kept_texels, 1.0, 1e-1);
  const Eigen::MatrixXd want = B.ldlt().solve(A.cast<double>().transpose() * dy.cast<double>());
  Eigen::MatrixXd fixed, single;
  ASSERT_TRUE(SolveDifferential(good, dy, {}, &fixed).ok());
  ASSERT_TRUE(SolveDifferential(good, dy, {}, &single, FloatProducts()).ok());
  const double fixed_error = RelErr(fixed, want), float_error = RelErr(single, want);
  EXPECT_LE(fixed_error, 1e-3);
  EXPECT_LE(fixed_error, Fixed16Matrix::kRelativeStep * good.ConditionEstimate());
  EXPECT_LE(float_error, 1e-6);
  // Rounding A must show (else the fixed-point path was not taken).
  EXPECT_GT(fixed_error, float_error);
}

TEST(SolveDifferential, FrameChannelsShareOneTransportChannel) {
  const int m = 150;
  const Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 41);
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(0.1, 1e-3));
  const Eigen::MatrixXf dy = IntegerFrame(m, 3, 42);
  Eigen::MatrixXd dx;
  const SolveStatus st = SolveDifferential(model, dy, {}, &dx, FloatProducts());
  ASSERT_TRUE(st.ok()) << st.message;
  ASSERT_EQ(dx.cols(), 3);
  const Eigen::MatrixXd B = ExpectedB(A, kGrid, model.transport.kept_texels, 0.1, 1e-3);
  const Eigen::MatrixXd want = B.ldlt().solve(A.cast<double>().transpose() * dy.cast<double>());
  EXPECT_LE(RelErr(dx, want), 1e-9);
  for (int c = 0; c < 3; ++c) {
    Eigen::MatrixXd one;
    ASSERT_TRUE(SolveDifferential(model, dy.col(c), {}, &one, FloatProducts()).ok());
    ASSERT_EQ(one.cols(), 1);
    EXPECT_LE(RelErr(dx.col(c), one), 1e-12) << "channel " << c;
    EXPECT_LE(RelErr(dx.col(c), want.col(c)), 1e-9) << "channel " << c;
  }
  // Two frame channels also work with one transport channel.
  Eigen::MatrixXd two;
  ASSERT_TRUE(SolveDifferential(model, dy.leftCols(2), {}, &two, FloatProducts()).ok());
  EXPECT_LE(RelErr(two, want.leftCols(2)), 1e-9);
}

TEST(SolveDifferential, RgbTransportUsesEachChannelsSystem) {
  const int m = 120;
  std::vector<Eigen::MatrixXf> As = {DyadicMatrix(m, kGrid.size(), 51), DyadicMatrix(m, kGrid.size(), 52),
                                     DyadicMatrix(m, kGrid.size(), 53)};
  As[2] *= 0.25f;
  const Model model = BuildModel(MakeTransport(kGrid, As), SceneWith(1e-2, 1e-3));
  const Eigen::MatrixXf dy = IntegerFrame(m, 3, 54);
  Eigen::MatrixXd dx;
  ASSERT_TRUE(SolveDifferential(model, dy, {}, &dx, FloatProducts()).ok());
  for (int c = 0; c < 3; ++c) {
    const Eigen::MatrixXd B = ExpectedB(As[c], kGrid, model.transport.kept_texels, 1e-2, 1e-3);
    const Eigen::VectorXd want = B.ldlt().solve(As[c].cast<double>().transpose() * dy.col(c).cast<double>());
    EXPECT_LE(RelErr(dx.col(c), want), 1e-9) << "channel " << c;
  }
}

TEST(SolveDifferential, ExcludedPixelsAreRemovedExactly) {
  const int m = 200;
  const Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 61);
  const double ls = 1e-2, lr = 1e-4;
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(ls, lr));
  Eigen::MatrixXf dy = IntegerFrame(m, 3, 62);
  std::vector<std::uint8_t> valid(m, 1);
  std::vector<bool> excluded(m, false);
  for (int i : {0, 17, 18, 99, 150}) {  // saturated / invalid: garbage values
    valid[i] = 0;
    dy.row(i).setConstant(1e30f);
    excluded[i] = true;
  }
  dy(40, 1) = kNaN;  // non-finite in one channel: the whole pixel goes
  excluded[40] = true;
  dy(41, 0) = std::numeric_limits<float>::infinity();
  excluded[41] = true;
  dy.row(18).setConstant(kNaN);  // invalid and NaN
  dy(199, 2) = -std::numeric_limits<float>::infinity();
  excluded[199] = true;
  const int n_excluded = static_cast<int>(std::count(excluded.begin(), excluded.end(), true));

  Eigen::MatrixXd dx;
  const SolveStatus st = SolveDifferential(model, dy, valid, &dx, FloatProducts());
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(st.excluded_pixels, n_excluded);
  ASSERT_TRUE(dx.allFinite());

  // A model built from the kept rows only. The solve keeps the full model's
  // regularisation (model.h), i.e. lambda * s_full: rebuild with lambdas
  // rescaled by s_full / s_kept so that the regulariser is the same.
  std::vector<int> keep;
  for (int i = 0; i < m; ++i)
    if (!excluded[i]) keep.push_back(i);
  Eigen::MatrixXf A_keep(static_cast<Eigen::Index>(keep.size()), A.cols());
  Eigen::MatrixXf dy_keep(static_cast<Eigen::Index>(keep.size()), 3);
  for (size_t k = 0; k < keep.size(); ++k) {
    A_keep.row(static_cast<Eigen::Index>(k)) = A.row(keep[k]);
    dy_keep.row(static_cast<Eigen::Index>(k)) = dy.row(keep[k]);
  }
  ASSERT_TRUE(dy_keep.allFinite());
  const double s_full = model.systems[0].scale;
  const double s_keep = (A_keep.cast<double>().transpose() * A_keep.cast<double>()).diagonal().mean();
  const Model reduced =
      BuildModel(MakeTransport(kGrid, {A_keep}), SceneWith(ls * s_full / s_keep, lr * s_full / s_keep));
  Eigen::MatrixXd dx_reduced;
  ASSERT_TRUE(SolveDifferential(reduced, dy_keep, {}, &dx_reduced, FloatProducts()).ok());
  EXPECT_LE(RelErr(dx, dx_reduced), 1e-8);
  // And the direct formula.
  const Eigen::MatrixXd a = A_keep.cast<double>();
  Eigen::MatrixXd B = a.transpose() * a + ls * s_full * SmoothnessGram(kGrid, model.transport.kept_texels);
  B.diagonal().array() += lr * s_full;
  EXPECT_LE(RelErr(dx, B.ldlt().solve(a.transpose() * dy_keep.cast<double>())), 1e-9);
  // Changing an excluded pixel's value changes nothing.
  Eigen::MatrixXf dy2 = dy;
  dy2.row(0).setConstant(-3.0f);
  Eigen::MatrixXd dx2;
  ASSERT_TRUE(SolveDifferential(model, dy2, valid, &dx2, FloatProducts()).ok());
  EXPECT_EQ((dx2 - dx).cwiseAbs().maxCoeff(), 0.0);
}

// The Woodbury path, the refactor path and the full refactor of a model
// without those rows agree to 1e-8 for k = 1 .. 60 excluded pixels, on a
// realistic (Lambertian-like) transport; zeroing the right-hand side only is
// the documented approximation and differs.
TEST(SolveDifferential, WoodburyMatchesRefactorForManyExclusionCounts) {
  const int m = 400;
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, 71);
  const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-2, 1e-4));
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(m, 3);
  for (int k : {1, 4, 20, 60}) {
    std::vector<std::uint8_t> valid(m, 1);
    for (int j = 0; j < k; ++j) valid[(j * 37 + 11) % m] = 0;
    Eigen::MatrixXd woodbury, refactor, zeroed;
    const SolveStatus sw = SolveDifferential(model, dy, valid, &woodbury);
    ASSERT_TRUE(sw.ok()) << sw.message;
    EXPECT_EQ(sw.exclusion, Exclusion::kWoodbury) << "k = " << k;
    SolveOptions refactor_only;
    refactor_only.max_woodbury_rank = 0;
    const SolveStatus sr = SolveDifferential(model, dy, valid, &refactor, refactor_only);
    ASSERT_TRUE(sr.ok()) << sr.message;
    EXPECT_EQ(sr.exclusion, Exclusion::kRefactor);
    EXPECT_LE(RelErr(woodbury, refactor), 1e-8) << "k = " << k;
    SolveOptions zero_only = refactor_only;
    zero_only.refactor_above_rank = false;
    const SolveStatus sz = SolveDifferential(model, dy, valid, &zeroed, zero_only);
    ASSERT_TRUE(sz.ok());
    EXPECT_EQ(sz.exclusion, Exclusion::kZeroRhs);
    EXPECT_GT(RelErr(zeroed, refactor), 1e-6) << "zeroing the rhs should not be exact";
  }
  Eigen::MatrixXd dx;
  const SolveStatus none = SolveDifferential(model, dy, {}, &dx);
  EXPECT_EQ(none.exclusion, Exclusion::kNone);
}

// The normwise backward error of every solve path is measured and, in
// double on a well-posed system, stays below 1e-12 (after at most one step
// of iterative refinement); a stiff system (tiny ridge, no smoothing) is
// still solved to that bound.
TEST(SolveDifferential, BackwardErrorIsMeasuredAndBounded) {
  const int m = 400;
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, 81);
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(m, 2);
  std::vector<std::uint8_t> valid(m, 1);
  for (int j = 0; j < 30; ++j) valid[(j * 13 + 5) % m] = 0;
  for (const auto& [ls, lr] : {std::pair{1e-2, 1e-4}, std::pair{0.0, 1e-9}}) {
    const Model model = BuildModel(MakeTransport(kGrid, {A}), SceneWith(ls, lr));
    for (bool with_exclusions : {false, true}) {
      for (int max_rank : {1024, 0}) {
        SolveOptions options;
        options.max_woodbury_rank = max_rank;
        Eigen::MatrixXd dx;
        const SolveStatus st =
            SolveDifferential(model, dy, with_exclusions ? valid : std::vector<std::uint8_t>{}, &dx, options);
        ASSERT_TRUE(st.ok()) << st.message;
        EXPECT_GT(st.backward_error, 0.0);
        EXPECT_LE(st.backward_error, 1e-12) << "lambda_r " << lr << " exclusions " << with_exclusions << " path "
                                            << ExclusionName(st.exclusion);
        ASSERT_TRUE(dx.allFinite());
      }
    }
    SolveOptions unchecked;
    unchecked.check_backward_error = false;
    Eigen::MatrixXd dx;
    const SolveStatus st = SolveDifferential(model, dy, {}, &dx, unchecked);
    EXPECT_EQ(st.backward_error, 0.0);
    EXPECT_FALSE(st.refined);
  }
}

TEST(SolveDifferential, BadInputIsReportedNotThrown) {
  const int m = 64;
  const Eigen::MatrixXf A = DyadicMatrix(m, kGrid.size(), 71);
  const Model grey = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-2, 1e-4));
  const Model rgb = BuildModel(MakeTransport(kGrid, {A, A, A}), SceneWith(1e-2, 1e-4));
  Eigen::MatrixXd dx;
  auto expect = [&](const Model& model, const Eigen::MatrixXf& y, const std::vector<std::uint8_t>& valid,
                    SolveCode code, const char* what) {
    SolveStatus st;
    EXPECT_NO_THROW(st = SolveDifferential(model, y, valid, &dx)) << what;
    EXPECT_EQ(st.code, code) << what << ": " << st.message;
    EXPECT_FALSE(st.ok()) << what;
    EXPECT_FALSE(st.message.empty()) << what;
    Eigen::MatrixXd x;
    NonNegativeReport report;
    EXPECT_NO_THROW(st = EstimateNonNegative(model, y, valid, NonNegativeOptions{}, &x, &report)) << what;
    EXPECT_EQ(st.code, code) << what << " (non-negative): " << st.message;
  };
  expect(grey, Eigen::MatrixXf::Ones(m - 1, 1), {}, SolveCode::kBadInput, "too few rows");
  expect(grey, Eigen::MatrixXf::Ones(m + 1, 3), {}, SolveCode::kBadInput, "too many rows");
  expect(grey, Eigen::MatrixXf::Ones(m, 0), {}, SolveCode::kBadInput, "no channels");
  expect(rgb, Eigen::MatrixXf::Ones(m, 1), {}, SolveCode::kBadInput, "mono frame, RGB transport");
  expect(rgb, Eigen::MatrixXf::Ones(m, 2), {}, SolveCode::kBadInput, "two channels, RGB transport");
  expect(grey, Eigen::MatrixXf::Ones(m, 1), std::vector<std::uint8_t>(m - 3, 1), SolveCode::kBadInput,
         "valid mask size");
  expect(grey, Eigen::MatrixXf::Ones(m, 1), std::vector<std::uint8_t>(m, 0), SolveCode::kNoValidPixels,
         "all invalid");
  expect(rgb, Eigen::MatrixXf::Constant(m, 3, kNaN), {}, SolveCode::kNoValidPixels, "all NaN");
  Eigen::MatrixXf mixed = Eigen::MatrixXf::Ones(m, 1);
  std::vector<std::uint8_t> half(m, 1);
  for (int i = 0; i < m; ++i) {
    if (i % 2) half[i] = 0;
    else mixed(i) = kNaN;
  }
  expect(grey, mixed, half, SolveCode::kNoValidPixels, "half invalid, half NaN");
  // The RGB transport accepts RGB frames.
  EXPECT_TRUE(SolveDifferential(rgb, Eigen::MatrixXf::Ones(m, 3), {}, &dx).ok());
  EXPECT_TRUE(dx.allFinite());
}

// ----------------------------------------------------------- non-negative

// 0.5 x^T B x - b^T x
double Objective(const Eigen::MatrixXd& B, const Eigen::VectorXd& b, const Eigen::VectorXd& x) {
  return 0.5 * x.dot(B * x) - b.dot(x);
}

// Independent reference: cyclic coordinate descent on the same QP with x >= 0.
Eigen::VectorXd CoordinateDescentNnqp(const Eigen::MatrixXd& B, const Eigen::VectorXd& b, int sweeps) {
  Eigen::VectorXd x = Eigen::VectorXd::Zero(b.size());
  Eigen::VectorXd g = -b;  // gradient B x - b
  for (int s = 0; s < sweeps; ++s)
    for (Eigen::Index i = 0; i < x.size(); ++i) {
      const double xi = std::max(0.0, x(i) - g(i) / B(i, i));
      const double delta = xi - x(i);
      if (delta != 0) {
        g += delta * B.col(i);
        x(i) = xi;
      }
    }
  return x;
}

struct NnCase {
  Model model;
  Eigen::MatrixXd B;
  Eigen::VectorXd b;
  Eigen::MatrixXf y;
};

NnCase MakeNnCase(const Eigen::VectorXd& x_true, double ls, double lr, int m, std::uint64_t seed) {
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, seed);
  NnCase c{BuildModel(MakeTransport(kGrid, {A}), SceneWith(ls, lr)), {}, {}, {}};
  c.y = (A.cast<double>() * x_true).cast<float>();
  c.B = c.model.systems[0].B;
  c.b = A.cast<double>().transpose() * c.y.cast<double>();
  return c;
}

TEST(EstimateNonNegative, MatchesUnconstrainedWhenItIsPositive) {
  // A smooth, positive sky: brighter above, never near zero.
  Eigen::VectorXd x_true(kGrid.size());
  for (int r = 0; r < kGrid.height; ++r)
    for (int c = 0; c < kGrid.width; ++c) {
      const Eigen::Vector3d d = kGrid.CenterDirection(r, c);
      x_true(kGrid.Index(r, c)) = 2.0 + d.z() + 0.3 * d.x();
    }
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 300, 81);
  const Eigen::VectorXd unconstrained = nc.B.ldlt().solve(nc.b);
  ASSERT_GT(unconstrained.minCoeff(), 0.05 * unconstrained.maxCoeff()) << "test set-up: must be well inside x > 0";
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, nc.y, {}, NonNegativeOptions{}, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  ASSERT_EQ(x.rows(), kGrid.size());
  ASSERT_EQ(x.cols(), 1);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  EXPECT_LE(RelErr(x, unconstrained), 1e-3) << "iterations " << report.iterations << " converged "
                                            << report.converged;
  EXPECT_TRUE(report.converged) << "iterations " << report.iterations << ", primal " << report.primal_residual
                                << ", dual " << report.dual_residual;
  EXPECT_GE(report.iterations, 1);
  EXPECT_LE(report.iterations, NonNegativeOptions{}.max_iterations);
}

TEST(EstimateNonNegative, SatisfiesKktWithActiveConstraints) {
  // A dark sky with two bright sources and a frame with an offset pulling
  // much of the unconstrained solution negative.
  Eigen::VectorXd x_true = Eigen::VectorXd::Zero(kGrid.size());
  x_true(kGrid.Index(1, 3)) = 40;
  x_true(kGrid.Index(3, 11)) = 15;
  NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 300, 82);
  nc.y.array() -= 0.2f * nc.y.mean();
  nc.b = nc.model.transport.A[0].cast<double>().transpose() * nc.y.cast<double>();
  const Eigen::VectorXd unconstrained = nc.B.ldlt().solve(nc.b);
  ASSERT_LT(unconstrained.minCoeff(), -0.01 * unconstrained.maxCoeff()) << "test set-up: constraints must be active";

  NonNegativeOptions options;
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, nc.y, {}, options, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  ASSERT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  const Eigen::VectorXd xv = x.col(0);
  int active = 0;
  for (Eigen::Index i = 0; i < xv.size(); ++i) active += xv(i) == 0.0;
  EXPECT_GT(active, 0);
  EXPECT_LT(active, xv.size());
  // KKT: gradient B x - b is ~0 where x > 0 and >= ~0 where x = 0.
  const Eigen::VectorXd grad = nc.B * xv - nc.b;
  const double tol = 1e-3 * nc.b.cwiseAbs().maxCoeff();
  int bad_free = 0, bad_active = 0;
  for (Eigen::Index i = 0; i < xv.size(); ++i) {
    if (xv(i) > 1e-6 * xv.maxCoeff()) bad_free += std::abs(grad(i)) > tol;
    else bad_active += grad(i) < -tol;
  }
  EXPECT_EQ(bad_free, 0) << "max |grad| on free set; tol " << tol;
  EXPECT_EQ(bad_active, 0) << "negative gradient on active set; tol " << tol;
  // Optimal: no worse than an independent coordinate-descent solution.
  const Eigen::VectorXd ref = CoordinateDescentNnqp(nc.B, nc.b, 20000);
  const double f_ref = Objective(nc.B, nc.b, ref), f = Objective(nc.B, nc.b, xv);
  EXPECT_LE(f - f_ref, 1e-4 * std::abs(f_ref)) << "ADMM " << f << " vs coordinate descent " << f_ref;
  EXPECT_LE(RelErr(xv, ref), 1e-2);
  EXPECT_TRUE(report.converged) << "iterations " << report.iterations;
}

TEST(EstimateNonNegative, ColourChannelsAreIndependent) {
  Eigen::VectorXd x_true(kGrid.size());
  for (int i = 0; i < kGrid.size(); ++i) x_true(i) = 1.0 + 0.5 * kGrid.CenterDirection(i / kGrid.width, i % kGrid.width).z();
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 200, 83);
  Eigen::MatrixXf y3(nc.y.rows(), 3);
  y3.col(0) = nc.y.col(0);
  y3.col(1) = 0.5f * nc.y.col(0);
  y3.col(2) = -nc.y.col(0);  // all-negative data: the estimate is x = 0
  Eigen::MatrixXd x;
  NonNegativeReport report;
  ASSERT_TRUE(EstimateNonNegative(nc.model, y3, {}, NonNegativeOptions{}, &x, &report).ok());
  ASSERT_EQ(x.cols(), 3);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
  EXPECT_LE(RelErr(x.col(1), 0.5 * x.col(0)), 1e-3);
  EXPECT_LE(x.col(2).cwiseAbs().maxCoeff(), 1e-6 * x.col(0).cwiseAbs().maxCoeff());
}

TEST(EstimateNonNegative, ExcludedPixelsAreIgnored) {
  Eigen::VectorXd x_true = Eigen::VectorXd::Constant(kGrid.size(), 1.0);
  const NnCase nc = MakeNnCase(x_true, 1e-2, 1e-4, 200, 84);
  Eigen::MatrixXf y = nc.y;
  std::vector<std::uint8_t> valid(y.rows(), 1);
  valid[5] = 0;
  y(5) = 1e20f;
  y(6) = kNaN;
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const SolveStatus st = EstimateNonNegative(nc.model, y, valid, NonNegativeOptions{}, &x, &report);
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(st.excluded_pixels, 2);
  EXPECT_TRUE(x.allFinite());
  EXPECT_GE(x.minCoeff(), 0.0);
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
