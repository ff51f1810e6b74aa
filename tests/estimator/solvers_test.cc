// The per-frame solvers of estimator/solvers.h against the prefactored
// Cholesky solve (SolveDifferential), on hand-made transports (no Embree):
// the exact ones agree with it, the iterative ones converge to it, the
// low-rank operator's error falls with its rank, batches equal frames.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/metrics.h"
#include "estimator/model.h"
#include "estimator/regularizer.h"
#include "estimator/solvers.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

double RelErr(const Eigen::MatrixXd& got, const Eigen::MatrixXd& want) {
  return (got - want).norm() / std::max(want.norm(), 1e-300);
}

// A Lambertian transport over every texel of `grid`: pixel p is a point with
// a random upper-hemisphere normal (albedo 0.5, no occlusion) plus 10% of
// uniform noise; smooth and ill-conditioned like a real transport.
Eigen::MatrixXf LambertianMatrix(const EnvGrid& grid, int pixels, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> uniform(0, 1);
  Eigen::MatrixXf a(pixels, grid.size());
  for (int p = 0; p < pixels; ++p) {
    Eigen::Vector3d n = Eigen::Vector3d(n01(rng), n01(rng), std::fabs(n01(rng)) + 0.3).normalized();
    for (int r = 0; r < grid.height; ++r)
      for (int c = 0; c < grid.width; ++c) {
        const double cosine = std::max(0.0, n.dot(grid.CenterDirection(r, c)));
        a(p, grid.Index(r, c)) =
            static_cast<float>((0.9 * cosine + 0.1 * uniform(rng)) * 0.5 / kPi * grid.SolidAngle(r));
      }
  }
  return a;
}

// Entries k/16 (k in 0..15): A^T y for integer y and A^T A are exact in
// float and double, so solves that differ only in where they accumulate agree
// to rounding of the solve itself.
Eigen::MatrixXf DyadicMatrix(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> k(0, 15);
  Eigen::MatrixXf a(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) a(i, j) = static_cast<float>(k(rng)) / 16.0f;
  return a;
}

Model MakeModel(const EnvGrid& grid, std::vector<Eigen::MatrixXf> A, double lambda_s = 1e-2,
                double lambda_r = 1e-4) {
  Model m;
  Transport& t = m.transport;
  t.grid = grid;
  t.channels = static_cast<int>(A.size());
  t.image_width = static_cast<int>(A.front().rows());
  t.image_height = 1;
  t.kept_texels.resize(A.front().cols());
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  t.kept_pixels.resize(A.front().rows());
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  t.A = std::move(A);
  m.regularization = Regularization{lambda_s, lambda_r};
  for (const Eigen::MatrixXf& a : t.A)
    m.systems.push_back(BuildChannelSystem(a, grid, t.kept_texels, m.regularization, "test model"));
  return m;
}

// A frame y = A x + noise for a smooth random x: a realistic right-hand side.
Eigen::MatrixXf Frame(const Model& m, int channels, std::uint64_t seed, double noise = 1e-3) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n01;
  const EnvGrid& g = m.transport.grid;
  Eigen::MatrixXf y(m.kept_pixels(), channels);
  for (int c = 0; c < channels; ++c) {
    const Eigen::Vector3d centre = g.CenterDirection(g.height / 3 + c, (5 * c + static_cast<int>(seed)) % g.width);
    Eigen::VectorXf x(m.kept_texels());
    for (int k = 0; k < m.kept_texels(); ++k) {
      const int texel = m.transport.kept_texels[k];
      const double angle =
          AngleBetweenDeg(g.CenterDirection(texel / g.width, texel % g.width), centre) * kPi / 180;
      x[k] = static_cast<float>(-std::exp(-angle * angle / 0.1));
    }
    const Eigen::MatrixXf& A = m.transport.A[m.transport.channels == 1 ? 0 : c];
    y.col(c) = A * x;
    const float sigma = static_cast<float>(noise) * y.col(c).cwiseAbs().maxCoeff();
    for (Eigen::Index i = 0; i < y.rows(); ++i) y(i, c) += sigma * n01(rng);
  }
  return y;
}

// The exact solve: A^T dy accumulated in double, then B's factor.
Eigen::MatrixXd Reference(const Model& m, const Eigen::MatrixXf& dy) {
  Eigen::MatrixXd dx(m.kept_texels(), dy.cols());
  for (Eigen::Index c = 0; c < dy.cols(); ++c) {
    const int g = m.transport.channels == 1 ? 0 : static_cast<int>(c);
    Eigen::MatrixXd z = m.transport.A[g].cast<double>().transpose() * dy.col(c).cast<double>();
    m.systems[g].factor.SolveInPlace(&z);
    dx.col(c) = z.col(0);
  }
  return dx;
}

// SolveDifferential's default (A^T dy in float): what CG and GD start from.
Eigen::MatrixXd FloatReference(const Model& m, const Eigen::MatrixXf& dy) {
  Eigen::MatrixXd dx;
  SolveOptions options;
  options.check_backward_error = false;
  EXPECT_TRUE(SolveDifferential(m, dy, {}, &dx, options).ok());
  return dx;
}

// Float rounding of A^T dy (about 1e-7 relative) amplified by up to the
// condition number: how far any float-accumulated solve may be from exact.
double FloatTolerance(const Model& m) { return 1e-7 * m.ConditionEstimate(); }

// The dense operator's fixed-point copy keeps each entry to 2^-15 of its
// texel's largest (fixed16.h); P dy cancels strongly (B^-1 has entries of
// both signs), so relative to ||P dy|| that is about 1e-4 on these models.
constexpr double kFixedOperatorTolerance = 5e-4;

SolverOptions Options(SolverKind kind, int rank = 0, int iterations = 0, bool warm = true) {
  SolverOptions o;
  o.kind = kind;
  o.rank = rank;
  o.max_iterations = iterations;
  o.warm_start = warm;
  return o;
}

class SolversTest : public ::testing::Test {
 protected:
  const EnvGrid grid_{8, 16};
  const Model model_ = MakeModel(grid_, {LambertianMatrix(grid_, 600, 1)});
};

TEST_F(SolversTest, ModelIsIllConditionedLikeARealOne) {
  // The comparisons below are only meaningful if B is far from the identity.
  EXPECT_GT(model_.ConditionEstimate(), 1e3);
}

TEST_F(SolversTest, ExactSolversMatchCholesky) {
  SolverFactory factory(model_);
  const Eigen::MatrixXf dy = Frame(model_, 3, 2);
  const Eigen::MatrixXd want = Reference(model_, dy);
  for (SolverKind kind : {SolverKind::kCholesky, SolverKind::kCholeskyNoCheck, SolverKind::kCholeskyDouble,
                          SolverKind::kCholeskyFloat, SolverKind::kDenseOperator, SolverKind::kDenseFloat,
                          SolverKind::kRefactor}) {
    auto solver = factory.Make(Options(kind));
    Eigen::MatrixXd dx;
    ASSERT_TRUE(solver->Solve(dy, &dx).ok()) << solver->options().Label();
    // Double accumulation is exact to rounding of the solve; dense_f32 is
    // stored and applied in float (1e-5), dense in fixed point;
    // SolveDifferential's A^T dy (fixed point with error diffusion, or
    // float32) is within the float tolerance.
    double tolerance = 1e-9;
    if (kind == SolverKind::kDenseFloat) tolerance = 1e-5;
    if (kind == SolverKind::kDenseOperator) tolerance = kFixedOperatorTolerance;
    if (kind == SolverKind::kCholesky || kind == SolverKind::kCholeskyNoCheck || kind == SolverKind::kCholeskyFloat)
      tolerance = FloatTolerance(model_);
    EXPECT_LT(RelErr(dx, want), tolerance) << solver->options().Label();
    EXPECT_GT(solver->cost().operator_bytes, 0u);
    EXPECT_GT(solver->cost().bytes_per_frame, 0);
  }
}

TEST(Solvers, RefactorMatchesCholeskyToRoundingOnAnExactSystem) {
  const EnvGrid grid{4, 8};
  const Model model = MakeModel(grid, {DyadicMatrix(200, 32, 3)});
  Eigen::MatrixXf dy(200, 1);
  std::mt19937_64 rng(4);
  std::uniform_int_distribution<int> k(-8, 8);
  for (Eigen::Index i = 0; i < dy.rows(); ++i) dy(i, 0) = static_cast<float>(k(rng));
  SolverFactory factory(model);
  Eigen::MatrixXd dx;
  ASSERT_TRUE(factory.Make(Options(SolverKind::kRefactor))->Solve(dy, &dx).ok());
  EXPECT_LT(RelErr(dx, Reference(model, dy)), 1e-10);
}

TEST_F(SolversTest, ConjugateGradientsAtAHighCapMatchCholesky) {
  SolverFactory factory(model_);
  const Eigen::MatrixXf dy = Frame(model_, 1, 5);
  // CG forms A^T dy like SolveDifferential (float): it converges to that solve.
  const Eigen::MatrixXd want = FloatReference(model_, dy);
  auto cold = factory.Make(Options(SolverKind::kConjugateGradient, 0, 2000, /*warm=*/false));
  Eigen::MatrixXd dx;
  ASSERT_TRUE(cold->Solve(dy, &dx).ok());
  EXPECT_LT(RelErr(dx, want), 1e-6);
  // Error falls with the cap.
  double previous = INFINITY;
  for (int cap : {2, 8, 32, 128}) {
    auto cg = factory.Make(Options(SolverKind::kConjugateGradient, 0, cap, false));
    ASSERT_TRUE(cg->Solve(dy, &dx).ok());
    const double error = RelErr(dx, want);
    EXPECT_LT(error, previous) << "cap " << cap;
    previous = error;
  }
}

TEST_F(SolversTest, WarmStartFromThePreviousFrameHelps) {
  SolverFactory factory(model_);
  // Two consecutive frames of a slowly changing scene.
  const Eigen::MatrixXf first = Frame(model_, 1, 7);
  const Eigen::MatrixXf second = first + 0.02f * Frame(model_, 1, 8);
  const Eigen::MatrixXd want = FloatReference(model_, second);
  auto warm = factory.Make(Options(SolverKind::kConjugateGradient, 0, 5, true));
  auto cold = factory.Make(Options(SolverKind::kConjugateGradient, 0, 5, false));
  Eigen::MatrixXd dx_warm, dx_cold, scratch;
  // Each call continues from the last: 50 calls on `first` converge on it.
  for (int i = 0; i < 50; ++i) ASSERT_TRUE(warm->Solve(first, &scratch).ok());
  ASSERT_TRUE(warm->Solve(second, &dx_warm).ok());
  ASSERT_TRUE(cold->Solve(second, &dx_cold).ok());
  EXPECT_LT(RelErr(dx_warm, want), 0.2 * RelErr(dx_cold, want));
  warm->Reset();
  ASSERT_TRUE(warm->Solve(second, &dx_warm).ok());
  EXPECT_NEAR(RelErr(dx_warm, want), RelErr(dx_cold, want), 1e-12) << "Reset forgets the warm start";
}

TEST_F(SolversTest, GradientDescentConvergesSlowlyWithItsCap) {
  SolverFactory factory(model_);
  const Eigen::MatrixXf dy = Frame(model_, 1, 9);
  const Eigen::MatrixXd want = FloatReference(model_, dy);
  double previous = INFINITY;
  for (int cap : {1, 10, 100, 1000}) {
    auto gd = factory.Make(Options(SolverKind::kGradientDescent, 0, cap));
    Eigen::MatrixXd dx;
    ASSERT_TRUE(gd->Solve(dy, &dx).ok());
    const double error = RelErr(dx, want);
    EXPECT_LT(error, previous) << "cap " << cap;
    EXPECT_TRUE(dx.allFinite());
    previous = error;
  }
  // Much slower than CG at the same number of products with B.
  auto cg = factory.Make(Options(SolverKind::kConjugateGradient, 0, 100, false));
  Eigen::MatrixXd dx;
  ASSERT_TRUE(cg->Solve(dy, &dx).ok());
  auto gd = factory.Make(Options(SolverKind::kGradientDescent, 0, 100));
  Eigen::MatrixXd dx_gd;
  ASSERT_TRUE(gd->Solve(dy, &dx_gd).ok());
  EXPECT_LT(RelErr(dx, want), RelErr(dx_gd, want));
}

TEST_F(SolversTest, LowRankErrorFallsWithRankAndIsExactAtFullRank) {
  SolverFactory factory(model_);
  const Eigen::MatrixXf dy = Frame(model_, 1, 11);
  const Eigen::MatrixXd want = Reference(model_, dy);
  double previous = INFINITY;
  for (int rank : {2, 8, 32, 64, 128}) {
    auto solver = factory.Make(Options(SolverKind::kLowRank, rank));
    Eigen::MatrixXd dx;
    ASSERT_TRUE(solver->Solve(dy, &dx).ok());
    const double error = RelErr(dx, want);
    EXPECT_LE(error, previous * (1 + 1e-6) + 1e-7) << "rank " << rank;
    previous = error;
    if (rank == model_.kept_texels()) {
      EXPECT_LT(error, 1e-5);
    }
  }
  EXPECT_LT(previous, 1e-5);
}

TEST_F(SolversTest, BatchedEqualsPerFrame) {
  SolverFactory factory(model_);
  Eigen::MatrixXf batch(model_.kept_pixels(), 6);
  for (int k = 0; k < 6; ++k) batch.col(k) = Frame(model_, 1, 20 + k);
  for (const SolverOptions& o :
       {Options(SolverKind::kCholesky), Options(SolverKind::kDenseOperator), Options(SolverKind::kLowRank, 16),
        Options(SolverKind::kConjugateGradient, 0, 20, true), Options(SolverKind::kGradientDescent, 0, 20)}) {
    auto batched = factory.Make(o);
    auto single = factory.Make(o);
    Eigen::MatrixXf dx_batch;
    ASSERT_TRUE(batched->SolveBatch(batch, &dx_batch).ok()) << o.Label();
    ASSERT_EQ(dx_batch.cols(), 6);
    for (int k = 0; k < 6; ++k) {
      Eigen::MatrixXd dx;
      ASSERT_TRUE(single->Solve(batch.col(k), &dx).ok());
      // A^T dY as one product rounds differently from A^T dy frame by frame.
      // The dense batch is one float GEMM, its frames use the fixed-point copy.
      const double tolerance = o.kind == SolverKind::kCholesky        ? FloatTolerance(model_)
                               : o.kind == SolverKind::kDenseOperator ? kFixedOperatorTolerance
                                                                      : 1e-5;
      EXPECT_LT(RelErr(dx_batch.col(k).cast<double>(), dx), tolerance) << o.Label() << " frame " << k;
    }
  }
}

TEST(Solvers, RgbTransportUsesOneSystemPerChannel) {
  const EnvGrid grid{4, 8};
  const Model model =
      MakeModel(grid, {LambertianMatrix(grid, 300, 1), LambertianMatrix(grid, 300, 2), LambertianMatrix(grid, 300, 3)});
  const Eigen::MatrixXf dy = Frame(model, 3, 4);
  SolverFactory factory(model);
  for (const SolverOptions& o : {Options(SolverKind::kDenseOperator), Options(SolverKind::kLowRank, 32),
                                 Options(SolverKind::kConjugateGradient, 0, 500, false)}) {
    Eigen::MatrixXd dx;
    ASSERT_TRUE(factory.Make(o)->Solve(dy, &dx).ok()) << o.Label();
    const Eigen::MatrixXd want =
        o.kind == SolverKind::kConjugateGradient ? FloatReference(model, dy) : Reference(model, dy);
    EXPECT_LT(RelErr(dx, want), o.kind == SolverKind::kDenseOperator ? kFixedOperatorTolerance : 1e-5) << o.Label();
  }
  Eigen::MatrixXf one;
  EXPECT_EQ(factory.Make(Options(SolverKind::kDenseOperator))->SolveBatch(dy, &one).code, SolveCode::kBadInput);
}

TEST_F(SolversTest, BadFramesAreRefusedWithoutThrowing) {
  SolverFactory factory(model_);
  Eigen::MatrixXf dy = Frame(model_, 1, 30);
  dy(3, 0) = std::numeric_limits<float>::quiet_NaN();
  const Eigen::MatrixXf short_frame = Eigen::MatrixXf::Zero(10, 1);
  for (const SolverOptions& o :
       {Options(SolverKind::kCholesky), Options(SolverKind::kDenseOperator), Options(SolverKind::kLowRank, 8),
        Options(SolverKind::kConjugateGradient, 0, 5), Options(SolverKind::kGradientDescent, 0, 5),
        Options(SolverKind::kRefactor)}) {
    auto solver = factory.Make(o);
    Eigen::MatrixXd dx;
    const SolveStatus status = solver->Solve(dy, &dx);
    EXPECT_EQ(status.code, SolveCode::kBadInput) << o.Label();
    EXPECT_TRUE(dx.allFinite()) << o.Label();
    EXPECT_EQ(solver->Solve(short_frame, &dx).code, SolveCode::kBadInput) << o.Label();
  }
}

TEST_F(SolversTest, BadOptionsNameTheField) {
  SolverFactory factory(model_);
  try {
    factory.Make(Options(SolverKind::kLowRank, 0));
    FAIL() << "rank 0 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("rank"), std::string::npos) << e.what();
  }
  EXPECT_THROW(factory.Make(Options(SolverKind::kLowRank, model_.kept_texels() + 1)), std::invalid_argument);
  try {
    factory.Make(Options(SolverKind::kConjugateGradient, 0, 0));
    FAIL() << "cap 0 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("max_iterations"), std::string::npos) << e.what();
  }
  SolverKind kind;
  EXPECT_TRUE(ParseSolverKind("lowrank", &kind));
  EXPECT_EQ(kind, SolverKind::kLowRank);
  EXPECT_FALSE(ParseSolverKind("lu", &kind));
  EXPECT_EQ(Options(SolverKind::kLowRank, 128).Label(), "lowrank_k128");
  EXPECT_EQ(Options(SolverKind::kConjugateGradient, 0, 10, false).Label(), "cg_it10_cold");
}

TEST_F(SolversTest, ClippedUnconstrainedIsTheSolveClippedAtZero) {
  const Eigen::MatrixXf y = -Frame(model_, 1, 40);  // a positive "sky" blob
  Eigen::MatrixXd clipped;
  ASSERT_TRUE(EstimateClippedUnconstrained(model_, y, {}, &clipped).ok());
  const Eigen::MatrixXd unconstrained = FloatReference(model_, y);
  EXPECT_GE(clipped.minCoeff(), 0.0);
  EXPECT_LT(RelErr(clipped, unconstrained.cwiseMax(0.0)), 1e-9);
}

TEST_F(SolversTest, NormalMatrixAndLambdaSweepReproduceTheModel) {
  const Eigen::MatrixXd ata = NormalMatrix(model_);
  const Eigen::MatrixXd a = model_.transport.A[0].cast<double>();
  EXPECT_LT(RelErr(ata, a.transpose() * a), 1e-12);
  Eigen::MatrixXf dy(model_.kept_pixels(), 3);
  for (int k = 0; k < 3; ++k) dy.col(k) = Frame(model_, 1, 50 + k);
  const Eigen::MatrixXd dtd = SmoothnessGram(grid_, model_.transport.kept_texels);
  const LambdaPoint at_model = EvaluateLambdas(model_, ata, dtd, dy, 1e-2, 1e-4);
  ASSERT_TRUE(at_model.ok);
  EXPECT_LT(RelErr(at_model.dx, Reference(model_, dy)), 1e-9);
  EXPECT_GT(at_model.effective_parameters, 0);
  EXPECT_LT(at_model.effective_parameters, model_.kept_texels());
  EXPECT_TRUE(std::isfinite(at_model.gcv));
  // More regularisation: larger residual, smaller solution (the L-curve's two axes move oppositely).
  const LambdaPoint stronger = EvaluateLambdas(model_, ata, dtd, dy, 1.0, 1e-2);
  ASSERT_TRUE(stronger.ok);
  EXPECT_GT(stronger.residual_norm, at_model.residual_norm);
  EXPECT_LT(stronger.solution_norm, at_model.solution_norm);
  EXPECT_LT(stronger.effective_parameters, at_model.effective_parameters);
  EXPECT_FALSE(EvaluateLambdas(model_, ata, dtd, dy, 0, 0).ok);
}

}  // namespace
}  // namespace umbra
