// The geometry of `umbra align` (estimator/pose_fit.h): the planar delta as a
// world transform, and the ray-cast silhouette of a moved object (a sphere
// seen from above, whose projection is known in closed form), with
// occlusion by the other surfaces and the bounds that must contain it.
#include "estimator/pose_fit.h"

#include <cmath>

#include <gtest/gtest.h>

#include "estimator/conventions.h"

namespace umbra {
namespace {

constexpr double kRadius = 0.1;

// A sphere resting on the ground at the origin, a ground plane, and a
// camera 2 m above looking straight down (160x120 pixels, f = 400 px).
Scene SphereScene(bool with_ground) {
  Scene scene;
  scene.camera = MakeLookAtCamera(Eigen::Vector3d(0, 0, 2), Eigen::Vector3d(0, 0, 0), 160, 120, 400);
  scene.surfaces.push_back(MakeSphere(Eigen::Vector3d(0, 0, kRadius), kRadius, 48, 96, Albedo{}, "ball"));
  if (with_ground) scene.surfaces.push_back(MakePlane(Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ(), 10, 10, Albedo{}, "ground"));
  return scene;
}

struct Moments {
  double area = 0, u = 0, v = 0;  // pixels (coverage-weighted), full-image pixel coordinates
};

Moments MomentsOf(const std::vector<float>& coverage, const PixelRect& roi) {
  Moments m;
  for (int y = 0; y < roi.height; ++y)
    for (int x = 0; x < roi.width; ++x) {
      const double c = coverage[static_cast<size_t>(y) * roi.width + x];
      m.area += c;
      m.u += c * (roi.x + x);
      m.v += c * (roi.y + y);
    }
  if (m.area > 0) m.u /= m.area, m.v /= m.area;
  return m;
}

TEST(PoseFit, DeltaTransformTurnsAndScalesAboutThePivotThenShifts) {
  const Eigen::Vector3d pivot(0.3, -0.2, 0.05);
  PlanarDelta delta;
  delta.dx = 0.01;
  delta.dy = -0.02;
  delta.theta_deg = 90;
  delta.scale = 2;
  const Eigen::Matrix4d m = DeltaTransform(delta, pivot);
  auto apply = [&](const Eigen::Vector3d& q) { return (m * q.homogeneous()).head<3>().eval(); };
  EXPECT_LT((apply(pivot) - (pivot + Eigen::Vector3d(0.01, -0.02, 0))).norm(), 1e-12);
  // One metre along +X from the pivot: turned to +Y, doubled.
  EXPECT_LT((apply(pivot + Eigen::Vector3d::UnitX()) - (pivot + Eigen::Vector3d(0.01, 1.98, 0))).norm(), 1e-12);
  EXPECT_LT((apply(pivot + Eigen::Vector3d::UnitZ()) - (pivot + Eigen::Vector3d(0.01, -0.02, 2))).norm(), 1e-12);
  EXPECT_TRUE(DeltaTransform(PlanarDelta{}, pivot).isApprox(Eigen::Matrix4d::Identity()));
}

TEST(PoseFit, CasterMeasuresTheObjectFromItsPivot) {
  const Scene scene = SphereScene(true);
  const SilhouetteCaster caster(scene, 0);
  EXPECT_LT(caster.pivot().head<2>().norm(), 1e-3);
  EXPECT_NEAR(caster.pivot().z(), 0.0, 1e-3);
  EXPECT_NEAR(caster.radius(), kRadius, 1e-3);
  EXPECT_NEAR(caster.height(), 2 * kRadius, 1e-3);
}

TEST(PoseFit, CoverageIsTheProjectedDiscAndFollowsTheDelta) {
  const Scene scene = SphereScene(true);
  const SilhouetteCaster caster(scene, 0);
  const PixelRect image{0, 0, scene.camera.width, scene.camera.height};
  // Seen from 2 m, the sphere's outline is a disc of angular radius asin(r / d).
  const double d = 2 - kRadius;
  const double r_px = 400 * std::tan(std::asin(kRadius / d));
  for (const PlanarDelta& delta : {PlanarDelta{}, PlanarDelta{0.05, -0.03, 30, 1}, PlanarDelta{0, 0, 0, 1.2}}) {
    std::atomic<long> rays{0};
    const std::vector<float> coverage = SilhouetteCoverage(caster, scene.camera, image, 4, delta, &rays);
    ASSERT_EQ(coverage.size(), static_cast<size_t>(image.area()));
    EXPECT_GT(rays.load(), image.area());  // the contour band got extra rays
    // A scaled sphere stays on the ground: its centre rises with it.
    const double scaled_r = kRadius * delta.scale, depth = 2 - scaled_r;
    const double expected_area = kPi * std::pow(400 * std::tan(std::asin(scaled_r / depth)), 2);
    const Moments m = MomentsOf(coverage, image);
    EXPECT_NEAR(m.area, expected_area, 0.02 * expected_area) << delta.dx << " " << delta.scale;
    double u, v;
    ASSERT_TRUE(scene.camera.Project(Eigen::Vector3d(delta.dx, delta.dy, scaled_r), &u, &v));
    // Off the optical axis the outline is a slightly eccentric ellipse: a
    // tenth of a pixel or so, against 10 pixels for a wrong delta.
    EXPECT_NEAR(m.u, u, 0.15) << delta.dx;
    EXPECT_NEAR(m.v, v, 0.15) << delta.dy;
    for (float c : coverage) ASSERT_TRUE(c >= 0 && c <= 1);
  }
  EXPECT_GT(r_px, 20);  // the disc is big enough for the checks above to mean something
}

TEST(PoseFit, OtherSurfacesHideTheObject) {
  Scene scene = SphereScene(false);
  // A sheet at 1 m between the camera and the ball, covering x > 0 only.
  scene.surfaces.push_back(MakePlane(Eigen::Vector3d(0.5, 0, 1), Eigen::Vector3d::UnitZ(), 1, 2, Albedo{}, "sheet"));
  const SilhouetteCaster caster(scene, 0);
  const PixelRect image{0, 0, scene.camera.width, scene.camera.height};
  const SilhouetteCaster unoccluded_caster(SphereScene(false), 0);
  const Moments hidden = MomentsOf(SilhouetteCoverage(caster, scene.camera, image, 4, PlanarDelta{}, nullptr), image);
  const Moments whole =
      MomentsOf(SilhouetteCoverage(unoccluded_caster, scene.camera, image, 4, PlanarDelta{}, nullptr), image);
  EXPECT_NEAR(hidden.area, whole.area / 2, 0.03 * whole.area);
  // Moved well under the sheet, nothing of it is seen.
  const Moments under =
      MomentsOf(SilhouetteCoverage(caster, scene.camera, image, 4, PlanarDelta{0.3, 0, 0, 1}, nullptr), image);
  EXPECT_EQ(under.area, 0);
}

TEST(PoseFit, BoundsContainEverySilhouetteWithinTheirReach) {
  const Scene scene = SphereScene(true);
  const SilhouetteCaster caster(scene, 0);
  const PixelRect image{0, 0, scene.camera.width, scene.camera.height};
  const double reach_m = 0.04;
  const PixelRect bounds = SilhouetteBounds(caster, scene.camera, PlanarDelta{}, reach_m, 0.1, 2);
  EXPECT_GT(bounds.area(), 0);
  EXPECT_LT(bounds.area(), image.area());
  for (const PlanarDelta& delta : {PlanarDelta{reach_m, 0, 0, 1}, PlanarDelta{0, -reach_m, 45, 1.1}}) {
    const std::vector<float> coverage = SilhouetteCoverage(caster, scene.camera, image, 2, delta, nullptr);
    for (int y = 0; y < image.height; ++y)
      for (int x = 0; x < image.width; ++x)
        if (coverage[static_cast<size_t>(y) * image.width + x] > 0) {
          ASSERT_TRUE(x >= bounds.x && x < bounds.x + bounds.width && y >= bounds.y && y < bounds.y + bounds.height)
              << x << "," << y;
        }
  }
  // Clipped to the image, and empty once the object is out of view.
  const PixelRect wide = SilhouetteBounds(caster, scene.camera, PlanarDelta{}, 5.0, 0, 0);
  EXPECT_EQ(wide.x, 0);
  EXPECT_EQ(wide.y, 0);
  EXPECT_EQ(wide.width, image.width);
  EXPECT_EQ(wide.height, image.height);
  EXPECT_EQ(SilhouetteBounds(caster, scene.camera, PlanarDelta{3.0, 0, 0, 1}, 0, 0, 0).area(), 0);
}

}  // namespace
}  // namespace umbra
