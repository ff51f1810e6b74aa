// The near-field occluder model against the independent path tracer: the
// change a capsule standing 2 m from a sphere on a plane causes, rendered
// with and without it (common random numbers, direct light), against the
// model's prediction from the same environment; the fit recovering the
// capsule's position from that rendered change with noise added; and a
// distant occluder (composited into the environment, as the recordings'
// distant_occluder does) preferred as distant by the likelihood ratio.
#include "estimator/near_field.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/environment.h"
#include "estimator/model.h"
#include "estimator/path_tracer.h"
#include "estimator/random.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

constexpr int kSide = 24;             // camera = model resolution: a rendered pixel is a model pixel
constexpr int kEnvH = 16, kEnvW = 32;  // texels of 11.25 degrees
constexpr double kDeg = kPi / 180;

Albedo Grey(double rho) {
  Albedo a;
  a.constant.setConstant(static_cast<float>(rho));
  return a;
}

Scene SphereOnPlane() {
  Scene scene;
  scene.source = "near_field_test";
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 60, 60, Grey(0.8), "ground"));
  scene.surfaces.push_back(MakeSphere({0, 0, 0.2}, 0.2, 32, 64, Grey(0.6), "sphere"));
  scene.camera = MakeLookAtCamera({0, -1.0, 1.0}, {0, 0, 0.1}, kSide, kSide, kSide * 1.2);
  scene.model.width = scene.model.height = kSide;
  scene.model.env_height = kEnvH;
  scene.model.env_width = kEnvW;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  scene.model.texel_threshold = 0;
  return scene;
}

// A sky of 0.5 with a bright sun in one texel (elevation 17-28 degrees,
// azimuth 270-281: towards -Y, so a capsule at +Y shades the view from it
// only through the sky, and one towards -Y shades the ground in view).
std::vector<float> Sky(double sun_azimuth_deg) {
  std::vector<float> sky(static_cast<size_t>(kEnvH * kEnvW), 0.5f);
  const int row = 5, col = static_cast<int>(sun_azimuth_deg / (360.0 / kEnvW));
  sky[static_cast<size_t>(row * kEnvW + col)] = 60.0f;
  return sky;
}

struct World {
  Scene scene;
  Model model;
  std::vector<float> sky;
  Eigen::MatrixXd x;  // the sky at the kept texels
};

World MakeWorld(double sun_azimuth_deg) {
  World w{SphereOnPlane(), {}, Sky(sun_azimuth_deg), {}};
  w.scene.regularization.lambda_s = 1e-3;
  w.scene.regularization.lambda_r = 1e-4;
  w.model = BuildModel(BuildTransport(w.scene), w.scene);
  w.x.resize(w.model.kept_texels(), 1);
  for (int n = 0; n < w.model.kept_texels(); ++n) w.x(n, 0) = w.sky[static_cast<size_t>(w.model.transport.kept_texels[n])];
  return w;
}

// Path-traced luminance at the kept pixels, direct light only.
Eigen::MatrixXf Render(const Scene& scene, const Model& model, const std::vector<float>& sky, std::uint64_t seed) {
  const EnvironmentLight env(kEnvH, kEnvW, 1, sky, 0.0, EnvLookup::kNearest);
  RenderOptions options;
  options.samples_per_pixel = 1024;
  options.max_bounces = 0;
  options.seed = seed;
  const Eigen::MatrixXf image = RenderImage(scene, env, options);
  Eigen::MatrixXf y(model.kept_pixels(), 1);
  for (int i = 0; i < model.kept_pixels(); ++i) y(i, 0) = image(model.transport.kept_pixels[i], 0);
  return y;
}

// The rendered change of a capsule at (x, y): with minus without, same seed.
Eigen::MatrixXf RenderedChange(const World& w, double x, double y) {
  Scene with = w.scene;
  with.surfaces.push_back(MakeCapsule(x, y, 0, 1.75, 0.225, Grey(0.0)));
  return Render(with, w.model, w.sky, 3) - Render(w.scene, w.model, w.sky, 3);
}

TEST(NearField, TracesTheTransportsFootprintPoints) {
  const World w = MakeWorld(275);
  const NearFieldModel near(w.model, w.scene);
  EXPECT_EQ(near.kept_pixels(), w.model.kept_pixels());
  EXPECT_EQ(near.points_per_pixel(), 4);
  EXPECT_EQ(near.pixels_without_points(), 0);
  Scene other = w.scene;
  other.model.width = 12;
  EXPECT_THROW(NearFieldModel(w.model, other), std::invalid_argument);
  NearFieldModel settable(w.model, w.scene);  // more channels than a frame has, or the wrong texel count
  EXPECT_THROW(settable.SetEnvironment(Eigen::MatrixXd::Ones(w.model.kept_texels(), 4)), std::invalid_argument);
  EXPECT_THROW(settable.SetEnvironment(Eigen::MatrixXd::Ones(w.model.kept_texels() + 1, 1)), std::invalid_argument);
  NearFieldOptions bad;
  bad.radius_m = 2;  // wider than half the height
  EXPECT_THROW(NearFieldModel(w.model, w.scene, bad), std::invalid_argument);
}

// The capsule 2 m away towards the sun (azimuth 275): its shadow crosses
// the view. The prediction's error against the renders is bounded by the
// renderer's noise (1024 spp, common seed: it cancels where nothing
// changed) plus the model's discretisation: the capsule's silhouette as a
// box, four footprint points per pixel and the sun spread over its texel.
TEST(NearField, PredictionMatchesAPathTracedCapsule) {
  World w = MakeWorld(275);
  NearFieldModel near(w.model, w.scene);
  near.SetEnvironment(w.x);
  // Towards the sun (its shadow in view), to the side, and on the camera's far side (the sky it blocks only).
  for (const auto& [az, d] : std::vector<std::pair<double, double>>{{275, 2.0}, {200, 2.0}, {95, 3.5}}) {
    const double x = d * std::cos(az * kDeg), y = d * std::sin(az * kDeg);
    const Eigen::MatrixXf truth = RenderedChange(w, x, y);
    const Eigen::MatrixXf predicted = near.Predict(x, y);
    const double rel = (predicted - truth).norm() / truth.norm();
    const double scale = predicted.col(0).dot(truth.col(0)) / truth.squaredNorm();
    std::printf("capsule at azimuth %.0f: |truth| %.4f |predicted| %.4f, relative error %.3f, scale %.3f\n", az,
                truth.norm(), predicted.norm(), rel, scale);
    EXPECT_LT(truth.maxCoeff(), 1e-3) << "a black capsule only removes light";
    EXPECT_LT(rel, 0.25) << az;
    EXPECT_NEAR(scale, 1.0, 0.15) << az;
  }
}

TEST(NearField, FitRecoversTheRenderedCapsulesPosition) {
  World w = MakeWorld(275);
  NearFieldModel near(w.model, w.scene);
  near.SetEnvironment(w.x);
  Random rng(5, 1);
  const double sigma = 0.001;
  for (const auto& [az, d] : std::vector<std::pair<double, double>>{{275, 2.0}, {250, 3.0}, {300, 5.0}}) {
    const double x = d * std::cos(az * kDeg), y = d * std::sin(az * kDeg);
    Eigen::MatrixXf dy = RenderedChange(w, x, y);
    for (int i = 0; i < dy.rows(); ++i) dy(i, 0) += static_cast<float>(sigma * rng.Gaussian());
    const Eigen::VectorXd weight = Eigen::VectorXd::Constant(dy.rows(), 1 / (sigma * sigma));
    const NearFieldFit fit = near.Fit(dy, weight, az + 12);  // seeded 12 degrees off
    std::printf("truth (%.2f, %.2f) az %.0f d %.1f: fit (%.2f, %.2f) az %.1f d %.2f, z %.1f, distant z %.1f, log LR %.1f, "
                "%d predictions\n",
                x, y, az, d, fit.x_m, fit.y_m, fit.azimuth_deg, fit.distance_m, fit.z_near, fit.z_distant,
                fit.log_likelihood_ratio, fit.evaluations);
    ASSERT_TRUE(fit.ok);
    double daz = std::fmod(std::abs(fit.azimuth_deg - az), 360.0);
    daz = std::min(daz, 360 - daz);
    // At 5 m the capsule (5 deg wide) is less than half a texel (11.25 deg)
    // of this small env, and the parallax across the half-metre scene is
    // small: the score is flat over several degrees and along the
    // size-distance ridge (the distance rests on the amplitude bounds,
    // [0.7, 1.4]: 0.84-1.2 in size; z 15.8-15.9 from the truth to 1.27 d and
    // 7 deg off), so one texel and 30 % there.
    EXPECT_LT(daz, d < 4 ? 3.0 : 11.25) << az;
    EXPECT_LT(std::abs(fit.distance_m - d) / d, d < 4 ? 0.15 : 0.30) << az;
    EXPECT_GT(fit.log_likelihood_ratio, 0) << "a near capsule is better explained as near";
    EXPECT_GT(fit.amplitude, 0.7 - 1e-9);
    EXPECT_LT(fit.amplitude, 1.4 + 1e-9);
  }
}

// fast_search (the lit band, the batched grid, the distant boxes
// through their Gram matrix) against the direct sums over A's columns:
// the same predictions and the same fit up to rounding, on three channels
// with a pixel whose dy is not finite in one of them (so the channels'
// weights differ) and with a gain direction profiled out.
TEST(NearField, FastSearchAgreesWithTheDirectSums) {
  World w = MakeWorld(275);
  NearFieldOptions direct_options;
  direct_options.fast_search = false;
  NearFieldModel fast(w.model, w.scene), direct(w.model, w.scene, direct_options);
  Eigen::MatrixXd x3(w.x.rows(), 3);
  x3 << w.x, 0.8 * w.x, 1.3 * w.x;
  fast.SetEnvironment(x3);
  direct.SetEnvironment(x3);
  for (const auto& [px, py] : std::vector<std::pair<double, double>>{{0.2, -2.0}, {-2.5, 1.0}, {0.9, 0.1}})
    for (const auto& [stride, points] : std::vector<std::pair<int, int>>{{1, 0}, {3, 1}, {2, 2}}) {
      const Eigen::MatrixXf a = fast.Predict(px, py, stride, points), b = direct.Predict(px, py, stride, points);
      ASSERT_GT(b.norm(), 0);
      EXPECT_LT((a - b).norm(), 1e-6 * b.norm()) << px << ", " << py << " stride " << stride;
    }
  const double x = 2.0 * std::cos(275 * kDeg), y = 2.0 * std::sin(275 * kDeg);
  Eigen::MatrixXf dy = direct.Predict(x, y);
  Random rng(7, 1);
  for (int i = 0; i < dy.rows(); ++i)
    for (int c = 0; c < 3; ++c) dy(i, c) += static_cast<float>(0.001 * rng.Gaussian());
  dy(5, 1) = std::numeric_limits<float>::quiet_NaN();
  const Eigen::VectorXd weight = Eigen::VectorXd::Constant(dy.rows(), 1e6);
  const Eigen::MatrixXf reference = Eigen::MatrixXf::Constant(dy.rows(), 3, 0.5f);
  for (const Eigen::MatrixXf* gain : {static_cast<const Eigen::MatrixXf*>(nullptr), &reference}) {
    const NearFieldFit a = fast.Fit(dy, weight, 280, gain), b = direct.Fit(dy, weight, 280, gain);
    ASSERT_TRUE(a.ok);
    ASSERT_TRUE(b.ok);
    EXPECT_NEAR(a.x_m, b.x_m, 1e-3);
    EXPECT_NEAR(a.y_m, b.y_m, 1e-3);
    EXPECT_NEAR(a.z_near, b.z_near, 1e-6 * b.z_near);
    EXPECT_NEAR(a.z_distant, b.z_distant, 1e-6 * b.z_distant);
    EXPECT_NEAR(a.distant_azimuth_deg, b.distant_azimuth_deg, 1e-3);
    EXPECT_EQ(a.evaluations, b.evaluations);
  }
}

// A dark box at infinity (azimuth 240-270, elevation 0-30) composited into
// the sky: the fit's likelihood ratio prefers the distant explanation.
TEST(NearField, LikelihoodRatioPrefersDistantForACompositedOccluder) {
  World w = MakeWorld(275);
  NearFieldModel near(w.model, w.scene);
  near.SetEnvironment(w.x);
  std::vector<float> dark = w.sky;
  for (int r = 0; r < kEnvH; ++r)
    for (int c = 0; c < kEnvW; ++c) {
      const double el = 90 - (r + 0.5) * 180.0 / kEnvH, az = (c + 0.5) * 360.0 / kEnvW;
      if (el >= 0 && el <= 30 && az >= 240 && az <= 270) dark[static_cast<size_t>(r * kEnvW + c)] *= 0.05f;
    }
  Eigen::MatrixXf dy = Render(w.scene, w.model, dark, 3) - Render(w.scene, w.model, w.sky, 3);
  Random rng(6, 1);
  const double sigma = 0.002;
  for (int i = 0; i < dy.rows(); ++i) dy(i, 0) += static_cast<float>(sigma * rng.Gaussian());
  const NearFieldFit fit = near.Fit(dy, Eigen::VectorXd::Constant(dy.rows(), 1 / (sigma * sigma)), 255);
  std::printf("composited box: near z %.1f at (%.2f, %.2f) d %.2f, distant z %.1f at az %.1f width %.1f top %.1f, log LR %.1f\n",
              fit.z_near, fit.x_m, fit.y_m, fit.distance_m, fit.z_distant, fit.distant_azimuth_deg, fit.distant_width_deg,
              fit.distant_top_deg, fit.log_likelihood_ratio);
  EXPECT_GT(fit.z_distant, 10);
  EXPECT_LT(fit.log_likelihood_ratio, 0);
}

}  // namespace
}  // namespace umbra
