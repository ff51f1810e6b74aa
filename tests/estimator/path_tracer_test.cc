// The independent path tracer: furnaces with known answers, determinism for
// any thread count, the distortion model against OpenCV, and the key check:
// on a direct-only scene it agrees with the transport builder (two
// independent integrators of the same light transport).
#include "estimator/path_tracer.h"

#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>
#include <tbb/global_control.h>
#include <opencv2/calib3d.hpp>

#include "estimator/conventions.h"
#include "estimator/equirect.h"
#include "estimator/transport.h"

namespace umbra {
namespace {

Albedo Grey(double rho) {
  Albedo a;
  a.constant.setConstant(static_cast<float>(rho));
  return a;
}

Scene BarePlaneFromAbove(double rho) {
  Scene scene;
  scene.source = "test";
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, Grey(rho), "ground"));
  scene.camera = MakeLookAtCamera({0.1, 0.2, 2.0}, {0.1, 0.2, 0.0}, 32, 32, 40);
  return scene;
}

// A sphere standing on a plane, seen obliquely; every pixel sees a surface.
Scene PlaneAndSphere(double rho_plane, double rho_sphere, int size) {
  Scene scene;
  scene.source = "test";
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, Grey(rho_plane), "ground"));
  scene.surfaces.push_back(MakeSphere({0, 0, 0.3}, 0.3, 48, 96, Grey(rho_sphere), "sphere"));
  scene.camera = MakeLookAtCamera({0, -1.6, 1.3}, {0, 0, 0.2}, size, size, size * 0.9);
  return scene;
}

TEST(PathTracer, FurnacePlaneUnderUniformSkyGivesAlbedoTimesRadiance) {
  const double rho = 0.5, radiance = 2.0;
  const Scene scene = BarePlaneFromAbove(rho);
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Constant(static_cast<float>(radiance)));
  RenderOptions options;
  options.samples_per_pixel = 64;
  RenderStats stats;
  const Eigen::MatrixXf image = RenderImage(scene, env, options, {}, &stats);
  ASSERT_EQ(image.rows(), 32 * 32);
  ASSERT_EQ(image.cols(), 3);
  double worst = 0;
  for (Eigen::Index i = 0; i < image.rows(); ++i)
    for (int c = 0; c < 3; ++c) {
      worst = std::max(worst, std::abs(image(i, c) - rho * radiance) / (rho * radiance));
      EXPECT_NEAR(image(i, c), rho * radiance, 0.02 * rho * radiance) << "pixel " << i;
    }
  std::printf("furnace: worst pixel error %.3f%% at 64 spp, %.3g rays\n", 100 * worst,
              static_cast<double>(stats.rays));
  EXPECT_EQ(stats.samples, 32u * 32u * 64u);
  EXPECT_EQ(stats.invalid_samples, 0u);
  // A camera and a BSDF ray per sample, a shadow ray when the env sample is
  // above the horizon (about half of them).
  EXPECT_GT(stats.rays, 2.3 * stats.samples);
  EXPECT_LT(stats.rays, 2.7 * stats.samples);
}

TEST(PathTracer, WhiteFurnaceConvergesToTheEnvRadianceWithEnoughBounces) {
  // Albedo 1 everywhere under a uniform env: every surface point radiates
  // exactly the env radiance, however many times light bounces.
  const Scene scene = PlaneAndSphere(1.0, 1.0, 24);
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Ones());
  RenderOptions options;
  options.samples_per_pixel = 64;
  options.max_bounces = 64;
  const Eigen::MatrixXf image = RenderImage(scene, env, options);
  EXPECT_NEAR(image.mean(), 1.0, 0.005);
  for (Eigen::Index i = 0; i < image.rows(); ++i) EXPECT_NEAR(image(i, 0), 1.0, 0.08) << "pixel " << i;
  // With direct light only, the sphere's lower half and the plane around its
  // foot lose the light that would bounce in: the image is darker.
  options.max_bounces = 0;
  const Eigen::MatrixXf direct = RenderImage(scene, env, options);
  EXPECT_LT(direct.mean(), image.mean() - 0.02);
  EXPECT_LE(direct.maxCoeff(), 1.02f);
}

// A spherical cavity with a small opening at the top (a nearly closed
// scene). From any point on a sphere's inner wall the form factor to a patch
// of the wall is the patch's share of the sphere's area, so every wall point
// sees the opening (area fraction h) alike and the wall radiance under a
// uniform env of radiance 1 is the geometric series
//   L = rho h (1 + rho (1 - h) + (rho (1 - h))^2 + ...) = rho h / (1 - rho (1 - h)).
// With rho = 1 it is 1 (the white furnace, however small the opening).
Scene Cavity(double rho, double cap_polar_deg, double* open_fraction) {
  const int rings = 180, segments = 360;
  const double radius = 1.0, cos_cap = std::cos(cap_polar_deg * kPi / 180);
  Mesh m;
  m.name = "cavity";
  m.albedo.constant = Eigen::Vector3f::Constant(static_cast<float>(rho));
  for (int r = 0; r <= rings; ++r)
    for (int c = 0; c < segments; ++c) {
      const double th = kPi * r / rings, ph = 2 * kPi * c / segments;
      m.positions.emplace_back(static_cast<float>(radius * std::sin(th) * std::cos(ph)),
                               static_cast<float>(radius * std::sin(th) * std::sin(ph)),
                               static_cast<float>(radius * std::cos(th)));
    }
  double total = 0, open = 0;
  auto area = [&](int a, int b, int c) {
    return 0.5 * (m.positions[b] - m.positions[a]).cast<double>().cross((m.positions[c] - m.positions[a]).cast<double>()).norm();
  };
  for (int r = 0; r < rings; ++r)
    for (int c = 0; c < segments; ++c) {
      const int a = r * segments + c, b = r * segments + (c + 1) % segments;
      const int d = (r + 1) * segments + c, e = (r + 1) * segments + (c + 1) % segments;
      const double quad = area(a, d, e) + area(a, e, b);
      total += quad;
      // Rows whose top edge lies inside the cap are left open.
      if (std::cos(kPi * (r + 1) / rings) > cos_cap) {
        open += quad;
        continue;
      }
      m.triangles.emplace_back(a, d, e);
      m.triangles.emplace_back(a, e, b);
    }
  *open_fraction = open / total;
  Scene scene;
  scene.surfaces.push_back(std::move(m));
  // Inside, at the centre, looking at the floor (away from the opening).
  scene.camera = MakeLookAtCamera({0, 0, 0}, {0, 0, -1}, 16, 16, 12);
  return scene;
}

TEST(PathTracer, NearlyClosedCavityConvergesToTheGeometricSeries) {
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Ones());
  RenderOptions options;
  options.samples_per_pixel = 256;
  options.max_bounces = 64;
  for (const auto& [rho, cap_deg] : std::vector<std::pair<double, double>>{{0.5, 37.0}, {1.0, 66.0}}) {
    double h = 0;
    const Scene scene = Cavity(rho, cap_deg, &h);
    const double expected = rho * h / (1 - rho * (1 - h));
    const Eigen::MatrixXf image = RenderImage(scene, env, options);
    std::printf("cavity rho %.1f, opening %.4f of the sphere: mean %.5f, series %.5f\n", rho, h, image.mean(),
                expected);
    EXPECT_NEAR(image.mean(), expected, 0.01 * expected) << "rho " << rho;
    // With one bounce only, the series is cut after two terms.
    RenderOptions few = options;
    few.max_bounces = 1;
    const double two_terms = rho * h * (1 + rho * (1 - h));
    EXPECT_NEAR(RenderImage(scene, env, few).mean(), two_terms, 0.02 * two_terms) << "rho " << rho;
  }
}

TEST(PathTracer, DeterministicForAnyThreadCount) {
  const Scene scene = PlaneAndSphere(0.8, 0.6, 24);
  const int h = 16, w = 32;
  std::vector<float> data(h * w * 3);
  for (size_t i = 0; i < data.size(); ++i) data[i] = 0.1f + static_cast<float>((i * 7919) % 97) / 20.0f;
  const EnvironmentLight env(h, w, 3, data, 25.0);
  RenderOptions options;
  options.samples_per_pixel = 9;
  options.max_bounces = 3;
  options.rr_start = 1;
  options.seed = 42;
  Eigen::MatrixXf one, two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = RenderImage(scene, env, options);
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = RenderImage(scene, env, options);
  }
  EXPECT_TRUE(one == two) << "max difference " << (one - two).cwiseAbs().maxCoeff();
  options.seed = 43;
  const Eigen::MatrixXf other = RenderImage(scene, env, options);
  EXPECT_FALSE(one == other);
  EXPECT_TRUE(one.allFinite());
}

TEST(PathTracer, CameraRaysThatMissSeeTheBackground) {
  Scene scene;
  scene.source = "test";
  scene.camera = MakeLookAtCamera({0, 0, 0}, {1, 0, 0}, 8, 8, 200);  // narrow view along +X, nothing there
  const int h = 8, w = 16;
  std::vector<float> data(h * w, 0.0f);
  data[3 * w + 0] = 3.0f;  // the pixel just above the horizon around phi = 11 deg
  data[4 * w + 0] = 3.0f;
  data[3 * w + 15] = 3.0f;
  data[4 * w + 15] = 3.0f;
  const EnvironmentLight env(h, w, 1, data);
  RenderOptions options;
  options.samples_per_pixel = 4;
  const Eigen::MatrixXf image = RenderImage(scene, env, options);
  EXPECT_NEAR(image.mean(), env.Radiance(Eigen::Vector3d::UnitX()).x(), 0.05);
  EXPECT_NEAR(image.mean(), 3.0, 0.05);
}

// OpenCV's own projection of normalised points (x, y, 1).
std::vector<cv::Point2d> OpenCvProject(const CameraModel& camera, const std::vector<Eigen::Vector2d>& points) {
  std::vector<cv::Point3d> object;
  for (const Eigen::Vector2d& p : points) object.emplace_back(p.x(), p.y(), 1.0);
  const cv::Mat K = (cv::Mat_<double>(3, 3) << camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  std::vector<cv::Point2d> image;
  cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, camera.distortion, image);
  return image;
}

TEST(PathTracer, DistortionMatchesOpenCvAndInvertsIt) {
  CameraModel camera = MakeLookAtCamera({0, 0, 1}, {0, 0, 0}, 640, 480, 500);
  const std::vector<std::vector<double>> models = {
      {-0.25, 0.08, 1e-3, -5e-4},
      {-0.28, 0.09, 8e-4, -4e-4, -0.015},
      {0.1, -0.05, 1e-3, 2e-3, 0.01, 0.02, -0.01, 0.005},
      {-0.2, 0.05, 1e-3, -1e-3, 0.01, 0.0, 0.0, 0.0, 1e-3, -2e-4, 5e-4, 1e-4},
      {-0.2, 0.05, 1e-3, -1e-3, 0.01, 0.0, 0.0, 0.0, 1e-3, -2e-4, 5e-4, 1e-4, 0.01, -0.02},
  };
  std::vector<Eigen::Vector2d> points;
  for (double x = -0.6; x <= 0.61; x += 0.1)
    for (double y = -0.45; y <= 0.46; y += 0.09) points.emplace_back(x, y);
  for (const std::vector<double>& k : models) {
    camera.distortion = k;
    const std::vector<cv::Point2d> reference = OpenCvProject(camera, points);
    for (size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector2d pixel = DistortNormalized(camera, points[i]);
      EXPECT_NEAR(pixel.x(), reference[i].x, 1e-6) << k.size() << " coefficients, point " << i;
      EXPECT_NEAR(pixel.y(), reference[i].y, 1e-6) << k.size() << " coefficients, point " << i;
      const Eigen::Vector2d back = UndistortPixel(camera, pixel.x(), pixel.y());
      EXPECT_NEAR(back.x(), points[i].x(), 1e-7) << k.size() << " coefficients, point " << i;
      EXPECT_NEAR(back.y(), points[i].y(), 1e-7) << k.size() << " coefficients, point " << i;
    }
  }
  camera.distortion.clear();
  const Eigen::Vector2d plain = UndistortPixel(camera, 100, 50);
  EXPECT_DOUBLE_EQ(plain.x(), (100 - camera.cx) / camera.fx);
  EXPECT_DOUBLE_EQ(plain.y(), (50 - camera.cy) / camera.fy);
}

TEST(PathTracer, DistortedCameraSeesThingsWhereTheDistortedProjectionPutsThem) {
  // A black sphere near the image corner in front of a uniform sky: its
  // centre must be dark at OpenCV's distorted projection, and the pinhole
  // projection (over ten pixels away under strong barrel distortion) bright.
  Scene scene;
  scene.source = "test";
  scene.camera = MakeLookAtCamera({0, 0, 0}, {0, 0, -1}, 160, 120, 120);
  scene.camera.distortion = {-0.4, 0.1, 0, 0, 0};
  const Eigen::Vector3d centre_in_camera(0.55, 0.4, 1.0);
  const Eigen::Vector3d centre =
      scene.camera.camera_from_world_rotation.transpose() * (centre_in_camera * 5.0 - scene.camera.camera_from_world_translation);
  scene.surfaces.push_back(MakeSphere(centre, 0.2, 24, 48, Grey(0.0), "ball"));
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Ones());
  RenderOptions options;
  options.samples_per_pixel = 4;
  const Eigen::MatrixXf image = RenderImage(scene, env, options);
  const std::vector<cv::Point2d> distorted = OpenCvProject(scene.camera, {Eigen::Vector2d(0.55, 0.4)});
  double pu, pv;
  ASSERT_TRUE(scene.camera.Project(centre, &pu, &pv));
  const int du = static_cast<int>(std::lround(distorted[0].x)), dv = static_cast<int>(std::lround(distorted[0].y));
  const int iu = static_cast<int>(std::lround(pu)), iv = static_cast<int>(std::lround(pv));
  ASSERT_GT(std::hypot(du - iu, dv - iv), 10.0) << "distortion too weak for this test";
  ASSERT_TRUE(du >= 0 && du < 160 && dv >= 0 && dv < 120);
  ASSERT_TRUE(iu >= 0 && iu < 160 && iv >= 0 && iv < 120);
  EXPECT_LT(image(dv * 160 + du, 0), 0.01f);
  EXPECT_GT(image(iv * 160 + iu, 0), 0.99f);
}

TEST(PathTracer, BadOptionsAreRejectedWithAReason) {
  const Scene scene = BarePlaneFromAbove(0.5);
  const EnvironmentLight env = EnvironmentLight::Constant(Eigen::Vector3f::Ones());
  RenderOptions options;
  options.samples_per_pixel = 0;
  options.max_bounces = -1;
  options.rr_start = -3;
  EXPECT_EQ(options.Check().size(), 3u);
  try {
    RenderImage(scene, env, options);
    FAIL() << "bad options accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("samples_per_pixel"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("max_bounces"), std::string::npos) << e.what();
  }
  Scene broken = scene;
  broken.camera.fx = 0;
  EXPECT_THROW(RenderImage(broken, env, RenderOptions{}), std::invalid_argument);
  // A bounce albedo map is the transport builder's stand-in for the
  // surfaces' albedo: a render with it would not be the scene's image.
  Scene mapped = scene;
  auto map = std::make_shared<PixelAlbedoMap>();
  map->width = scene.model.width;
  map->height = scene.model.height;
  map->albedo.assign(static_cast<size_t>(map->width) * map->height, 0.5f);
  mapped.bounce_albedo = map;
  EXPECT_THROW(RenderImage(mapped, env, RenderOptions{}), std::invalid_argument);
}

// ---------------------------------------------------------------- cross-check

// A smooth sky: brighter towards the zenith, a dim ground, and a soft warm
// lobe (Gaussian, 15 deg) at azimuth 60 deg, elevation 35 deg.
Eigen::Vector3f SmoothSky(const Eigen::Vector3d& d) {
  const Eigen::Vector3d lobe = AnglesToDirection(kPi / 2 - 35 * kPi / 180, 60 * kPi / 180);
  const double angle = std::acos(std::clamp(d.dot(lobe), -1.0, 1.0));
  const double sigma = 15 * kPi / 180;
  const double peak = 6.0 * std::exp(-0.5 * angle * angle / (sigma * sigma));
  const double sky = d.z() > 0 ? 0.3 + 0.7 * d.z() : 0.1;
  return Eigen::Vector3f(static_cast<float>(sky * 0.8 + peak), static_cast<float>(sky * 0.9 + 0.8 * peak),
                         static_cast<float>(sky * 1.0 + 0.6 * peak));
}

struct CrossCheck {
  double relative_rms = 0;  // ||render - A x|| / ||A x|| over kept pixels and channels
  double relative_mean = 0;  // (sum render - sum A x) / sum A x
};

// Rows of a full [texels x 3] map at the transport's kept texels.
Eigen::MatrixXd Kept(const Transport& transport, const Eigen::MatrixXd& full) {
  Eigen::MatrixXd kept(static_cast<Eigen::Index>(transport.kept_texels.size()), full.cols());
  for (size_t k = 0; k < transport.kept_texels.size(); ++k) kept.row(k) = full.row(transport.kept_texels[k]);
  return kept;
}

// Renders `env` and compares it with A x at the kept pixels of `transport`.
CrossCheck Compare(const Scene& scene, const Transport& transport, const EnvironmentLight& env,
                   const Eigen::MatrixXd& x_kept, int spp) {
  RenderOptions options;
  options.samples_per_pixel = spp;
  options.max_bounces = 0;
  const Eigen::MatrixXf image = RenderImage(scene, env, options);
  double diff2 = 0, ref2 = 0, sum_render = 0, sum_ref = 0;
  for (int c = 0; c < 3; ++c) {
    const Eigen::VectorXd y = transport.A[0].cast<double>() * x_kept.col(c);
    for (size_t k = 0; k < transport.kept_pixels.size(); ++k) {
      const double r = image(transport.kept_pixels[k], c);
      diff2 += (r - y[k]) * (r - y[k]);
      ref2 += y[k] * y[k];
      sum_render += r;
      sum_ref += y[k];
    }
  }
  return {std::sqrt(diff2 / ref2), (sum_render - sum_ref) / sum_ref};
}

TEST(PathTracer, AgreesWithTheTransportBuilderOnDirectLight) {
  const int size = 32, env_h = 32, env_w = 64, fine = 4;  // renderer's map: 128 x 256
  Scene scene = PlaneAndSphere(0.6, 0.8, size);
  scene.model.width = scene.model.height = size;  // model resolution = native
  scene.model.env_height = env_h;
  scene.model.env_width = env_w;
  scene.model.samples_per_pixel = 16;
  scene.model.samples_per_texel = 16;
  scene.model.bounces = 0;
  scene.model.texel_threshold = 0;
  const Transport transport = BuildTransport(scene);
  ASSERT_EQ(transport.channels, 1);
  // Texels below the ground's horizon have all-zero columns and are dropped
  // even at threshold 0; A x over the kept ones is the whole image.
  ASSERT_GT(transport.kept_texels.size(), static_cast<size_t>(env_h * env_w / 2));
  ASSERT_GT(transport.kept_pixels.size(), 0.95 * size * size);
  const EnvGrid coarse{env_h, env_w}, fine_grid{env_h * fine, env_w * fine};

  // (1) A smooth map at 4x the model's env resolution, looked up bilinearly,
  // against its solid-angle-weighted average on the model's grid.
  std::vector<float> data(static_cast<size_t>(fine_grid.size()) * 3);
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(coarse.size(), 3);
  for (int r = 0; r < fine_grid.height; ++r)
    for (int c = 0; c < fine_grid.width; ++c) {
      const Eigen::Vector3f value = SmoothSky(fine_grid.CenterDirection(r, c));
      for (int k = 0; k < 3; ++k) data[(static_cast<size_t>(r) * fine_grid.width + c) * 3 + k] = value[k];
      // Exact solid angles: the fine texels tile each coarse texel.
      x.row(coarse.Index(r / fine, c / fine)) +=
          value.cast<double>().transpose() * fine_grid.SolidAngle(r) / coarse.SolidAngle(r / fine);
    }
  const EnvironmentLight smooth(fine_grid.height, fine_grid.width, 3, data);
  const CrossCheck a = Compare(scene, transport, smooth, Kept(transport, x), 256);
  std::printf("smooth bilinear map vs A x: relative RMS %.2f%%, mean %+.2f%%\n", 100 * a.relative_rms,
              100 * a.relative_mean);
  EXPECT_LT(a.relative_rms, 0.05);
  EXPECT_LT(std::abs(a.relative_mean), 0.02);

  // (2) The same averages as a piecewise-constant map (nearest lookup): now
  // both integrate exactly the same function and only Monte Carlo noise of
  // either remains.
  std::vector<float> blocks(static_cast<size_t>(coarse.size()) * 3);
  for (int t = 0; t < coarse.size(); ++t)
    for (int k = 0; k < 3; ++k) blocks[static_cast<size_t>(t) * 3 + k] = static_cast<float>(x(t, k));
  const EnvironmentLight constant_texels(env_h, env_w, 3, blocks, 0.0, EnvLookup::kNearest);
  const CrossCheck b = Compare(scene, transport, constant_texels, Kept(transport, x), 256);
  std::printf("piecewise-constant map vs A x: relative RMS %.2f%%, mean %+.2f%%\n", 100 * b.relative_rms,
              100 * b.relative_mean);
  EXPECT_LT(b.relative_rms, 0.01);
  EXPECT_LT(std::abs(b.relative_mean), 0.005);
  // Convergence: the difference is the renderer's Monte Carlo noise (A's own
  // error is far smaller), so it must fall at least as fast as 1/sqrt(spp)
  // from 16 to 64 spp (a factor 2; stratification may make it faster).
  const CrossCheck at16 = Compare(scene, transport, constant_texels, Kept(transport, x), 16);
  const CrossCheck at64 = Compare(scene, transport, constant_texels, Kept(transport, x), 64);
  std::printf("piecewise-constant map vs A x: relative RMS %.2f%% at 16 spp, %.2f%% at 64 spp (ratio %.2f)\n",
              100 * at16.relative_rms, 100 * at64.relative_rms, at16.relative_rms / at64.relative_rms);
  EXPECT_GT(at16.relative_rms / at64.relative_rms, 1.7);
  EXPECT_GT(at64.relative_rms / b.relative_rms, 1.7);
}

}  // namespace
}  // namespace umbra

namespace umbra {
namespace {

// A sharp "sun" (a 2 x 2 pixel patch of radiance 2000 at 45 degrees
// elevation) over a dim sky, looked up piecewise constantly, so the exact
// irradiance of the bare plane is a sum over HDRI pixels:
//   E = sum_p L_p dphi (sin^2 t1 - sin^2 t0) / 2 over the upper hemisphere.
// At equal time (MIS traces two rays per sample, cosine sampling one, so it
// gets twice the samples) the RMS error with env importance sampling + MIS
// must be well below that of cosine sampling alone.
TEST(PathTracer, ImportanceSamplingPaysOff) {
  const int h = 64, w = 128;
  std::vector<float> data(static_cast<size_t>(h) * w * 3, 0.05f);
  for (int r = 15; r < 17; ++r)
    for (int c = 20; c < 22; ++c)
      for (int ch = 0; ch < 3; ++ch) data[(static_cast<size_t>(r) * w + c) * 3 + ch] = 2000.0f;
  const EnvironmentLight env(h, w, 3, data, 0.0, EnvLookup::kNearest);
  double irradiance = 0;
  for (int r = 0; r < h / 2; ++r) {
    const double t0 = kPi * r / h, t1 = kPi * (r + 1) / h;
    const double band = 2 * kPi / w * 0.5 * (std::pow(std::sin(t1), 2) - std::pow(std::sin(t0), 2));
    for (int c = 0; c < w; ++c) irradiance += data[(static_cast<size_t>(r) * w + c) * 3] * band;
  }
  const double rho = 0.5, exact = rho / kPi * irradiance;
  Scene scene = BarePlaneFromAbove(rho);
  scene.camera = MakeLookAtCamera({0.1, 0.2, 2.0}, {0.1, 0.2, 0.0}, 16, 16, 20);
  auto rms = [&](bool env_sampling, int spp) {
    RenderOptions options;
    options.max_bounces = 0;
    options.samples_per_pixel = spp;
    options.env_sampling = env_sampling;
    const Eigen::MatrixXf image = RenderImage(scene, env, options, {}, nullptr);
    return std::sqrt((image.col(0).cast<double>().array() - exact).square().mean()) / exact;
  };
  const double with_mis = rms(true, 16), cosine_only = rms(false, 32);
  EXPECT_LT(with_mis, 0.06) << "MIS at 16 spp";
  std::printf("relative RMS at equal time: MIS %.4f (16 spp), cosine only %.4f (32 spp)\n", with_mis, cosine_only);
  EXPECT_LT(with_mis, 0.25 * cosine_only) << "MIS " << with_mis << " vs cosine-only " << cosine_only;
  // Both are unbiased: with many samples cosine sampling gets there too.
  EXPECT_LT(rms(false, 4096), 0.1);
}

}  // namespace
}  // namespace umbra
