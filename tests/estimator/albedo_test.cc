// The albedo alternation (estimator/albedo.h) on a small synthetic white
// transport: exact recovery without noise, the scale conventions, refusal of
// a single frame, and the flag for lightings that say nothing new.
#include "estimator/albedo.h"

#include <cmath>
#include <numeric>

#include <gtest/gtest.h>

#include "estimator/random.h"
#include "estimator/scene.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

// A well-conditioned white transport: 240 pixels (20 x 12 image) x 20 texels
// (all kept), entries u^4 with u uniform in [0, 1) (each pixel sees a few
// texels strongly, as a shadowed surface does), barely regularised so that
// A x_k reproduces each frame.
Model WhiteModel(double lambda_r = 1e-9) {
  Random rng(11, 0);
  Transport t;
  t.grid = EnvGrid{4, 5};
  t.channels = 1;
  t.image_width = 20;
  t.image_height = 12;
  t.kept_texels.resize(20);
  std::iota(t.kept_texels.begin(), t.kept_texels.end(), 0);
  t.kept_pixels.resize(240);
  std::iota(t.kept_pixels.begin(), t.kept_pixels.end(), 0);
  Eigen::MatrixXf a(240, 20);
  for (Eigen::Index i = 0; i < a.size(); ++i) a.data()[i] = static_cast<float>(std::pow(rng.Uniform(), 4));
  t.A.push_back(a);
  Scene scene;
  scene.regularization.lambda_s = 0;
  scene.regularization.lambda_r = lambda_r;
  return BuildModel(std::move(t), scene);
}

Eigen::VectorXd TrueAlbedo(int pixels) {
  Random rng(5, 1);
  Eigen::VectorXd rho(pixels);
  for (int i = 0; i < pixels; ++i) rho[i] = 0.2 + 0.7 * rng.Uniform();
  return rho;
}

// K env maps, positive: a dim sky and a bright sun texel of its own for each.
std::vector<Eigen::VectorXd> Lightings(int k, int texels) {
  std::vector<Eigen::VectorXd> x;
  Random rng(9, 2);
  for (int f = 0; f < k; ++f) {
    Eigen::VectorXd v(texels);
    for (int n = 0; n < texels; ++n) v[n] = 0.1 + 0.2 * rng.Uniform();
    v[(7 * f + 3) % texels] += 5.0;
    x.push_back(v);
  }
  return x;
}

std::vector<AlbedoFrame> Frames(const Model& white, const Eigen::VectorXd& rho,
                                const std::vector<Eigen::VectorXd>& x) {
  std::vector<AlbedoFrame> frames;
  const Eigen::MatrixXd a = white.transport.A[0].cast<double>();
  for (const Eigen::VectorXd& xk : x) {
    AlbedoFrame f;
    f.y = (rho.asDiagonal() * (a * xk)).cast<float>();
    frames.push_back(f);
  }
  return frames;
}

AlbedoOptions Exact() {
  AlbedoOptions o;
  o.iterations = 300;
  o.tolerance = 1e-6;
  o.prior_weight = 0;
  o.solver.tolerance = 1e-10;
  o.solver.max_iterations = 100000;
  return o;
}

TEST(Albedo, RecoversAlbedoAndLightingWithoutNoise) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<Eigen::VectorXd> x = Lightings(3, white.kept_texels());
  AlbedoOptions o = Exact();
  o.scale.albedo = rho.mean();  // the convention then needs no fit
  const AlbedoResult r = EstimateAlbedo(white, Frames(white, rho, x), o);
  EXPECT_TRUE(r.converged) << "changes: " << r.changes.back();
  EXPECT_EQ(std::accumulate(r.fitted.begin(), r.fitted.end(), 0), white.kept_pixels());
  EXPECT_NEAR(r.albedo.mean(), rho.mean(), 1e-9);
  const double albedo_error = ((r.albedo - rho).array() / rho.array()).abs().maxCoeff();
  EXPECT_LT(albedo_error, 1e-4);
  for (size_t k = 0; k < x.size(); ++k)
    EXPECT_LT((r.env[k].col(0) - x[k]).norm() / x[k].norm(), 1e-3) << "frame " << k;
  EXPECT_FALSE(r.similar_lightings);
  // The env maps are in the units of the true albedo, while the white model
  // saw them dimmed by about the mean albedo.
  EXPECT_NEAR(r.env_gain, 1.0 / rho.mean(), 0.2 / rho.mean());
}

TEST(Albedo, OverRelaxationReachesTheSameAnswerInFewerUpdates) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<AlbedoFrame> frames = Frames(white, rho, Lightings(3, white.kept_texels()));
  AlbedoOptions o = Exact();
  o.scale.albedo = rho.mean();
  const AlbedoResult plain = EstimateAlbedo(white, frames, o);
  o.relaxation = 1.8;
  const AlbedoResult relaxed = EstimateAlbedo(white, frames, o);
  EXPECT_TRUE(relaxed.converged);
  EXPECT_LT(((relaxed.albedo - rho).array() / rho.array()).abs().maxCoeff(), 1e-4);
  EXPECT_LT(relaxed.iterations, plain.iterations);
  o.relaxation = 0.5;
  EXPECT_THROW(EstimateAlbedo(white, frames, o), std::invalid_argument);
}

// A refresh starts from the last estimate: from the truth the first update
// barely moves it, where the uniform start needs many updates.
TEST(Albedo, StartsFromAGivenAlbedo) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<AlbedoFrame> frames = Frames(white, rho, Lightings(3, white.kept_texels()));
  AlbedoOptions o = Exact();
  o.scale.albedo = rho.mean();
  o.iterations = 1;
  const AlbedoResult uniform = EstimateAlbedo(white, frames, o);
  o.initial = 3.0 * rho;  // any scale: the convention rescales the start
  const AlbedoResult warm = EstimateAlbedo(white, frames, o);
  EXPECT_LT(warm.changes.front(), 1e-3);
  EXPECT_GT(uniform.changes.front(), 0.1);
  EXPECT_LT(((warm.albedo - rho).array() / rho.array()).abs().maxCoeff(), 1e-3);
  o.initial = Eigen::VectorXd::Ones(3);
  EXPECT_THROW(EstimateAlbedo(white, frames, o), std::invalid_argument);
  o.initial = -rho;
  EXPECT_THROW(EstimateAlbedo(white, frames, o), std::invalid_argument);
}

TEST(Albedo, ShouldStopCancelsBetweenSteps) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<AlbedoFrame> frames = Frames(white, rho, Lightings(3, white.kept_texels()));
  AlbedoOptions o = Exact();
  int polls = 0;
  o.should_stop = [&polls] { return ++polls > 5; };
  EXPECT_THROW(EstimateAlbedo(white, frames, o), AlbedoCancelled);
  EXPECT_EQ(polls, 6);  // stopped at the first poll that said so
}

// The refresh keeps a new albedo only if the frames' residual drops: 0 for
// the model that made them, larger for the white one.
TEST(Albedo, RelativeResidualMeasuresTheFit) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<Eigen::VectorXd> x = Lightings(3, white.kept_texels());
  const std::vector<AlbedoFrame> frames = Frames(white, rho, x);
  const Model truth = WithPixelAlbedo(white, rho);
  std::vector<Eigen::MatrixXd> env;
  for (const Eigen::VectorXd& xk : x) env.push_back(xk);
  EXPECT_LT(RelativeResidual(truth, frames, env), 1e-10);
  std::vector<Eigen::MatrixXd> white_env(frames.size());
  NonNegativeReport report;
  for (size_t k = 0; k < frames.size(); ++k)
    ASSERT_TRUE(EstimateNonNegative(white, frames[k].y, {}, Exact().solver, &white_env[k], &report).ok());
  EXPECT_GT(RelativeResidual(white, frames, white_env), 1e-3);
  env.pop_back();
  EXPECT_THROW(RelativeResidual(truth, frames, env), std::invalid_argument);
}

TEST(Albedo, ScaleConventionFixesMeanOrReferencePatch) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<AlbedoFrame> frames = Frames(white, rho, Lightings(3, white.kept_texels()));
  AlbedoOptions o = Exact();
  o.scale.albedo = 0.4;
  const AlbedoResult by_mean = EstimateAlbedo(white, frames, o);
  EXPECT_NEAR(by_mean.albedo.mean(), 0.4, 1e-9);
  EXPECT_NEAR(by_mean.mean_albedo, 0.4, 1e-9);
  // Up to the scale it is the truth.
  EXPECT_LT(RelativeRmsAfterScale(by_mean.albedo, rho, {}), 1e-4);

  // A patch of three pixels whose albedo is known: they come out at it.
  o.scale.patch = {3, 4, 5};
  o.scale.albedo = (rho[3] + rho[4] + rho[5]) / 3;
  const AlbedoResult by_patch = EstimateAlbedo(white, frames, o);
  EXPECT_LT(((by_patch.albedo - rho).array() / rho.array()).abs().maxCoeff(), 1e-4);
}

TEST(Albedo, ClampsToTheBounds) {
  const Model white = WhiteModel();
  Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  rho[7] = 1e-4;  // darker than the lower bound
  AlbedoOptions o = Exact();
  o.iterations = 5;
  const AlbedoResult r = EstimateAlbedo(white, Frames(white, rho, Lightings(3, white.kept_texels())), o);
  EXPECT_GE(r.albedo.minCoeff(), o.min_albedo);
  EXPECT_LE(r.albedo.maxCoeff(), o.max_albedo);
  EXPECT_GE(r.clamped_low, 1);
  EXPECT_DOUBLE_EQ(r.albedo[7], o.min_albedo);
}

TEST(Albedo, RefusesFewerThanTwoFrames) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const std::vector<AlbedoFrame> one = Frames(white, rho, Lightings(1, white.kept_texels()));
  try {
    EstimateAlbedo(white, one);
    FAIL() << "one frame was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("at least 2 frames"), std::string::npos) << e.what();
  }
  EXPECT_THROW(EstimateAlbedo(white, {}), std::invalid_argument);
}

TEST(Albedo, RefusesFramesOfTheWrongShape) {
  const Model white = WhiteModel();
  std::vector<AlbedoFrame> frames = Frames(white, TrueAlbedo(white.kept_pixels()), Lightings(2, white.kept_texels()));
  // .eval(): assigning a block of y to y itself frees y before the block is read (ASan: heap-use-after-free).
  frames[1].y = frames[1].y.topRows(10).eval();
  EXPECT_THROW(EstimateAlbedo(white, frames), std::invalid_argument);
}

TEST(Albedo, FlagsIdenticalAndProportionalLightings) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  std::vector<Eigen::VectorXd> x = Lightings(1, white.kept_texels());
  x.push_back(x[0]);        // identical
  x.push_back(2.5 * x[0]);  // the same lighting at another exposure
  const std::vector<AlbedoFrame> same = Frames(white, rho, x);
  AlbedoOptions o;
  o.iterations = 1;
  const AlbedoResult r_same = EstimateAlbedo(white, same, o);
  EXPECT_LT(r_same.lighting_diversity, 1e-3);
  EXPECT_TRUE(r_same.similar_lightings);

  const AlbedoResult r_different = EstimateAlbedo(white, Frames(white, rho, Lightings(3, white.kept_texels())), o);
  EXPECT_GT(r_different.lighting_diversity, 0.05);
  EXPECT_FALSE(r_different.similar_lightings);
  EXPECT_EQ(LightingDiversity({x[0]}), 0);
  EXPECT_LT(LightingDiversity({x[0], 3.0 * x[0]}), 1e-6);
}

TEST(Albedo, ExcludedPixelsAreLeftOutOfTheirFrame) {
  const Model white = WhiteModel();
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  std::vector<AlbedoFrame> frames = Frames(white, rho, Lightings(3, white.kept_texels()));
  // Pixel 0 corrupted in frame 0 (marked invalid), pixel 1 valid in only one frame.
  frames[0].y(0, 0) = 1e6f;
  for (AlbedoFrame& f : frames) f.valid.assign(static_cast<size_t>(white.kept_pixels()), 1);
  frames[0].valid[0] = 0;
  frames[0].valid[1] = frames[1].valid[1] = 0;
  AlbedoOptions o = Exact();
  o.scale.albedo = 0.5;
  const AlbedoResult r = EstimateAlbedo(white, frames, o);
  EXPECT_TRUE(r.fitted[0]);
  EXPECT_FALSE(r.fitted[1]);
  std::vector<std::uint8_t> mask(r.fitted.begin(), r.fitted.end());
  EXPECT_LT(RelativeRmsAfterScale(r.albedo, rho, mask), 1e-3);
}

TEST(Albedo, WithPixelAlbedoEqualsBuildingTheScaledTransport) {
  const Model white = WhiteModel(1e-2);
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const Model scaled = WithPixelAlbedo(white, rho);
  Transport t = white.transport;
  t.A.Mutable()[0] = rho.cast<float>().asDiagonal() * t.A[0];
  Scene scene;
  scene.regularization = white.regularization;
  const Model built = BuildModel(std::move(t), scene);
  EXPECT_EQ(scaled.transport.A[0], built.transport.A[0]);
  EXPECT_LT((scaled.systems[0].B - built.systems[0].B).norm(), 1e-12 * built.systems[0].B.norm());
  EXPECT_EQ(scaled.transport.kept_pixels, white.transport.kept_pixels);
  EXPECT_THROW(WithPixelAlbedo(white, rho.head(3)), std::invalid_argument);
  EXPECT_THROW(WithPixelAlbedo(white, -rho), std::invalid_argument);
}

TEST(Albedo, RowAlbedoRatioRecoversAConstantFactor) {
  const Model white = WhiteModel(1e-2);
  const Eigen::VectorXd rho = TrueAlbedo(white.kept_pixels());
  const Eigen::VectorXd ratio = RowAlbedoRatio(white, WithPixelAlbedo(white, rho));
  EXPECT_LT((ratio - rho).cwiseAbs().maxCoeff(), 1e-5);
  double c = 0;
  EXPECT_NEAR(RelativeRmsAfterScale(2.0 * rho, rho, {}, &c), 0, 1e-12);
  EXPECT_NEAR(c, 0.5, 1e-12);
}

}  // namespace
}  // namespace umbra
