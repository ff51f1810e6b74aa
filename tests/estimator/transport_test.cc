// Analytic checks of the transport builder: a bare plane under a uniform sky,
// one lit texel, a sphere's shadow, an interreflection furnace, pruning,
// determinism.
#include "estimator/transport.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include "estimator/conventions.h"
#include "estimator/embree_scene.h"
#include "estimator/transport_geometry.h"

namespace umbra {
namespace {

CameraModel MakeCamera(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int size, double fx) {
  return MakeLookAtCamera(eye, target, size, size, fx);
}

Scene PlaneScene(double albedo, int env_h, int env_w) {
  Scene scene;
  scene.source = "test";
  Albedo a;
  a.constant.setConstant(static_cast<float>(albedo));
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, a, "ground"));
  scene.camera = MakeCamera({0, -1.0, 1.0}, {0, 0, 0}, 32, 40);
  scene.model.width = scene.model.height = 32;
  scene.model.env_height = env_h;
  scene.model.env_width = env_w;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  scene.model.texel_threshold = 0;
  return scene;
}

// rho/pi * integral over texel row of cos(theta) dw, for a +Z normal fully unoccluded.
double AnalyticTexel(const EnvGrid& grid, int row, double rho) {
  const double t0 = grid.ThetaEdge(row), t1 = grid.ThetaEdge(row + 1);
  if (t0 >= kPi / 2) return 0;
  const double t1c = std::min(t1, kPi / 2);
  const double s0 = std::sin(t0), s1 = std::sin(t1c);
  return rho / kPi * (2 * kPi / grid.width) * 0.5 * (s1 * s1 - s0 * s0);
}

int KeptIndex(const Transport& t, int texel) {
  for (size_t k = 0; k < t.kept_texels.size(); ++k)
    if (t.kept_texels[k] == texel) return static_cast<int>(k);
  return -1;
}

TEST(Transport, BarePlaneUnderUniformSkyGivesAlbedoTimesRadiance) {
  const double rho = 0.7, radiance = 2.5;
  Scene scene = PlaneScene(rho, 16, 32);
  const Transport t = BuildTransport(scene);
  ASSERT_EQ(t.channels, 1);
  ASSERT_GT(t.kept_pixels.size(), 500u);
  const Eigen::VectorXf y = t.A[0] * Eigen::VectorXf::Constant(t.A[0].cols(), static_cast<float>(radiance));
  for (Eigen::Index i = 0; i < y.size(); ++i) EXPECT_NEAR(y[i], rho * radiance, 0.01 * rho * radiance) << "pixel " << i;
}

TEST(Transport, OneLitTexelMatchesIntegralOfCosine) {
  const double rho = 0.8;
  Scene scene = PlaneScene(rho, 16, 32);
  const Transport t = BuildTransport(scene);
  for (int row : {0, 3, 7}) {
    const int texel = t.grid.Index(row, 5);
    const int k = KeptIndex(t, texel);
    ASSERT_GE(k, 0) << "texel row " << row << " was dropped";
    const double expected = AnalyticTexel(t.grid, row, rho);
    // Unoccluded texels are integrated in closed form (the control variate
    // in TraceTexel), so only float rounding remains.
    const double tolerance = 1e-4;
    for (Eigen::Index i = 0; i < t.A[0].rows(); ++i)
      EXPECT_NEAR(t.A[0](i, k), expected, tolerance * expected) << "row " << row << " pixel " << i;
  }
}

TEST(Transport, LowerHemisphereAndSkyPixelsAreLeftOut) {
  Scene scene = PlaneScene(0.5, 16, 32);
  scene.model.texel_threshold = 1e-3;
  // Look towards the horizon so that the top of the image sees nothing modelled.
  scene.camera = MakeCamera({0, -1.0, 0.3}, {0, 3.0, 0.2}, 32, 30);
  const Transport t = BuildTransport(scene);
  EXPECT_GT(t.stats.pixels_missed, 0);
  EXPECT_EQ(t.stats.pixels_kept + t.stats.pixels_missed + t.stats.pixels_partial, 32 * 32);
  // Every kept texel is in the upper hemisphere, and every upper texel is kept.
  for (int texel : t.kept_texels) EXPECT_LT(texel / t.grid.width, t.grid.height / 2) << "texel " << texel;
  EXPECT_EQ(t.stats.texels_kept, t.grid.size() / 2);
  EXPECT_EQ(t.stats.texels_dropped, t.grid.size() / 2);
  EXPECT_FALSE(t.stats.bounce_pass);
}

TEST(Transport, MaskedPixelsAreDropped) {
  Scene scene = PlaneScene(0.5, 8, 16);
  scene.model.mask.assign(32 * 32, 1);
  for (int i = 0; i < 32 * 10; ++i) scene.model.mask[i] = 0;
  const Transport t = BuildTransport(scene);
  EXPECT_EQ(t.stats.pixels_masked, 320);
  EXPECT_EQ(t.stats.pixels_kept, 32 * 32 - 320);
  EXPECT_EQ(t.kept_pixels.front(), 320);
}

// A sphere of radius r centred at height h above the plane, lit by one texel:
// summed over the plane, the missing fraction of that texel's light equals
// pi r^2 * Omega / integral_texel(w.z) (each direction's shadow ellipse has
// area pi r^2 / w.z). The camera looks straight down, so every pixel covers
// (height / fx)^2 of plane.
TEST(Transport, SphereShadowAreaMatchesProjection) {
  const double r = 0.1, h = 0.3, rho = 0.5;
  Scene scene;
  scene.source = "test";
  Albedo a;
  a.constant.setConstant(static_cast<float>(rho));
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, a, "ground"));
  Mesh sphere = MakeSphere({0, 0, h}, r, 64, 128, a, "sphere");
  sphere.observed = false;
  scene.surfaces.push_back(sphere);
  scene.model.env_height = 16;
  scene.model.env_width = 32;
  scene.model.width = scene.model.height = 64;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  scene.model.texel_threshold = 0;
  const EnvGrid grid{16, 32};
  const int row = 4, col = 0;  // elevation about 45 degrees, azimuth ~ +X
  const Eigen::Vector3d w = grid.CenterDirection(row, col);
  // The shadow's centre: the sphere centre projected along -w onto z = 0.
  const Eigen::Vector3d shadow = Eigen::Vector3d(0, 0, h) - w * (h / w.z());
  const double height = 3.0, fx = 64 * height / (8 * r);  // image spans 8 r
  scene.camera = MakeCamera({shadow.x(), shadow.y(), height}, {shadow.x(), shadow.y(), 0}, 64, fx);
  scene.model.width = scene.model.height = 64;
  const Transport t = BuildTransport(scene);
  EXPECT_GT(t.stats.pixels_unobserved, 0);
  const int k = KeptIndex(t, grid.Index(row, col));
  ASSERT_GE(k, 0);
  const double unoccluded = AnalyticTexel(grid, row, rho);
  double missing = 0;
  for (Eigen::Index i = 0; i < t.A[0].rows(); ++i) missing += 1.0 - t.A[0](i, k) / unoccluded;
  const double pixel_area = std::pow(height / fx, 2);
  const double measured = missing * pixel_area;
  const double integral_wz = AnalyticTexel(grid, row, kPi);  // integral of w.z over the texel
  const double expected = kPi * r * r * grid.SolidAngle(row) / integral_wz;
  EXPECT_NEAR(measured, expected, 0.05 * expected);
}

Scene SphereOnPlane(int bounces) {
  Scene scene;
  scene.source = "test";
  Albedo a;
  a.constant.setConstant(0.8f);
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, a, "ground"));
  scene.surfaces.push_back(MakeSphere({0, 0, 0.1}, 0.1, 32, 64, a, "sphere"));
  scene.camera = MakeCamera({0, -0.6, 0.5}, {0, 0, 0.05}, 24, 40);
  scene.model.width = scene.model.height = 24;
  scene.model.env_height = 8;
  scene.model.env_width = 16;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  scene.model.indirect_samples = 4;
  scene.model.texel_threshold = 0;
  scene.model.bounces = bounces;
  return scene;
}

// Furnace: under a uniform sky of radiance L, no surface of albedo rho can
// have radiance above rho * L, and interreflections only add light. The bound
// holds for the expectation; each pixel's indirect term is a Monte Carlo
// estimate (4 x 16 paths here), so per pixel it is checked with a margin of
// several standard deviations and exactly on the mean.
TEST(Transport, InterreflectionFurnaceStaysWithinEnergyBounds) {
  const Transport t0 = BuildTransport(SphereOnPlane(0));
  Scene two = SphereOnPlane(2);
  two.model.indirect_samples = 16;
  const Transport t2 = BuildTransport(two);
  ASSERT_EQ(t0.kept_pixels, t2.kept_pixels);
  ASSERT_TRUE(t2.stats.bounce_pass);
  const Eigen::VectorXf y0 = t0.A[0].rowwise().sum();
  const Eigen::VectorXf y2 = t2.A[0].rowwise().sum();
  double added = 0;
  for (Eigen::Index i = 0; i < y0.size(); ++i) {
    EXPECT_LE(y2[i], 0.8 * 1.12) << "pixel " << i << " far above rho * L";
    EXPECT_GE(y2[i], y0[i] * 0.999) << "pixel " << i << " lost light with bounces";
    added += y2[i] - y0[i];
  }
  EXPECT_LE(y2.mean(), 0.8) << "mean radiance above rho * L";
  EXPECT_GT(added / y0.size(), 1e-3) << "interreflections added no light next to the sphere";
  // A bare plane cannot see itself: bounces add nothing there.
  Scene bare = PlaneScene(0.8, 8, 16);
  bare.model.bounces = 2;
  const Transport tb = BuildTransport(bare);
  const Eigen::VectorXf yb = tb.A[0].rowwise().sum();
  for (Eigen::Index i = 0; i < yb.size(); ++i) EXPECT_NEAR(yb[i], 0.8, 0.008);
}

// Under a uniform sky of unit radiance, the light that arrives after b
// bounces is the albedo-series term: at most rho^(b+1) (every vertex of
// albedo rho, every path seeing surfaces only), and each bounce adds less
// than the one before (rho < 1 and the sky takes its share at every vertex).
// Per-pixel values are Monte Carlo estimates, so the check is on the mean.
TEST(Transport, ThreeBouncesConvergeUnderTheAlbedoSeries) {
  const double rho = 0.8;
  double mean[4];
  for (int b = 0; b <= 3; ++b) {
    Scene scene = SphereOnPlane(b);
    scene.model.indirect_samples = 16;
    const Transport t = BuildTransport(scene);
    ASSERT_EQ(t.stats.bounce_pass, b > 0);
    const Eigen::VectorXf y = t.A[0].rowwise().sum();
    mean[b] = y.mean();
    EXPECT_LE(y.maxCoeff(), rho * 1.12) << b << " bounces: a pixel far above rho * L";
  }
  std::printf("mean pixel value by bounces 0..3: %.5f %.5f %.5f %.5f\n", mean[0], mean[1], mean[2], mean[3]);
  EXPECT_LE(mean[3], rho) << "mean radiance above rho * L";
  double previous_added = INFINITY;
  for (int b = 1; b <= 3; ++b) {
    const double added = mean[b] - mean[b - 1];
    EXPECT_GT(added, 0) << "bounce " << b << " added no light";
    EXPECT_LE(added, std::pow(rho, b + 1)) << "bounce " << b << " above the albedo series";
    EXPECT_LT(added, previous_added) << "bounce " << b << " added more than bounce " << b - 1;
    previous_added = added;
  }
}

TEST(Transport, DeterministicForAnyThreadCount) {
  Scene scene = SphereOnPlane(3);
  Transport one, two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = BuildTransport(scene);
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = BuildTransport(scene);
  }
  ASSERT_EQ(one.A[0].rows(), two.A[0].rows());
  EXPECT_EQ((one.A[0] - two.A[0]).cwiseAbs().maxCoeff(), 0.0f);
  scene.model.seed = 2;
  const Transport other = BuildTransport(scene);
  EXPECT_GT((one.A[0] - other.A[0]).cwiseAbs().maxCoeff(), 0.0f) << "the seed changes nothing";
}

TEST(Transport, PacketAndSingleRayQueriesAgree) {
  const Scene scene = SphereOnPlane(0);
  const Transport packets = BuildTransport(scene, {}, RayQueries::kPackets16);
  const Transport single = BuildTransport(scene, {}, RayQueries::kSingle);
  ASSERT_EQ(packets.A[0].rows(), single.A[0].rows());
  ASSERT_EQ(packets.A[0].cols(), single.A[0].cols());
  EXPECT_EQ((packets.A[0] - single.A[0]).cwiseAbs().maxCoeff(), 0.0f);
}

// The fast builder draws the reference's rays in the reference's order, so
// A agrees with the original scalar builder up to float rounding.
TEST(Transport, FastPathMatchesScalarReference) {
  for (int bounces : {0, 3}) {
    Scene scene = SphereOnPlane(bounces);
    scene.model.indirect_samples = 2;
    // The benchmark's view and env (benchmarks/transport_benchmark.cc).
    scene.camera = MakeCamera({0, -0.6, 0.5}, {0, 0, 0.05}, 32, 50);
    scene.model.width = scene.model.height = 32;
    scene.model.env_height = 16;
    scene.model.env_width = 32;
    const Transport fast = BuildTransport(scene, {}, RayQueries::kPackets16);
    const Transport reference = BuildTransport(scene, {}, RayQueries::kReference);
    ASSERT_EQ(fast.kept_pixels, reference.kept_pixels) << "bounces " << bounces;
    ASSERT_EQ(fast.kept_texels, reference.kept_texels) << "bounces " << bounces;
    const double max_a = reference.A[0].cwiseAbs().maxCoeff();
    const double max_diff = (fast.A[0] - reference.A[0]).cwiseAbs().maxCoeff();
    EXPECT_LE(max_diff, 1e-5 * max_a) << "bounces " << bounces << ": max |dA| " << max_diff << " of max |A| " << max_a;
    EXPECT_EQ(fast.stats.rays, reference.stats.rays) << "bounces " << bounces;
  }
}

// ------------------------------------------------- bounce albedo map

std::shared_ptr<PixelAlbedoMap> UniformMap(const Scene& scene, float value) {
  auto map = std::make_shared<PixelAlbedoMap>();
  map->width = scene.model.width;
  map->height = scene.model.height;
  map->albedo.assign(static_cast<size_t>(map->width) * map->height, value);
  return map;
}

// The map decides the albedo of every point a bounce reaches and nothing
// else: at the surfaces' own 0.8 it changes no bit of A, and with one bounce
// the indirect part is linear in it (A = D + m B1), so halving it halves
// A - D while the direct part D stays.
TEST(Transport, BounceAlbedoMapSetsTheAlbedoOfEveryBounceVertex) {
  const Transport direct = BuildTransport(SphereOnPlane(0));
  Scene scene = SphereOnPlane(1);
  const Transport own = BuildTransport(scene);
  scene.bounce_albedo = UniformMap(scene, 0.8f);
  const Transport same = BuildTransport(scene);
  scene.bounce_albedo = UniformMap(scene, 0.4f);
  const Transport half = BuildTransport(scene);
  ASSERT_EQ(own.kept_pixels, same.kept_pixels);
  ASSERT_EQ(own.kept_pixels, half.kept_pixels);
  ASSERT_EQ(own.kept_pixels, direct.kept_pixels);
  EXPECT_EQ((own.A[0] - same.A[0]).cwiseAbs().maxCoeff(), 0.0f);
  const Eigen::MatrixXf bounce_own = own.A[0] - direct.A[0], bounce_half = half.A[0] - direct.A[0];
  ASSERT_GT(bounce_own.cwiseAbs().maxCoeff(), 1e-4f) << "no bounce light to scale";
  EXPECT_LE((bounce_half - 0.5f * bounce_own).cwiseAbs().maxCoeff(), 1e-6f * own.A[0].cwiseAbs().maxCoeff());
}

// A point the camera sees is answered from the pixel it projects to; one it
// does not see there (behind the sphere, or facing away) from the mean of
// the known pixels on its surface.
TEST(Transport, BounceAlbedoLookupUsesThePixelOnlyWhereTheCameraSeesThePoint) {
  Scene scene = SphereOnPlane(1);
  const CameraModel camera = scene.camera.Rescaled(scene.model.width, scene.model.height);
  const EmbreeScene embree(scene.surfaces);
  PixelAlbedoMap map;
  map.width = scene.model.width;
  map.height = scene.model.height;
  map.albedo.assign(static_cast<size_t>(map.width) * map.height, std::numeric_limits<float>::quiet_NaN());
  double ground_sum = 0, sphere_sum = 0;
  int ground_count = 0, sphere_count = 0;
  for (int v = 0; v < map.height; ++v)
    for (int u = 0; u < map.width; ++u) {
      const SurfaceHit hit = embree.Intersect(camera.CenterInWorld(), camera.RayDirectionInWorld(u, v));
      if (!hit.hit) continue;
      // Every pixel's value says where it is: a wrong pixel or a mean
      // answered where a pixel was due (or the reverse) shows.
      const float a = hit.surface == 0 ? 0.3f + 0.02f * static_cast<float>(u)
                                       : 0.1f + 0.004f * static_cast<float>(u + v);
      map.albedo[static_cast<size_t>(v) * map.width + u] = a;
      (hit.surface == 0 ? ground_sum : sphere_sum) += a;
      ++(hit.surface == 0 ? ground_count : sphere_count);
    }
  ASSERT_GT(ground_count, 0);
  ASSERT_GT(sphere_count, 0);
  const transport_detail::BounceAlbedoLookup lookup(embree, camera, map);
  EXPECT_NEAR(lookup.SurfaceMean(0), ground_sum / ground_count, 1e-5);
  EXPECT_NEAR(lookup.SurfaceMean(1), sphere_sum / sphere_count, 1e-5);
  // Seen: the ground where the centre ray of pixel (3, 20) meets it.
  const SurfaceHit seen = embree.Intersect(camera.CenterInWorld(), camera.RayDirectionInWorld(3, 20));
  ASSERT_TRUE(seen.hit);
  ASSERT_EQ(seen.surface, 0);
  EXPECT_FLOAT_EQ(lookup.At(seen), 0.3f + 0.02f * 3);
  // Hidden: the ground just behind the sphere, reached from above.
  const SurfaceHit behind = embree.Intersect({0, 0.13, 1.0}, {0, 0, -1});
  ASSERT_TRUE(behind.hit);
  ASSERT_EQ(behind.surface, 0);
  double u, v;
  ASSERT_TRUE(camera.Project(behind.point, &u, &v));
  ASSERT_TRUE(u >= 0 && v >= 0 && u < map.width && v < map.height) << "the hidden point must project into the image";
  const float over = map.albedo[static_cast<size_t>(std::lround(v)) * map.width + std::lround(u)];
  ASSERT_GT(std::abs(over - lookup.SurfaceMean(0)), 1e-4f) << "the test cannot tell the pixel from the mean";
  EXPECT_FLOAT_EQ(lookup.At(behind), lookup.SurfaceMean(0));
  // Facing away: the sphere's far side, reached from behind it.
  const SurfaceHit back = embree.Intersect({0, 1.0, 0.1}, {0, -1, 0});
  ASSERT_TRUE(back.hit);
  ASSERT_EQ(back.surface, 1);
  ASSERT_TRUE(camera.Project(back.point, &u, &v));
  const float front = map.albedo[static_cast<size_t>(std::lround(v)) * map.width + std::lround(u)];
  ASSERT_FALSE(std::isnan(front));
  ASSERT_GT(std::abs(front - lookup.SurfaceMean(1)), 1e-4f) << "the test cannot tell the front pixel from the mean";
  EXPECT_FLOAT_EQ(lookup.At(back), lookup.SurfaceMean(1));
}

// With a map that varies, the fast builder still draws the reference's rays.
TEST(Transport, FastPathMatchesScalarReferenceWithABounceAlbedoMap) {
  Scene scene = SphereOnPlane(2);
  scene.model.indirect_samples = 2;
  auto map = UniformMap(scene, 0.f);
  for (size_t i = 0; i < map->albedo.size(); ++i) map->albedo[i] = 0.2f + 0.6f * static_cast<float>(i % 7) / 6;
  scene.bounce_albedo = map;
  const Transport fast = BuildTransport(scene, {}, RayQueries::kPackets16);
  const Transport reference = BuildTransport(scene, {}, RayQueries::kReference);
  ASSERT_EQ(fast.kept_pixels, reference.kept_pixels);
  const double max_a = reference.A[0].cwiseAbs().maxCoeff();
  EXPECT_LE((fast.A[0] - reference.A[0]).cwiseAbs().maxCoeff(), 1e-5 * max_a);
  scene.bounce_albedo = nullptr;
  const Transport unmapped = BuildTransport(scene);
  EXPECT_GT((unmapped.A[0] - fast.A[0]).cwiseAbs().maxCoeff(), 1e-4 * max_a) << "the map changed nothing";
}

TEST(Transport, BounceAlbedoMapOfTheWrongSizeIsRefused) {
  Scene scene = SphereOnPlane(1);
  auto map = UniformMap(scene, 0.5f);
  map->width -= 1;
  scene.bounce_albedo = map;
  try {
    BuildTransport(scene);
    FAIL() << "a map of the wrong size was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("bounce albedo map"), std::string::npos) << e.what();
  }
  auto bad = UniformMap(scene, 1.5f);
  EXPECT_EQ(bad->Check(scene.model.width, scene.model.height).size(), 1u);
  auto unknown = UniformMap(scene, std::numeric_limits<float>::quiet_NaN());
  EXPECT_EQ(unknown->Check(scene.model.width, scene.model.height).size(), 1u);
}

TEST(Transport, ColouredAlbedoNeedsThreeChannels) {
  Scene scene = PlaneScene(0.5, 8, 16);
  scene.surfaces[0].albedo.constant = {0.8f, 0.4f, 0.2f};
  const Transport t = BuildTransport(scene);
  ASSERT_EQ(t.channels, 3);
  const Eigen::VectorXf r = t.A[0].rowwise().sum(), b = t.A[2].rowwise().sum();
  EXPECT_NEAR(r.mean(), 0.8, 0.01);
  EXPECT_NEAR(b.mean(), 0.2, 0.003);
  scene.input.mono = true;
  const Transport mono = BuildTransport(scene);
  ASSERT_EQ(mono.channels, 1);
  EXPECT_NEAR(mono.A[0].rowwise().sum().mean(), 0.2126 * 0.8 + 0.7152 * 0.4 + 0.0722 * 0.2, 0.01);
}

TEST(Transport, InvalidSceneIsRefused) {
  Scene scene = PlaneScene(0.5, 8, 16);
  scene.model.samples_per_texel = 0;
  EXPECT_THROW(BuildTransport(scene), std::runtime_error);
}

}  // namespace
}  // namespace umbra
