// Scene-file edits (io/calibration.h: WriteAlignedScene,
// WriteSceneWithCamera): the placement is composed, everything else kept.
#include "io/calibration.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>

#include "estimator/conventions.h"
#include "estimator/path_tracer.h"
#include "estimator/sensor.h"
#include "io/exr_io.h"
#include "io/scene_file.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

using testing::ReadText;

namespace fs = std::filesystem;

// ------------------------------------------------------------ scene file edits

TEST(SceneEdits, AlignedCopyComposesThePlacementAndKeepsTheRest) {
  const fs::path dir = testing::ScratchDir("scene_edits");
  fs::create_directories(dir / "in" / "meshes");
  fs::create_directories(dir / "out");
  // A small tetrahedron mesh next to the scene.
  std::ofstream(dir / "in" / "meshes" / "tet.obj") << "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\n"
                                                     "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
  const std::string original =
      "# my site\n"
      "camera:\n  width: 64\n  height: 48\n  fx: 60.0\n  fy: 60.0\n  cx: 31.5\n  cy: 23.5\n"
      "  R: [[1, 0, 0], [0, -1, 0], [0, 0, -1]]\n  t: [0, 0, 2]\n"
      "surfaces:\n"
      "  - mesh: meshes/tet.obj  # the object\n"
      "    name: tet\n"
      "    rotation: {axis: [0, 0, 1], degrees: 30}\n"
      "    scale: 2.0\n"
      "    albedo: 0.5\n"
      "\n"
      "  # the table\n"
      "  - plane: {center: [0, 0, 0], normal: [0, 0, 1], size: 4.0}\n"
      "    name: table\n"
      "model: {width: 32, height: 24}\n";
  const fs::path in = dir / "in" / "scene.yaml", out = dir / "out" / "aligned.yaml";
  std::ofstream(in) << original;
  const Scene before = LoadScene(in.string());
  PlanarDelta delta;
  delta.dx = 0.012;
  delta.dy = -0.034;
  delta.theta_deg = 7.5;
  delta.scale = 1.02;
  const Eigen::Vector3d pivot(0.05, 0.02, 0.0);
  WriteAlignedScene(in.string(), out.string(), "tet", delta, pivot);
  const std::string text = ReadText(out);
  EXPECT_NE(text.find("# my site"), std::string::npos) << text;
  EXPECT_NE(text.find("# the table"), std::string::npos) << text;
  EXPECT_NE(text.find("  - mesh: ../in/meshes/tet.obj  # the object"), std::string::npos) << text;
  EXPECT_NE(text.find("    name: tet\n    translation: ["), std::string::npos) << text;
  EXPECT_NE(text.find("    scale: 2.04\n    albedo: 0.5"), std::string::npos) << text;
  const Scene after = LoadScene(out.string());
  ASSERT_EQ(after.surfaces.size(), 2u);
  const Eigen::Matrix4d d = DeltaTransform(delta, pivot);
  for (size_t k = 0; k < before.surfaces[0].positions.size(); ++k) {
    const Eigen::Vector3d moved =
        d.topLeftCorner<3, 3>() * before.surfaces[0].positions[k].cast<double>() + d.topRightCorner<3, 1>();
    EXPECT_LT((after.surfaces[0].positions[k].cast<double>() - moved).norm(), 1e-6) << k;
  }
  EXPECT_EQ(after.surfaces[1].positions, before.surfaces[1].positions);
  EXPECT_EQ(after.model.width, 32);

  // The camera block replaced in a copy; everything else as it was.
  CameraModel camera = before.camera;
  camera.fx = 61.25;
  camera.distortion = {0.01, -0.002, 0, 0};
  const fs::path with_camera = dir / "out" / "camera.yaml";
  WriteSceneWithCamera(in.string(), with_camera.string(), camera, {"calibrated"});
  const std::string t2 = ReadText(with_camera);
  EXPECT_EQ(t2.rfind("# my site\n# calibrated\ncamera:\n  width: 64\n", 0), 0u) << t2;
  EXPECT_NE(t2.find("  - mesh: ../in/meshes/tet.obj  # the object\n    name: tet\n    rotation:"), std::string::npos)
      << t2;
  const Scene recalibrated = LoadScene(with_camera.string());
  EXPECT_DOUBLE_EQ(recalibrated.camera.fx, 61.25);
  EXPECT_EQ(recalibrated.camera.distortion.size(), 4u);

  // A flow-style object cannot be edited in place: said so, naming the line.
  std::ofstream(dir / "in" / "flow.yaml") << "camera: {width: 64, height: 48, fx: 60.0, fy: 60.0, cx: 31.5, cy: 23.5, "
                                             "rvec: [3.14159265, 0, 0], tvec: [0, 0, 2]}\n"
                                             "surfaces:\n  - {mesh: meshes/tet.obj, name: tet}\n";
  try {
    WriteAlignedScene((dir / "in" / "flow.yaml").string(), (dir / "in" / "flow_out.yaml").string(), "tet", delta, pivot);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("flow.yaml:3: surfaces[0]: written in flow style"), std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}


}  // namespace
}  // namespace umbra
