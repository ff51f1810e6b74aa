// The differential solve of the model (estimator/model.h: SolveDifferential),
// dx = B^-1 A^T (dy over valid pixels), on hand-made transports: the algebra,
// precision, channels, excluded pixels and the backward error.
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

// Releasing the float transport (estimator/model.h ReleaseFloatTransport):
// only where the solve already forms A^T dy from the 16-bit copy; then the
// solve without exclusions is the same bits, with exclusions (the rows then
// decoded from the copy) and A x within the copy's rounding.
TEST(SolveDifferential, ReleasedFloatTransportKeepsTheSolveAndTheProducts) {
  const int m = 300;
  const Eigen::MatrixXf A = LambertianMatrix(kGrid, m, 37);
  const Model good = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1.0, 1e-1));
  ASSERT_EQ(ResolvePrecision(good, 0, ProductPrecision::kAuto), ProductPrecision::kFixed16);
  Model released = good;
  ASSERT_EQ(ReleaseFloatTransport(&released), "");
  EXPECT_TRUE(released.float_transport_released);
  EXPECT_EQ(released.transport.A[0].size(), 0);
  EXPECT_EQ(ResolvePrecision(released, 0, ProductPrecision::kFloat64), ProductPrecision::kFixed16);

  std::mt19937_64 rng(38);
  std::normal_distribution<float> n01;
  Eigen::MatrixXf dy(m, 1);
  for (int i = 0; i < m; ++i) dy(i) = 0.02f * n01(rng) + 0.05f * std::sin(0.1f * static_cast<float>(i));
  Eigen::MatrixXd before, after;
  ASSERT_TRUE(SolveDifferential(good, dy, {}, &before).ok());
  ASSERT_TRUE(SolveDifferential(released, dy, {}, &after).ok());
  EXPECT_EQ((after - before).cwiseAbs().maxCoeff(), 0.0);
  std::vector<std::uint8_t> valid(m, 1);
  for (int i : {3, 50, 51, 299}) valid[static_cast<size_t>(i)] = 0;
  SolveStatus s1 = SolveDifferential(good, dy, valid, &before), s2 = SolveDifferential(released, dy, valid, &after);
  ASSERT_TRUE(s1.ok() && s2.ok()) << s1.message << s2.message;
  EXPECT_EQ(s2.exclusion, Exclusion::kWoodbury);
  EXPECT_LE(RelErr(after, before), 1e-4);
  const std::vector<int> rows = {3, 51};
  EXPECT_LE(RelErr(TransportRows(released, 0, rows), TransportRows(good, 0, rows)), 1e-4);
  const Eigen::MatrixXf x = before.cast<float>();
  EXPECT_LE(RelErr(TransportTimes(released, 0, x).cast<double>(), (A * x).cast<double>()), 1e-4);
  EXPECT_EQ(TransportTimes(good, 0, x), A * x);  // not released: the float A itself

  // Refused, and nothing changed, where the copy is not what the solve uses.
  Model middle = BuildModel(MakeTransport(kGrid, {A}), SceneWith(1e-3, 1e-5));
  ASSERT_LT(middle.systems[0].factor.rcond, kFixed16Rcond);
  EXPECT_NE(ReleaseFloatTransport(&middle).find("ill-conditioned"), std::string::npos);
  EXPECT_FALSE(middle.float_transport_released);
  EXPECT_EQ(middle.transport.A[0].rows(), m);
  Model stripped = good;
  stripped.compact_a.clear();
  EXPECT_NE(ReleaseFloatTransport(&stripped), "");
  EXPECT_EQ(stripped.transport.A[0].rows(), m);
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

// The batched replay's solve: each column is what the one-frame solve gives
// (the product the same bits, the double solves within rounding), on an
// ill-conditioned Lambertian transport where a float product's rounding
// would show (amplified by the condition number), with refinement on.
TEST(SolveDifferentialBatch, EachColumnIsTheSingleFrameSolve) {
  const int m = 1500;  // more than one chunk of the product's rows
  const Model model = BuildModel(MakeTransport(kGrid, {LambertianMatrix(kGrid, m, 41)}), SceneWith(1e-3, 1e-6));
  Eigen::MatrixXf dy(m, 7);
  std::mt19937 rng(5);
  std::normal_distribution<float> normal(0.0f, 0.01f);
  for (Eigen::Index k = 0; k < dy.cols(); ++k)
    for (int i = 0; i < m; ++i) dy(i, k) = normal(rng);
  SolveOptions options = FloatProducts();
  options.refine_above = 0;  // refine every column: the refinement path is compared too
  Eigen::MatrixXd batch;
  const SolveStatus st = SolveDifferentialBatch(model, dy, &batch, options);
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_TRUE(st.refined);
  ASSERT_EQ(batch.cols(), 7);
  for (Eigen::Index k = 0; k < dy.cols(); ++k) {
    Eigen::MatrixXd one;
    ASSERT_TRUE(SolveDifferential(model, dy.col(k), {}, &one, options).ok());
    EXPECT_LE(RelErr(batch.col(k), one), 1e-10) << "frame " << k;
  }
  // One-channel transports only; non-finite pixels are for SolveDifferential.
  Eigen::MatrixXf bad = dy;
  bad(3, 2) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(SolveDifferentialBatch(model, bad, &batch, options).code, SolveCode::kBadInput);
}

}  // namespace
}  // namespace umbra
