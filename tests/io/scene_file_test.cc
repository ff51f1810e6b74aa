#include "io/scene_file.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/mesh_io.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

void WriteFile(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  ASSERT_TRUE(out.good()) << path;
}

// A closed unit cube [0,1]^3, counter-clockwise seen from outside, with quads.
const char kCubeObj[] =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 1 1 1\n"
    "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";

// The camera block with the extrinsics given as `extrinsics` (already indented).
std::string Camera(const std::string& extrinsics) {
  return "camera:\n"
         "  width: 640\n"
         "  height: 480\n"
         "  fx: 800.0\n"
         "  fy: 810.0\n"
         "  cx: 319.5\n"
         "  cy: 239.5\n" +
         extrinsics;
}

const char kRvec[] = "  rvec: [2.0, 0.3, -0.4]\n  tvec: [0.1, -0.2, 1.5]\n";

const char kSurfaces[] =
    "surfaces:\n"
    "  - mesh: cube.obj\n"
    "    albedo: 0.5\n";

std::string Full() {
  return Camera(kRvec) +
         "  distortion: [0.1, -0.05, 0.001, 0.002, 0.01]\n"
         "model:\n"
         "  width: 64\n"
         "  height: 48\n"
         "  env: {height: 16, width: 32}\n"
         "  samples_per_pixel: 2\n"
         "  samples_per_texel: 8\n"
         "  bounces: 1\n"
         "  indirect_samples: 3\n"
         "  seed: 7\n"
         "  texel_threshold: 2.5e-3\n"
         "surfaces:\n"
         "  - mesh: meshes/cube.obj\n"
         "    name: box\n"
         "    translation: [1, 2, 3]\n"
         "    rotation: {axis: [0, 0, 1], degrees: 90}\n"
         "    scale: [2, 1, 1]\n"
         "    albedo: [0.2, 0.4, 0.6]\n"
         "    observed: false\n"
         "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: [20, 10]}\n"
         "    name: ground\n"
         "    albedo: 0.8\n"
         "regularization: {lambda_s: 0.5, lambda_r: 1.0e-3}\n"
         "input: {encoding: gamma, gamma: 2.4, saturation: 0.95, mono: true}\n";
}

class SceneFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir("scene_file");
    WriteFile(dir_ / "cube.obj", kCubeObj);
    WriteFile(dir_ / "meshes" / "cube.obj", kCubeObj);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Write(const std::string& text, const std::string& name = "scene.yaml") {
    WriteFile(dir_ / name, text);
    return (dir_ / name).string();
  }
  // The ConfigError LoadScene throws for `text` (fails the test if it loads).
  ConfigError ErrorFor(const std::string& text) {
    const std::string path = Write(text);
    try {
      LoadScene(path);
    } catch (const ConfigError& e) {
      return e;
    }
    ADD_FAILURE() << "scene loaded but should not have:\n" << text;
    return ConfigError(path, 0, "", "no error");
  }

  fs::path dir_;
};

TEST_F(SceneFileTest, FullSceneLoadsWithTheRightValues) {
  const std::string path = Write(Full());
  const Scene scene = LoadScene(path);
  EXPECT_EQ(scene.source, path);
  EXPECT_EQ(scene.hash.size(), 16u);

  const CameraModel& camera = scene.camera;
  EXPECT_EQ(camera.width, 640);
  EXPECT_EQ(camera.height, 480);
  EXPECT_EQ(camera.fx, 800.0);
  EXPECT_EQ(camera.fy, 810.0);
  EXPECT_EQ(camera.cx, 319.5);
  EXPECT_EQ(camera.cy, 239.5);
  EXPECT_EQ(camera.distortion, (std::vector<double>{0.1, -0.05, 0.001, 0.002, 0.01}));
  cv::Mat rotation;
  cv::Rodrigues(cv::Vec3d(2.0, 0.3, -0.4), rotation);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      EXPECT_NEAR(camera.camera_from_world_rotation(r, c), rotation.at<double>(r, c), 1e-12);
  EXPECT_EQ(camera.camera_from_world_translation, Eigen::Vector3d(0.1, -0.2, 1.5));

  const ModelOptions& model = scene.model;
  EXPECT_EQ(model.width, 64);
  EXPECT_EQ(model.height, 48);
  EXPECT_EQ(model.env_height, 16);
  EXPECT_EQ(model.env_width, 32);
  EXPECT_EQ(model.samples_per_pixel, 2);
  EXPECT_EQ(model.samples_per_texel, 8);
  EXPECT_EQ(model.bounces, 1);
  EXPECT_EQ(model.indirect_samples, 3);
  EXPECT_EQ(model.seed, 7u);
  EXPECT_EQ(model.texel_threshold, 2.5e-3);
  EXPECT_TRUE(model.mask.empty());

  ASSERT_EQ(scene.surfaces.size(), 2u);
  const Mesh& box = scene.surfaces[0];
  EXPECT_EQ(box.name, "box");
  EXPECT_FALSE(box.observed);
  EXPECT_EQ(box.albedo.constant, Eigen::Vector3f(0.2f, 0.4f, 0.6f));
  ASSERT_EQ(box.positions.size(), 8u);
  EXPECT_EQ(box.triangles.size(), 12u);
  // p_world = T R S p: vertex (1, 1, 1) -> S (2, 1, 1) -> Rz(90) (-1, 2, 1) -> + (1, 2, 3).
  EXPECT_LT((box.positions[7] - Eigen::Vector3f(0, 4, 4)).norm(), 1e-6f) << box.positions[7].transpose();
  MeshData as_data{box.positions, box.triangles, {}};
  EXPECT_NEAR(SignedVolume(as_data), 2.0, 1e-5);

  const Mesh& ground = scene.surfaces[1];
  EXPECT_EQ(ground.name, "ground");
  EXPECT_TRUE(ground.observed);
  EXPECT_EQ(ground.albedo.constant, Eigen::Vector3f::Constant(0.8f));
  EXPECT_EQ(ground.uvs.size(), ground.positions.size());

  EXPECT_EQ(scene.regularization.lambda_s, 0.5);
  EXPECT_EQ(scene.regularization.lambda_r, 1e-3);
  EXPECT_EQ(scene.input.encoding, Encoding::kGamma);
  EXPECT_EQ(scene.input.gamma, 2.4);
  EXPECT_EQ(scene.input.saturation, 0.95);
  EXPECT_TRUE(scene.input.mono);
}

TEST_F(SceneFileTest, DefaultsComeFromTheSceneStructs) {
  const Scene scene = LoadScene(Write(Camera(kRvec) + kSurfaces));
  const ModelOptions defaults;
  EXPECT_EQ(scene.model.width, defaults.width);
  EXPECT_EQ(scene.model.env_width, defaults.env_width);
  EXPECT_EQ(scene.model.samples_per_texel, defaults.samples_per_texel);
  EXPECT_EQ(scene.regularization.lambda_s, Regularization().lambda_s);
  EXPECT_EQ(scene.input.encoding, Encoding::kSrgb);
  EXPECT_EQ(scene.surfaces[0].name, "cube");  // the file stem
  EXPECT_TRUE(scene.surfaces[0].observed);
  EXPECT_TRUE(scene.camera.distortion.empty());
}

TEST_F(SceneFileTest, ExtrinsicFormsAgree) {
  cv::Mat rotation;
  cv::Rodrigues(cv::Vec3d(2.0, 0.3, -0.4), rotation);
  auto number = [](double x) {
    char text[40];
    std::snprintf(text, sizeof(text), "%.17g", x);
    return std::string(text);
  };
  const double t[3] = {0.1, -0.2, 1.5};
  std::string nested = "  R:\n", flat = "  R: [", cfw_nested = "  camera_from_world:\n",
              cfw_flat = "  camera_from_world: [";
  for (int r = 0; r < 3; ++r) {
    nested += "    - [";
    cfw_nested += "    - [";
    for (int c = 0; c < 3; ++c) {
      const std::string x = number(rotation.at<double>(r, c));
      nested += x + (c < 2 ? ", " : "]\n");
      flat += x + ", ";
      cfw_nested += x + ", ";
      cfw_flat += x + ", ";
    }
    cfw_nested += number(t[r]) + "]\n";
    cfw_flat += number(t[r]) + ", ";
  }
  flat.resize(flat.size() - 2);
  flat += "]\n  t: [0.1, -0.2, 1.5]\n";
  nested += "  t: [0.1, -0.2, 1.5]\n";
  cfw_nested += "    - [0, 0, 0, 1]\n";
  cfw_flat += "0, 0, 0, 1]\n";

  const CameraModel reference = LoadScene(Write(Camera(kRvec) + kSurfaces)).camera;
  for (const std::string& form : {nested, flat, cfw_nested, cfw_flat}) {
    SCOPED_TRACE(form);
    const CameraModel camera = LoadScene(Write(Camera(form) + kSurfaces)).camera;
    EXPECT_LT(
        (camera.camera_from_world_rotation - reference.camera_from_world_rotation).cwiseAbs().maxCoeff(),
        1e-12);
    EXPECT_LT((camera.camera_from_world_translation - reference.camera_from_world_translation).norm(), 1e-15);
  }
  // Both forms at once, and none, are errors.
  ConfigError both = ErrorFor(Camera(std::string(kRvec) + nested) + kSurfaces);
  EXPECT_EQ(both.key(), "camera.R") << both.what();
  EXPECT_EQ(both.line(), 10) << both.what();
  ConfigError none = ErrorFor(Camera("") + kSurfaces);
  EXPECT_EQ(none.key(), "camera") << none.what();
  EXPECT_NE(std::string(none.what()).find("no extrinsics"), std::string::npos);
  // A rotation that is not one.
  ConfigError skew = ErrorFor(Camera("  R: [1, 0, 0, 0, 1, 0, 0, 0.5, 1]\n  t: [0, 0, 1]\n") + kSurfaces);
  EXPECT_EQ(skew.key(), "camera.R") << skew.what();
}

TEST_F(SceneFileTest, UnknownKeyNamesKeyLineAndAllowedKeys) {
  // Line 4 is `fxx`.
  const std::string text = "camera:\n  width: 640\n  height: 480\n  fxx: 800.0\n";
  const ConfigError error = ErrorFor(text);
  const std::string what = error.what();
  EXPECT_EQ(error.line(), 4) << what;
  EXPECT_EQ(error.key(), "camera.fxx") << what;
  EXPECT_EQ(what.rfind((dir_ / "scene.yaml").string() +
                           ":4: camera.fxx: unknown key 'fxx' (allowed: width, height, fx,",
                       0),
            0u)
      << what;

  // Inside a list item, with the item's index in the key path.
  const std::string nested = Camera(kRvec) +
                             "surfaces:\n"
                             "  - mesh: cube.obj\n"
                             "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4}\n"
                             "    albdo: 0.5\n";
  const ConfigError item = ErrorFor(nested);
  EXPECT_EQ(item.key(), "surfaces[1].albdo") << item.what();
  EXPECT_EQ(item.line(), 13) << item.what();
  EXPECT_NE(std::string(item.what()).find("allowed: plane, name, albedo, observed"), std::string::npos)
      << item.what();

  const ConfigError top = ErrorFor(Camera(kRvec) + kSurfaces + "regularisation: {lambda_s: 1}\n");
  EXPECT_EQ(top.key(), "regularisation") << top.what();
  EXPECT_EQ(top.line(), 13) << top.what();
}

TEST_F(SceneFileTest, MissingRequiredKeysAreErrors) {
  const ConfigError fy = ErrorFor("camera:\n  width: 640\n  height: 480\n  fx: 800.0\n  cx: 1\n  cy: 1\n" +
                                  std::string(kRvec) + kSurfaces);
  EXPECT_EQ(fy.key(), "camera.fy") << fy.what();
  EXPECT_EQ(fy.line(), 1) << fy.what();
  EXPECT_NE(std::string(fy.what()).find("required key is missing"), std::string::npos);

  EXPECT_EQ(ErrorFor(Camera(kRvec)).key(), "surfaces");
  EXPECT_EQ(ErrorFor(Camera("  rvec: [0, 0, 0]\n") + kSurfaces).key(), "camera.tvec");
  EXPECT_EQ(ErrorFor(Camera(kRvec) + "surfaces: []\n").key(), "surfaces");
  EXPECT_EQ(ErrorFor(Camera(kRvec) + "surfaces:\n  - plane: {normal: [0, 0, 1], size: 2}\n").key(),
            "surfaces[0].plane.center");
  const ConfigError neither = ErrorFor(Camera(kRvec) + "surfaces:\n  - albedo: 0.5\n");
  EXPECT_EQ(neither.key(), "surfaces[0]") << neither.what();
  const ConfigError both = ErrorFor(Camera(kRvec) + "surfaces:\n  - mesh: cube.obj\n    plane: {}\n");
  EXPECT_EQ(both.key(), "surfaces[0].plane") << both.what();
}

TEST_F(SceneFileTest, WrongTypesNameTheKey) {
  std::string text = Full();
  text.replace(text.find("fy: 810.0"), 9, "fy: fast");
  ConfigError error = ErrorFor(text);
  EXPECT_EQ(error.key(), "camera.fy") << error.what();
  EXPECT_EQ(error.line(), 5) << error.what();
  EXPECT_NE(std::string(error.what()).find(":5: camera.fy: expected a number, got 'fast'"), std::string::npos)
      << error.what();

  text = Full();
  text.replace(text.find("width: 64\n"), 9, "width: \"64\"");
  EXPECT_EQ(ErrorFor(text).key(), "model.width");
  text = Full();
  text.replace(text.find("samples_per_pixel: 2"), 20, "samples_per_pixel: 2.5");
  EXPECT_EQ(ErrorFor(text).key(), "model.samples_per_pixel");
  text = Full();
  text.replace(text.find("observed: false"), 15, "observed: maybe");
  EXPECT_EQ(ErrorFor(text).key(), "surfaces[0].observed");
  text = Full();
  text.replace(text.find("albedo: [0.2, 0.4, 0.6]"), 23, "albedo: [0.2, 0.4]");
  EXPECT_EQ(ErrorFor(text).key(), "surfaces[0].albedo");
  text = Full();
  text.replace(text.find("albedo: 0.8"), 11, "albedo: 1.5");
  EXPECT_EQ(ErrorFor(text).key(), "surfaces[1].albedo");
  text = Full();
  text.replace(text.find("env: {height: 16, width: 32}"), 28, "env: 16");
  EXPECT_EQ(ErrorFor(text).key(), "model.env");
  text = Full();
  text.replace(text.find("translation: [1, 2, 3]"), 22, "translation: [1, x, 3]");
  EXPECT_EQ(ErrorFor(text).key(), "surfaces[0].translation[1]");
  text = Full();
  text.replace(text.find("encoding: gamma"), 15, "encoding: log");
  const ConfigError encoding = ErrorFor(text);
  EXPECT_EQ(encoding.key(), "input.encoding");
  EXPECT_NE(std::string(encoding.what()).find("srgb, gamma, linear"), std::string::npos);
}

TEST_F(SceneFileTest, SceneCheckErrorsAreReportedWithFileAndSection) {
  std::string text = Full();
  text.replace(text.find("fx: 800.0"), 9, "fx: -800.0");
  text.replace(text.find("bounces: 1"), 10, "bounces: 7");
  const ConfigError error = ErrorFor(text);
  const std::string what = error.what();
  const std::string file = (dir_ / "scene.yaml").string();
  EXPECT_NE(what.find(file + ":1: camera: camera fx and fy must be positive"), std::string::npos) << what;
  EXPECT_NE(what.find(file + ":11: model: model bounces must be 0, 1, 2 or 3"), std::string::npos) << what;
}

// Coordinates float rays cannot hold (Embree aborted on a camera at 1e20 m;
// a 1e20 m plane silently vanished) are refused naming the key.
TEST_F(SceneFileTest, RefusesCoordinatesBeyondWhatFloatRaysHold) {
  struct Case {
    std::string from, to, key;
  };
  const std::vector<Case> cases = {
      {"tvec: [0.1, -0.2, 1.5]", "tvec: [0, 0, 1e20]", "camera.tvec"},
      {"tvec: [0.1, -0.2, 1.5]", "tvec: [0, 0, 1e30]", "camera.tvec"},
      {"tvec: [0.1, -0.2, 1.5]", "tvec: [0, 2e5, 0]", "camera.tvec"},
      {"size: [20, 10]", "size: 1e20", "surfaces[1].plane.size"},
      {"center: [0, 0, 0]", "center: [0, 0, -1e7]", "surfaces[1].plane.center"},
      {"translation: [1, 2, 3]", "translation: [1, 2, 3e9]", "surfaces[0].translation"},
      {"scale: [2, 1, 1]", "scale: [2, 1e12, 1]", "surfaces[0]"},  // mesh extent
  };
  for (const Case& c : cases) {
    std::string text = Full();
    text.replace(text.find(c.from), c.from.size(), c.to);
    const ConfigError error = ErrorFor(text);
    EXPECT_EQ(error.key(), c.key) << c.to << ": " << error.what();
    EXPECT_NE(std::string(error.what()).find((dir_ / "scene.yaml").string()), std::string::npos) << error.what();
    EXPECT_NE(std::string(error.what()).find("1e5 m"), std::string::npos) << error.what();
  }
  // 1e5 m itself is fine.
  std::string text = Full();
  text.replace(text.find("translation: [1, 2, 3]"), 22, "translation: [1, 2, 9e4]");
  EXPECT_NO_THROW(LoadScene(Write(text)));
}

TEST_F(SceneFileTest, RefusesIntrinsicsNoCameraHasNamingTheKey) {
  struct Case {
    std::string from, to, key;
  };
  const std::vector<Case> cases = {
      {"fx: 800.0", "fx: 1e300", "camera.fx"},
      {"fy: 810.0", "fy: 2e6", "camera.fy"},
      {"cx: 319.5", "cx: 1e9", "camera.cx"},
      {"cy: 239.5", "cy: -5000", "camera.cy"},
      {"distortion: [0.1, -0.05, 0.001, 0.002, 0.01]", "distortion: [0.1, 1e10, 0.001, 0.002, 0.01]",
       "camera.distortion"},
  };
  for (const Case& c : cases) {
    std::string text = Full();
    text.replace(text.find(c.from), c.from.size(), c.to);
    const ConfigError error = ErrorFor(text);
    EXPECT_EQ(error.key(), c.key) << c.to << ": " << error.what();
  }
}

// env 100000 x 16 ran for 84 s and 3.5 GB before bad_alloc.
TEST_F(SceneFileTest, RefusesAnEnvGridBeyondTheStatedMaximum) {
  std::string text = Full();
  text.replace(text.find("env: {height: 16, width: 32}"), 28, "env: {height: 16, width: 100000}");
  EXPECT_EQ(ErrorFor(text).key(), "model.env.width");
  text = Full();
  text.replace(text.find("env: {height: 16, width: 32}"), 28, "env: {height: 100000, width: 32}");
  EXPECT_EQ(ErrorFor(text).key(), "model.env.height");
  // Each side within bounds, but texels x pixels beyond what a transport may hold.
  text = Full();
  text.replace(text.find("width: 64\n  height: 48"), 22, "width: 4096\n  height: 4096");
  text.replace(text.find("env: {height: 16, width: 32}"), 28, "env: {height: 64, width: 128}");
  const std::string what = ErrorFor(text).what();
  EXPECT_NE(what.find("2^31"), std::string::npos) << what;
}

// /dev/zero as a scene grew to 4 GB in 8 s; a huge file is refused before reading.
TEST_F(SceneFileTest, RefusesNonRegularAndOversizedFilesBeforeReading) {
  try {
    LoadScene("/dev/zero");
    ADD_FAILURE() << "/dev/zero loaded";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/zero: not a regular file"), std::string::npos) << e.what();
  }
  const std::string big = Write(Full() + "#" + std::string(17 << 20, 'x') + "\n", "big.yaml");
  try {
    LoadScene(big);
    ADD_FAILURE() << "a 17 MiB scene loaded";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("more than the 16.0 MiB allowed"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(big), std::string::npos) << e.what();
  }
}

TEST_F(SceneFileTest, MissingMeshFileIsNamed) {
  const ConfigError error = ErrorFor(Camera(kRvec) + "surfaces:\n  - mesh: nowhere/missing.obj\n");
  const std::string what = error.what();
  EXPECT_EQ(error.key(), "surfaces[0].mesh") << what;
  EXPECT_EQ(error.line(), 11) << what;
  EXPECT_NE(what.find((dir_ / "nowhere" / "missing.obj").string()), std::string::npos) << what;

  // A broken mesh: the mesh reader's message (file and line) is kept.
  WriteFile(dir_ / "broken.obj", "v 0 0 0\nf 1 2 3\n");
  const ConfigError broken = ErrorFor(Camera(kRvec) + "surfaces:\n  - mesh: broken.obj\n");
  EXPECT_NE(std::string(broken.what()).find("surfaces[0].mesh: " + (dir_ / "broken.obj").string() + ":2:"),
            std::string::npos)
      << broken.what();
}

TEST_F(SceneFileTest, PlaneWithNormalPlusZHasUAxisPlusX) {
  const Scene scene = LoadScene(
      Write(Camera(kRvec) + "surfaces:\n  - plane: {center: [1, 2, 0], normal: [0, 0, 1], size: 4}\n"));
  const Mesh& plane = scene.surfaces[0];
  EXPECT_EQ(plane.name, "plane");
  // Corner 0 has uv (0, 0), corner 1 uv (1, 0): the u axis.
  ASSERT_EQ(plane.uvs[0], Eigen::Vector2f(0, 0));
  ASSERT_EQ(plane.uvs[1], Eigen::Vector2f(1, 0));
  const Eigen::Vector3f u = plane.positions[1] - plane.positions[0];
  EXPECT_LT((u - Eigen::Vector3f(4, 0, 0)).norm(), 1e-6f) << u.transpose();
  EXPECT_LT((plane.positions[0] - Eigen::Vector3f(-1, 0, 0)).norm(), 1e-6f);
  const Eigen::Vector3f n =
      (plane.positions[plane.triangles[0][1]] - plane.positions[plane.triangles[0][0]])
          .cross(plane.positions[plane.triangles[0][2]] - plane.positions[plane.triangles[0][0]]);
  EXPECT_GT(n.z(), 0);
}

TEST_F(SceneFileTest, PathsAreRelativeToTheSceneFile) {
  WriteFile(dir_ / "scenes" / "deep" / "box.obj", kCubeObj);
  const std::string text = Camera(kRvec) +
                           "surfaces:\n"
                           "  - mesh: box.obj\n"
                           "  - mesh: ../../meshes/cube.obj\n";
  const std::string path = Write(text, "scenes/deep/scene.yaml");
  const fs::path cwd = fs::current_path();
  fs::current_path(dir_ / "meshes");  // somewhere the names do not resolve
  Scene scene;
  std::vector<std::string> files;
  EXPECT_NO_THROW(scene = LoadScene(path));
  EXPECT_NO_THROW(files = SceneInputFiles(path));
  fs::current_path(cwd);
  ASSERT_EQ(scene.surfaces.size(), 2u);
  EXPECT_EQ(scene.surfaces[0].name, "box");
  EXPECT_EQ(scene.surfaces[1].name, "cube");
  ASSERT_EQ(files.size(), 3u);
  EXPECT_EQ(files[0], path);
  EXPECT_TRUE(fs::equivalent(files[1], dir_ / "scenes" / "deep" / "box.obj"));
  EXPECT_TRUE(fs::equivalent(files[2], dir_ / "meshes" / "cube.obj"));
}

TEST_F(SceneFileTest, HashCoversTheSceneAndEveryReferencedFile) {
  const std::string path = Write(Full());
  const std::string first = LoadScene(path).hash;
  EXPECT_EQ(LoadScene(path).hash, first);
  // A changed mesh changes the hash even though the scene text is the same.
  WriteFile(dir_ / "meshes" / "cube.obj", std::string(kCubeObj) + "# touched\n");
  const std::string second = LoadScene(path).hash;
  EXPECT_NE(second, first);
  // So does the scene text.
  Write(Full() + "# comment\n");
  EXPECT_NE(LoadScene(path).hash, second);
}

TEST_F(SceneFileTest, MalformedYamlIsAConfigErrorWithLine) {
  const ConfigError error = ErrorFor(Camera(kRvec) + "surfaces:\n  - mesh: [cube.obj\n  - plane: 3\n");
  EXPECT_GT(error.line(), 10) << error.what();
  EXPECT_NE(std::string(error.what()).find((dir_ / "scene.yaml").string() + ":"), std::string::npos);
  EXPECT_NE(std::string(error.what()).find("invalid YAML"), std::string::npos) << error.what();
  EXPECT_EQ(ErrorFor("").line(), 1);
  EXPECT_NE(ErrorFor("- 1\n- 2\n").detail().find("expected a map"), std::string::npos);
  const ConfigError duplicate = ErrorFor(Camera(kRvec) + "  fx: 3\n" + kSurfaces);
  EXPECT_EQ(duplicate.key(), "camera.fx") << duplicate.what();
  EXPECT_NE(duplicate.detail().find("duplicate"), std::string::npos) << duplicate.what();
  try {
    LoadScene((dir_ / "absent.yaml").string());
    ADD_FAILURE() << "absent scene loaded";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("absent.yaml"), std::string::npos);
  }
}

TEST_F(SceneFileTest, TexturesAreDecodedToLinearRgbWithRowZeroAtTheTop) {
  // 2 x 1 BGR image: left pixel pure red, right pixel sRGB mid grey 128.
  cv::Mat image(1, 2, CV_8UC3);
  image.at<cv::Vec3b>(0, 0) = cv::Vec3b(0, 0, 255);
  image.at<cv::Vec3b>(0, 1) = cv::Vec3b(128, 128, 128);
  ASSERT_TRUE(cv::imwrite((dir_ / "tex.png").string(), image));
  cv::Mat tall(2, 1, CV_16UC1);
  tall.at<std::uint16_t>(0, 0) = 65535;
  tall.at<std::uint16_t>(1, 0) = 0;
  ASSERT_TRUE(cv::imwrite((dir_ / "tall.png").string(), tall));
  const Scene scene =
      LoadScene(Write(Camera(kRvec) + "surfaces:\n"
                                      "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 1}\n"
                                      "    albedo: {texture: tex.png}\n"
                                      "  - plane: {center: [0, 0, 1], normal: [0, 0, 1], size: 1}\n"
                                      "    albedo: {texture: tall.png, encoding: linear}\n"));
  const std::shared_ptr<const Texture>& tex = scene.surfaces[0].albedo.texture;
  ASSERT_TRUE(tex);
  EXPECT_EQ(tex->width, 2);
  EXPECT_EQ(tex->height, 1);
  EXPECT_LT((tex->texels[0] - Eigen::Vector3f(1, 0, 0)).norm(), 1e-6f);
  const float grey = static_cast<float>(std::pow((128 / 255.0 + 0.055) / 1.055, 2.4));
  EXPECT_LT((tex->texels[1] - Eigen::Vector3f::Constant(grey)).norm(), 1e-6f);
  const std::shared_ptr<const Texture>& tall_tex = scene.surfaces[1].albedo.texture;
  ASSERT_TRUE(tall_tex);
  EXPECT_EQ(tall_tex->texels[0], Eigen::Vector3f::Ones());  // top row
  EXPECT_EQ(tall_tex->texels[1], Eigen::Vector3f::Zero());
  EXPECT_FALSE(scene.NeedsOneChannel());

  // A texture on a mesh without uvs is an error naming the key.
  ASSERT_TRUE(cv::imwrite((dir_ / "tex.png").string(), image));
  const ConfigError error =
      ErrorFor(Camera(kRvec) + "surfaces:\n  - mesh: cube.obj\n    albedo: {texture: tex.png}\n");
  EXPECT_EQ(error.key(), "surfaces[0].albedo.texture") << error.what();
}

TEST_F(SceneFileTest, MaskIsResizedNearestToTheModelResolution) {
  cv::Mat mask = cv::Mat::zeros(4, 4, CV_8UC1);
  mask(cv::Rect(2, 0, 2, 2)).setTo(255);  // top-right quarter
  ASSERT_TRUE(cv::imwrite((dir_ / "mask.png").string(), mask));
  const Scene scene =
      LoadScene(Write(Camera(kRvec) + "model:\n  mask: mask.png\n  width: 2\n  height: 2\n" + kSurfaces));
  EXPECT_EQ(scene.model.mask, (std::vector<std::uint8_t>{0, 1, 0, 0}));
  const std::vector<std::string> files = SceneInputFiles(
      Write(Camera(kRvec) + "model:\n  mask: mask.png\n  width: 2\n  height: 2\n" + kSurfaces));
  ASSERT_EQ(files.size(), 3u);
  EXPECT_NE(files[1].find("mask.png"), std::string::npos);
  EXPECT_NE(files[2].find("cube.obj"), std::string::npos);
}

TEST_F(SceneFileTest, MirroringScaleKeepsFacesOutward) {
  const Scene scene = LoadScene(Write(Camera(kRvec) + kSurfaces + "    scale: [-1, 1, 1]\n"));
  const Mesh& cube = scene.surfaces[0];
  EXPECT_NEAR(SignedVolume(MeshData{cube.positions, cube.triangles, {}}), 1.0, 1e-6);
  const ConfigError both = ErrorFor(Camera(kRvec) + kSurfaces +
                                    "    scale: 2\n    transform: [1, 0, 0, 0, 0, 1, 0, 0, "
                                    "0, 0, 1, 0, 0, 0, 0, 1]\n");
  EXPECT_EQ(both.key(), "surfaces[0].scale") << both.what();
  const Scene moved =
      LoadScene(Write(Camera(kRvec) + kSurfaces +
                      "    transform: [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"));
  EXPECT_EQ(moved.surfaces[0].positions[7], Eigen::Vector3f(6, 1, 1));
}

}  // namespace
}  // namespace umbra
