// The scene data model: pinhole camera geometry, textures and albedo, the
// plane and sphere generators, and validation.
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/scene.h"

namespace umbra {
namespace {

bool Contains(const std::vector<std::string>& errors, const std::string& needle) {
  return std::any_of(errors.begin(), errors.end(),
                     [&](const std::string& e) { return e.find(needle) != std::string::npos; });
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& e : v) s += "[" + e + "] ";
  return s;
}

// A camera at `eye` looking at `target` with world +Z up: camera x right, y
// down, z forward.
CameraModel LookAtCamera(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  CameraModel cam;
  cam.width = 640;
  cam.height = 480;
  cam.fx = 600;
  cam.fy = 590;
  cam.cx = 319.3;
  cam.cy = 241.7;
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_from_camera;
  world_from_camera << x, y, z;
  cam.camera_from_world_rotation = world_from_camera.transpose();
  cam.camera_from_world_translation = -cam.camera_from_world_rotation * eye;
  return cam;
}

TEST(CameraModel, LookAtCameraIsValidAndCentred) {
  const Eigen::Vector3d eye(1.0, -2.0, 0.7);
  const CameraModel cam = LookAtCamera(eye, Eigen::Vector3d(0, 0, 0.05));
  EXPECT_TRUE(cam.Check().empty()) << Join(cam.Check());
  EXPECT_NEAR((cam.CenterInWorld() - eye).norm(), 0, 1e-12);
  // The camera centre maps to the camera-frame origin.
  EXPECT_NEAR((cam.camera_from_world_rotation * cam.CenterInWorld() + cam.camera_from_world_translation).norm(), 0,
              1e-12);
  // The target projects to the principal point; the ray there points at it.
  double u, v;
  ASSERT_TRUE(cam.Project(Eigen::Vector3d(0, 0, 0.05), &u, &v));
  EXPECT_NEAR(u, cam.cx, 1e-9);
  EXPECT_NEAR(v, cam.cy, 1e-9);
  EXPECT_NEAR((cam.RayDirectionInWorld(cam.cx, cam.cy) - (Eigen::Vector3d(0, 0, 0.05) - eye).normalized()).norm(), 0,
              1e-12);
  // World +Z (up) is towards smaller v (image y points down).
  double u2, v2;
  ASSERT_TRUE(cam.Project(Eigen::Vector3d(0, 0, 0.15), &u2, &v2));
  EXPECT_LT(v2, v);
}

TEST(CameraModel, CenterInWorldOfAKnownPose) {
  CameraModel cam;
  // Rotation 90 degrees about world Z, then a translation.
  cam.camera_from_world_rotation = Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  cam.camera_from_world_translation = Eigen::Vector3d(1, 2, 3);
  // C = -R^T t; R^T rotates by -90 deg: (1, 2, 3) -> (2, -1, 3).
  const Eigen::Vector3d c = cam.CenterInWorld();
  EXPECT_NEAR((c - Eigen::Vector3d(-2, 1, -3)).norm(), 0, 1e-12) << c.transpose();
}

TEST(CameraModel, ProjectInvertsRayDirection) {
  const CameraModel cam = LookAtCamera(Eigen::Vector3d(0.3, -1.5, 0.9), Eigen::Vector3d(0.05, 0.02, 0.1));
  const Eigen::Vector3d c = cam.CenterInWorld();
  for (double u : {-0.5, 0.0, 17.25, 319.3, 500.0, 639.5})
    for (double v : {-0.5, 0.0, 100.5, 241.7, 479.5}) {
      const Eigen::Vector3d d = cam.RayDirectionInWorld(u, v);
      EXPECT_NEAR(d.norm(), 1.0, 1e-12);
      for (double t : {0.1, 1.0, 7.0}) {
        double pu, pv;
        ASSERT_TRUE(cam.Project(c + t * d, &pu, &pv));
        EXPECT_NEAR(pu, u, 1e-8);
        EXPECT_NEAR(pv, v, 1e-8);
      }
      // Behind the camera nothing projects.
      double pu, pv;
      EXPECT_FALSE(cam.Project(c - d, &pu, &pv));
    }
}

TEST(CameraModel, RayDirectionsFollowOpenCvAxes) {
  // Identity pose: camera axes are the world axes; x right, y down, z forward.
  CameraModel cam;
  cam.width = 100;
  cam.height = 80;
  cam.fx = cam.fy = 50;
  cam.cx = 49.5;
  cam.cy = 39.5;
  EXPECT_NEAR((cam.RayDirectionInWorld(49.5, 39.5) - Eigen::Vector3d::UnitZ()).norm(), 0, 1e-12);
  const Eigen::Vector3d right = cam.RayDirectionInWorld(99.5, 39.5);
  EXPECT_GT(right.x(), 0);
  EXPECT_NEAR(right.y(), 0, 1e-12);
  EXPECT_NEAR(right.x() / right.z(), 1.0, 1e-12);  // (99.5 - 49.5) / fx
  const Eigen::Vector3d down = cam.RayDirectionInWorld(49.5, 79.5);
  EXPECT_GT(down.y(), 0);
  double u, v;
  ASSERT_TRUE(cam.Project(Eigen::Vector3d(1, 2, 4), &u, &v));
  EXPECT_NEAR(u, 50 * 0.25 + 49.5, 1e-12);
  EXPECT_NEAR(v, 50 * 0.5 + 39.5, 1e-12);
  double pu, pv;
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(1, 2, 0), &pu, &pv));
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(1, 2, -1), &pu, &pv));
}

TEST(CameraModel, RescaledKeepsTheFieldOfView) {
  CameraModel cam = LookAtCamera(Eigen::Vector3d(0.2, -1.2, 0.6), Eigen::Vector3d(0, 0, 0.05));
  cam.distortion = {0.1, -0.05, 0.001, 0.002, 0.01};
  for (auto [nw, nh] : {std::pair{128, 96}, std::pair{160, 120}, std::pair{64, 64}, std::pair{1280, 960}}) {
    const CameraModel small = cam.Rescaled(nw, nh);
    EXPECT_EQ(small.width, nw);
    EXPECT_EQ(small.height, nh);
    EXPECT_TRUE(small.distortion.empty()) << "frames are undistorted before downsampling";
    EXPECT_TRUE(small.Check().empty()) << Join(small.Check());
    EXPECT_EQ(small.camera_from_world_rotation, cam.camera_from_world_rotation);
    EXPECT_EQ(small.camera_from_world_translation, cam.camera_from_world_translation);
    const double sx = static_cast<double>(nw) / cam.width, sy = static_cast<double>(nh) / cam.height;
    // Image edges map to image edges: the ray through native (-0.5, -0.5) is
    // the ray through model (-0.5, -0.5), and likewise for (W-0.5, H-0.5).
    const Eigen::Vector3d c = cam.CenterInWorld();
    struct Edge {
      double u, v, nu, nv;
    };
    for (const Edge& e : {Edge{-0.5, -0.5, -0.5, -0.5}, Edge{cam.width - 0.5, cam.height - 0.5, nw - 0.5, nh - 0.5},
                          Edge{-0.5, cam.height - 0.5, -0.5, nh - 0.5}}) {
      double pu, pv;
      ASSERT_TRUE(small.Project(c + 2.0 * cam.RayDirectionInWorld(e.u, e.v), &pu, &pv));
      EXPECT_NEAR(pu, e.nu, 1e-9);
      EXPECT_NEAR(pv, e.nv, 1e-9);
    }
    // Any world point: (u' + 0.5) = (u + 0.5) * s.
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> box(-0.3, 0.3);
    for (int k = 0; k < 50; ++k) {
      const Eigen::Vector3d p(box(rng), box(rng), 0.1 + box(rng));
      double u, v, su, sv;
      ASSERT_TRUE(cam.Project(p, &u, &v));
      ASSERT_TRUE(small.Project(p, &su, &sv));
      EXPECT_NEAR(su + 0.5, (u + 0.5) * sx, 1e-9);
      EXPECT_NEAR(sv + 0.5, (v + 0.5) * sy, 1e-9);
    }
  }
  // Rescaling to the same size changes nothing but the distortion.
  const CameraModel same = cam.Rescaled(cam.width, cam.height);
  EXPECT_DOUBLE_EQ(same.fx, cam.fx);
  EXPECT_DOUBLE_EQ(same.fy, cam.fy);
  EXPECT_DOUBLE_EQ(same.cx, cam.cx);
  EXPECT_DOUBLE_EQ(same.cy, cam.cy);
}

TEST(CameraModel, CheckReportsBadRotations) {
  const CameraModel good = LookAtCamera(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0, 0, 0));
  ASSERT_TRUE(good.Check().empty()) << Join(good.Check());
  const std::string what = "rotation";
  {
    CameraModel c = good;
    c.camera_from_world_rotation *= 1.01;  // not orthonormal
    EXPECT_TRUE(Contains(c.Check(), what)) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.camera_from_world_rotation.row(0) *= -1;  // reflection: R^T R = I but det = -1
    EXPECT_NEAR((c.camera_from_world_rotation.transpose() * c.camera_from_world_rotation -
                 Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
    EXPECT_TRUE(Contains(c.Check(), what)) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.camera_from_world_rotation(1, 2) = std::numeric_limits<double>::quiet_NaN();
    EXPECT_TRUE(Contains(c.Check(), what)) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.camera_from_world_rotation.setZero();
    EXPECT_TRUE(Contains(c.Check(), what)) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.camera_from_world_translation.x() = std::numeric_limits<double>::infinity();
    EXPECT_TRUE(Contains(c.Check(), "translation")) << Join(c.Check());
  }
  {
    // A tiny perturbation from re-orthonormalising is fine.
    CameraModel c = good;
    c.camera_from_world_rotation(0, 0) += 1e-9;
    EXPECT_TRUE(c.Check().empty()) << Join(c.Check());
  }
}

TEST(CameraModel, CheckReportsBadIntrinsicsAndDistortionCounts) {
  CameraModel good = LookAtCamera(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0, 0, 0));
  for (size_t n : {0u, 4u, 5u, 8u, 12u, 14u}) {
    CameraModel c = good;
    c.distortion.assign(n, 0.01);
    EXPECT_TRUE(c.Check().empty()) << n << " coefficients: " << Join(c.Check());
  }
  for (size_t n : {1u, 2u, 3u, 6u, 7u, 9u, 13u, 15u}) {
    CameraModel c = good;
    c.distortion.assign(n, 0.01);
    EXPECT_TRUE(Contains(c.Check(), "distortion")) << n << " coefficients: " << Join(c.Check());
    EXPECT_EQ(c.Check().size(), 1u) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.width = 0;
    EXPECT_TRUE(Contains(c.Check(), "width")) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.fx = -1;
    EXPECT_TRUE(Contains(c.Check(), "fx")) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.fy = std::numeric_limits<double>::quiet_NaN();
    EXPECT_TRUE(Contains(c.Check(), "fy")) << Join(c.Check());
  }
  {
    CameraModel c = good;
    c.cy = std::numeric_limits<double>::infinity();
    EXPECT_TRUE(Contains(c.Check(), "cy")) << Join(c.Check());
  }
  // The default camera is not usable.
  EXPECT_FALSE(CameraModel{}.Check().empty());
}

// The stated bounds (estimator/limits.h): intrinsics no camera has and a
// camera centre beyond what Embree's float rays can hold.
TEST(CameraModel, CheckReportsValuesBeyondTheStatedBounds) {
  const CameraModel good = LookAtCamera(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0, 0, 0));
  ASSERT_TRUE(good.Check().empty()) << Join(good.Check());
  auto expect = [&](const std::string& needle, const auto& damage) {
    CameraModel c = good;
    damage(&c);
    EXPECT_TRUE(Contains(c.Check(), needle)) << needle << ": " << Join(c.Check());
  };
  expect("fx", [](CameraModel* c) { c->fx = 1e300; });
  expect("fy", [](CameraModel* c) { c->fy = 1e6; });
  expect("cx", [](CameraModel* c) { c->cx = 1e9; });
  expect("cy", [](CameraModel* c) { c->cy = -1e5; });
  expect("distortion", [](CameraModel* c) { c->distortion = {0.1, 1e10, 0, 0}; });
  expect("centre", [](CameraModel* c) { c->camera_from_world_translation = Eigen::Vector3d(0, 0, 1e20); });
  expect("width", [](CameraModel* c) { c->width = 1 << 20; });
}

TEST(Scene, CheckReportsSurfacesBeyondFloatRaysAndOversizedGrids) {
  Scene scene;
  scene.camera = LookAtCamera(Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0, 0, 0));
  scene.model.width = scene.camera.width;
  scene.model.height = scene.camera.height;
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 10, 10, Albedo{}, "ground"));
  ASSERT_TRUE(scene.Check().empty()) << Join(scene.Check());
  Scene far = scene;
  far.surfaces[0] = MakePlane({0, 0, 0}, {0, 0, 1}, 1e20, 1e20, Albedo{}, "ground");
  EXPECT_TRUE(Contains(far.Check(), "surface 'ground' extends beyond 1e5 m")) << Join(far.Check());
  Scene wide = scene;
  wide.model.env_width = 100000;
  EXPECT_TRUE(Contains(wide.Check(), "model env must be at most")) << Join(wide.Check());
}

// A 2 x 2 texture: top row (v = 1) red, green; bottom row (v = 0) blue, white.
std::shared_ptr<Texture> TwoByTwo() {
  auto t = std::make_shared<Texture>();
  t->width = 2;
  t->height = 2;
  t->texels = {Eigen::Vector3f(1, 0, 0), Eigen::Vector3f(0, 1, 0),   // row 0 = top
               Eigen::Vector3f(0, 0, 1), Eigen::Vector3f(1, 1, 1)};  // row 1 = bottom
  return t;
}

void ExpectColor(const Eigen::Vector3f& got, const Eigen::Vector3f& want, float tol = 1e-6f) {
  EXPECT_NEAR(got.x(), want.x(), tol) << got.transpose() << " vs " << want.transpose();
  EXPECT_NEAR(got.y(), want.y(), tol) << got.transpose() << " vs " << want.transpose();
  EXPECT_NEAR(got.z(), want.z(), tol) << got.transpose() << " vs " << want.transpose();
}

TEST(Texture, TexelCentresAndUvConvention) {
  const auto t = TwoByTwo();
  // Texel centres: u = (col + 0.5) / width, v = 1 - (row + 0.5) / height.
  ExpectColor(t->Lookup(0.25f, 0.75f), {1, 0, 0});  // top-left
  ExpectColor(t->Lookup(0.75f, 0.75f), {0, 1, 0});  // top-right
  ExpectColor(t->Lookup(0.25f, 0.25f), {0, 0, 1});  // bottom-left: v = 0 is the bottom row
  ExpectColor(t->Lookup(0.75f, 0.25f), {1, 1, 1});  // bottom-right
}

TEST(Texture, BilinearBetweenCentres) {
  const auto t = TwoByTwo();
  // Halfway between the two top texels.
  ExpectColor(t->Lookup(0.5f, 0.75f), {0.5f, 0.5f, 0});
  // Halfway between top-left and bottom-left.
  ExpectColor(t->Lookup(0.25f, 0.5f), {0.5f, 0, 0.5f});
  // The middle: average of all four.
  ExpectColor(t->Lookup(0.5f, 0.5f), {0.5f, 0.5f, 0.5f});
  // A quarter of the way from top-left towards top-right: 0.75 red + 0.25 green.
  ExpectColor(t->Lookup(0.375f, 0.75f), {0.75f, 0.25f, 0});
  // Bilinear weights in both directions.
  const float fx = 0.3f, fy = 0.6f;  // fraction towards right / towards bottom
  const Eigen::Vector3f tl(1, 0, 0), tr(0, 1, 0), bl(0, 0, 1), br(1, 1, 1);
  const Eigen::Vector3f want = (1 - fy) * ((1 - fx) * tl + fx * tr) + fy * ((1 - fx) * bl + fx * br);
  ExpectColor(t->Lookup(0.25f + 0.5f * fx, 0.75f - 0.5f * fy), want, 1e-5f);
}

TEST(Texture, WrapsInUAndStaysInsideInV) {
  const auto t = TwoByTwo();
  // u wraps around: u and u + 1 give the same value; u = 0 blends col 1 and col 0.
  ExpectColor(t->Lookup(1.25f, 0.75f), t->Lookup(0.25f, 0.75f));
  ExpectColor(t->Lookup(-0.75f, 0.25f), t->Lookup(0.25f, 0.25f));
  ExpectColor(t->Lookup(0.0f, 0.75f), {0.5f, 0.5f, 0});
  // Below the bottom texel centre stays on the bottom row.
  ExpectColor(t->Lookup(0.25f, 0.01f), {0, 0, 1});
  ExpectColor(t->Lookup(0.25f, 0.0f), {0, 0, 1});
  // Above the top texel centre stays on the top row.
  ExpectColor(t->Lookup(0.25f, 0.99f), {1, 0, 0});
  // A value is always finite and in the texel range.
  for (float u = -1.0f; u <= 2.0f; u += 0.0625f)
    for (float v = 0.0f; v < 1.0f; v += 0.0625f) {
      const Eigen::Vector3f c = t->Lookup(u, v);
      EXPECT_TRUE(c.allFinite());
      EXPECT_GE(c.minCoeff(), -1e-6f);
      EXPECT_LE(c.maxCoeff(), 1 + 1e-6f);
    }
}

TEST(Texture, TopEdgeIsTheTopRow) {
  // conventions.h: UV (1,1) is the top-right of the texture image, and
  // MakePlane/MakeSphere put vertices at v = 1 exactly; a lookup there must
  // read the top row, continuously with v slightly below 1.
  const auto t = TwoByTwo();
  ExpectColor(t->Lookup(0.25f, 1.0f), t->Lookup(0.25f, 0.999f));
  ExpectColor(t->Lookup(0.25f, 1.0f), {1, 0, 0});
}

TEST(Texture, EmptyTextureIsZero) {
  Texture t;
  ExpectColor(t.Lookup(0.3f, 0.4f), {0, 0, 0});
}

TEST(Albedo, IsGrey) {
  Albedo a;
  EXPECT_TRUE(a.IsGrey());  // default 0.5 grey
  a.constant = {0.8f, 0.8f, 0.8f};
  EXPECT_TRUE(a.IsGrey());
  a.constant = {0.8f, 0.8f, 0.7f};
  EXPECT_FALSE(a.IsGrey());
  a.constant = {0.7f, 0.8f, 0.8f};
  EXPECT_FALSE(a.IsGrey());
  // A texture overrides the constant: grey texture with a coloured constant is grey.
  auto grey = std::make_shared<Texture>();
  grey->width = 2;
  grey->height = 1;
  grey->texels = {Eigen::Vector3f(0.1f, 0.1f, 0.1f), Eigen::Vector3f(0.9f, 0.9f, 0.9f)};
  a.texture = grey;
  EXPECT_TRUE(a.IsGrey());
  auto colour = std::make_shared<Texture>(*grey);
  colour->texels[1] = Eigen::Vector3f(0.9f, 0.9f, 0.8f);
  a.texture = colour;
  a.constant = {0.5f, 0.5f, 0.5f};
  EXPECT_FALSE(a.IsGrey());
}

TEST(MakePlane, PlusZNormalAxesAndUvs) {
  const Eigen::Vector3d centre(0.1, -0.2, 0.3);
  Albedo alb;
  const Mesh m = MakePlane(centre, Eigen::Vector3d(0, 0, 2), 2.0, 1.0, alb, "floor");
  EXPECT_EQ(m.name, "floor");
  ASSERT_EQ(m.positions.size(), 4u);
  ASSERT_EQ(m.uvs.size(), 4u);
  ASSERT_EQ(m.triangles.size(), 2u);
  // u axis +X (size 2), v axis +Y (size 1); UV (0,0) at centre - X - 0.5 Y.
  auto pos_at_uv = [&](float u, float v) -> Eigen::Vector3d {
    for (size_t k = 0; k < 4; ++k)
      if (m.uvs[k].x() == u && m.uvs[k].y() == v) return m.positions[k].cast<double>();
    ADD_FAILURE() << "no vertex with UV " << u << " " << v;
    return Eigen::Vector3d::Constant(NAN);
  };
  const double tol = 1e-6;
  EXPECT_NEAR((pos_at_uv(0, 0) - (centre + Eigen::Vector3d(-1, -0.5, 0))).norm(), 0, tol);
  EXPECT_NEAR((pos_at_uv(1, 0) - (centre + Eigen::Vector3d(1, -0.5, 0))).norm(), 0, tol);
  EXPECT_NEAR((pos_at_uv(1, 1) - (centre + Eigen::Vector3d(1, 0.5, 0))).norm(), 0, tol);
  EXPECT_NEAR((pos_at_uv(0, 1) - (centre + Eigen::Vector3d(-1, 0.5, 0))).norm(), 0, tol);
  // Both triangles are counter-clockwise seen from +Z (front = normal) and cover the rectangle.
  double area = 0;
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                          c = m.positions[t[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a);
    EXPECT_GT(n.z(), 0);
    EXPECT_NEAR(n.normalized().z(), 1.0, 1e-9);
    area += 0.5 * n.norm();
  }
  EXPECT_NEAR(area, 2.0, 1e-5);
  // The UV map is affine: interpolating UVs over a triangle gives positions on the grid.
  EXPECT_EQ(m.albedo.constant, alb.constant);
  EXPECT_TRUE(m.observed);
}

TEST(MakePlane, WindingFollowsAnyNormalAndAxesAreRightHanded) {
  const std::vector<Eigen::Vector3d> normals = {
      Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), -Eigen::Vector3d::UnitZ(),
      Eigen::Vector3d(1, 1, 1), Eigen::Vector3d(0.95, 0.1, 0.2), Eigen::Vector3d(-0.3, 0.2, 0.9)};
  for (const Eigen::Vector3d& n0 : normals) {
    const Eigen::Vector3d n = n0.normalized();
    const Mesh m = MakePlane(Eigen::Vector3d(1, 2, 3), n0, 0.6, 0.4, Albedo{});
    ASSERT_EQ(m.positions.size(), 4u);
    for (const Eigen::Vector3i& t : m.triangles) {
      const Eigen::Vector3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                            c = m.positions[t[2]].cast<double>();
      EXPECT_NEAR(((b - a).cross(c - a)).normalized().dot(n), 1.0, 1e-5) << n0.transpose();
    }
    // u = direction of increasing U, v = direction of increasing V; v = n x u.
    const Eigen::Vector3d p00 = m.positions[0].cast<double>();
    ASSERT_EQ(m.uvs[0], Eigen::Vector2f(0, 0));
    ASSERT_EQ(m.uvs[1], Eigen::Vector2f(1, 0));
    ASSERT_EQ(m.uvs[3], Eigen::Vector2f(0, 1));
    const Eigen::Vector3d u = (m.positions[1].cast<double>() - p00);
    const Eigen::Vector3d v = (m.positions[3].cast<double>() - p00);
    EXPECT_NEAR(u.norm(), 0.6, 1e-5);
    EXPECT_NEAR(v.norm(), 0.4, 1e-5);
    EXPECT_NEAR(u.normalized().dot(n), 0, 1e-5);
    EXPECT_NEAR((n.cross(u.normalized()) - v.normalized()).norm(), 0, 1e-5) << n0.transpose();
    // u is +X projected into the plane unless the normal is within 25 deg of X, then +Y.
    const bool near_x = std::abs(n.x()) > std::cos(25.0 * kPi / 180.0);
    const Eigen::Vector3d helper = near_x ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
    const Eigen::Vector3d expected_u = (helper - n * n.dot(helper)).normalized();
    EXPECT_NEAR((u.normalized() - expected_u).norm(), 0, 1e-5) << n0.transpose();
  }
}

// Signed volume of a closed triangle mesh (divergence theorem).
double SignedVolume(const Mesh& m) {
  double vol = 0;
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                          c = m.positions[t[2]].cast<double>();
    vol += a.dot(b.cross(c)) / 6.0;
  }
  return vol;
}

TEST(MakeSphere, ClosedWithOutwardWinding) {
  const Eigen::Vector3d centre(0.5, -1.0, 2.0);
  const double r = 0.3;
  const Mesh m = MakeSphere(centre, r, 64, 128, Albedo{}, "ball");
  EXPECT_EQ(m.name, "ball");
  ASSERT_FALSE(m.triangles.empty());
  EXPECT_EQ(m.uvs.size(), m.positions.size());
  for (const Eigen::Vector3f& p : m.positions) EXPECT_NEAR((p.cast<double>() - centre).norm(), r, 1e-6);
  for (const Eigen::Vector2f& uv : m.uvs) {
    EXPECT_GE(uv.minCoeff(), 0.0f);
    EXPECT_LE(uv.maxCoeff(), 1.0f);
  }
  // Signed volume: positive (outward) and close to the sphere's.
  const double vol = SignedVolume(m);
  const double sphere = 4.0 / 3.0 * kPi * r * r * r;
  EXPECT_GT(vol, 0);
  EXPECT_NEAR(vol / sphere, 1.0, 0.01);
  // Every triangle faces away from the centre and is non-degenerate.
  int inward = 0, degenerate = 0;
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3d a = m.positions[t[0]].cast<double>(), b = m.positions[t[1]].cast<double>(),
                          c = m.positions[t[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-14) {
      ++degenerate;
      continue;
    }
    if (n.dot((a + b + c) / 3 - centre) <= 0) ++inward;
  }
  EXPECT_EQ(inward, 0);
  EXPECT_EQ(degenerate, 0);
  // Closed: after welding coincident vertices, every undirected edge is shared
  // by exactly two triangles that traverse it in opposite directions.
  std::map<std::tuple<long, long, long>, int> weld;
  std::vector<int> id(m.positions.size());
  for (size_t k = 0; k < m.positions.size(); ++k) {
    const Eigen::Vector3d q = (m.positions[k].cast<double>() - centre) * 1e5;
    const auto key = std::make_tuple(std::lround(q.x()), std::lround(q.y()), std::lround(q.z()));
    auto [it, inserted] = weld.emplace(key, static_cast<int>(weld.size()));
    id[k] = it->second;
  }
  std::map<std::pair<int, int>, int> directed;
  for (const Eigen::Vector3i& t : m.triangles)
    for (int e = 0; e < 3; ++e) ++directed[{id[t[e]], id[t[(e + 1) % 3]]}];
  int unmatched = 0, repeated = 0;
  for (const auto& [edge, count] : directed) {
    if (count != 1) ++repeated;
    auto it = directed.find({edge.second, edge.first});
    if (it == directed.end() || it->second != count) ++unmatched;
  }
  EXPECT_EQ(unmatched, 0);
  EXPECT_EQ(repeated, 0);
  // Euler characteristic of a sphere: V - E + F = 2.
  const long v = static_cast<long>(weld.size()), e = static_cast<long>(directed.size()) / 2,
             f = static_cast<long>(m.triangles.size());
  EXPECT_EQ(v - e + f, 2);
}

TEST(MakeSphere, CoarseSphereStillClosedAndOutward) {
  const Mesh m = MakeSphere(Eigen::Vector3d::Zero(), 1.0, 2, 3, Albedo{});
  EXPECT_GT(SignedVolume(m), 0);
  // Octahedron-like: 2 rings x 3 segments = 6 triangles.
  EXPECT_EQ(m.triangles.size(), 6u);
}

Scene ValidScene() {
  Scene s;
  s.camera = LookAtCamera(Eigen::Vector3d(0.5, -1.0, 0.6), Eigen::Vector3d(0, 0, 0));
  s.surfaces.push_back(MakePlane(Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ(), 1, 1, Albedo{}, "ground"));
  return s;
}

TEST(Scene, ValidSceneHasNoErrors) {
  const Scene s = ValidScene();
  EXPECT_TRUE(s.Check().empty()) << Join(s.Check());
}

TEST(Scene, EmptySceneIsReported) {
  const Scene empty;
  const auto errors = empty.Check();
  EXPECT_FALSE(errors.empty());
  EXPECT_TRUE(Contains(errors, "no surfaces")) << Join(errors);
  EXPECT_TRUE(Contains(errors, "camera")) << Join(errors);
  Scene no_surfaces = ValidScene();
  no_surfaces.surfaces.clear();
  EXPECT_EQ(no_surfaces.Check().size(), 1u) << Join(no_surfaces.Check());
  EXPECT_TRUE(Contains(no_surfaces.Check(), "no surfaces"));
}

TEST(Scene, BadAlbedoIsReportedWithTheSurfaceName) {
  for (const Eigen::Vector3f& bad : {Eigen::Vector3f(1.5f, 0.5f, 0.5f), Eigen::Vector3f(0.5f, -0.1f, 0.5f),
                                     Eigen::Vector3f(0.5f, 0.5f, std::numeric_limits<float>::quiet_NaN()),
                                     Eigen::Vector3f(std::numeric_limits<float>::quiet_NaN(), 0.5f, 0.5f)}) {
    Scene s = ValidScene();
    s.surfaces[0].albedo.constant = bad;
    const auto errors = s.Check();
    EXPECT_TRUE(Contains(errors, "albedo")) << bad.transpose() << ": " << Join(errors);
    EXPECT_TRUE(Contains(errors, "'ground'")) << Join(errors);
  }
  // The bounds themselves are allowed.
  Scene s = ValidScene();
  s.surfaces[0].albedo.constant = {0, 1, 0};
  EXPECT_TRUE(s.Check().empty()) << Join(s.Check());
}

TEST(Scene, BadMeshesAreReported) {
  {
    Scene s = ValidScene();
    s.surfaces[0].triangles.push_back({0, 1, 4});
    EXPECT_TRUE(Contains(s.Check(), "index out of range")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.surfaces[0].triangles.clear();
    EXPECT_TRUE(Contains(s.Check(), "no triangles")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.surfaces[0].uvs.pop_back();
    EXPECT_TRUE(Contains(s.Check(), "UV count")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.surfaces[0].uvs.clear();
    s.surfaces[0].albedo.texture = TwoByTwo();
    EXPECT_TRUE(Contains(s.Check(), "texture but no UVs")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.surfaces[0].positions[2].y() = std::numeric_limits<float>::infinity();
    EXPECT_TRUE(Contains(s.Check(), "non-finite vertex")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.regularization.lambda_s = 0;
    s.regularization.lambda_r = 0;
    EXPECT_TRUE(Contains(s.Check(), "lambda")) << Join(s.Check());
  }
  {
    Scene s = ValidScene();
    s.model.mask.assign(10, 1);
    EXPECT_TRUE(Contains(s.Check(), "mask")) << Join(s.Check());
  }
}

TEST(Scene, NeedsOneChannel) {
  Scene s = ValidScene();
  EXPECT_TRUE(s.NeedsOneChannel());
  s.surfaces.push_back(MakeSphere(Eigen::Vector3d(0, 0, 0.2), 0.1, 8, 16, Albedo{}, "ball"));
  s.surfaces.back().albedo.constant = {0.7f, 0.7f, 0.7f};
  EXPECT_TRUE(s.NeedsOneChannel());
  s.surfaces.back().albedo.constant = {0.7f, 0.5f, 0.2f};
  EXPECT_FALSE(s.NeedsOneChannel());
  s.input.mono = true;  // a mono camera needs one channel whatever the albedo
  EXPECT_TRUE(s.NeedsOneChannel());
  s.input.mono = false;
  s.surfaces.back().albedo.constant = {0.7f, 0.7f, 0.7f};
  s.surfaces.back().albedo.texture = TwoByTwo();  // coloured texture
  EXPECT_FALSE(s.NeedsOneChannel());
}

}  // namespace
}  // namespace umbra
