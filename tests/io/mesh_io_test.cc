#include "io/mesh_io.h"

#include <bit>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/test_support.h"

namespace umbra {
namespace {

using testing::ReadText;

namespace fs = std::filesystem;

void WriteFile(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

// The message of the std::runtime_error `f` throws ("" if it does not throw).
template <typename F>
std::string ErrorOf(F&& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

// Appends `value` as `T` in the given byte order.
template <typename T>
void Put(std::string* out, T value, bool little) {
  unsigned char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  if (little != (std::endian::native == std::endian::little))
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(bytes[i], bytes[sizeof(T) - 1 - i]);
  out->append(reinterpret_cast<const char*>(bytes), sizeof(T));
}

class MeshIoTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("mesh_io"); }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

TEST_F(MeshIoTest, ObjQuadIsFanTriangulatedAndOtherStatementsIgnored) {
  WriteFile(Path("quad.obj"),
            "# a unit quad\n"
            "mtllib none.mtl\no quad\n"
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
            "vn 0 0 1\ns off\nusemtl white\n"
            "f 1//1 2//1 3//1 4//1\n");
  const MeshData mesh = ReadMesh(Path("quad.obj"));
  ASSERT_EQ(mesh.positions.size(), 4u);
  ASSERT_EQ(mesh.triangles.size(), 2u);
  EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_TRUE(mesh.uvs.empty());
  EXPECT_EQ(mesh.positions[2], Eigen::Vector3f(1, 1, 0));
}

TEST_F(MeshIoTest, ObjNegativeIndicesPlainCornersAndUppercaseExtension) {
  WriteFile(Path("neg.OBJ"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n"
            "v 0 0 1\nf 1 2 -1\n");
  const MeshData mesh = ReadMesh(Path("neg.OBJ"));
  ASSERT_EQ(mesh.triangles.size(), 2u);
  EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 1, 3));
}

TEST_F(MeshIoTest, ObjTextureCoordinatesSplitSharedPositions) {
  // Two triangles share the edge (2, 3) in positions but use different vt on it.
  WriteFile(Path("uv.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
            "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n"
            "f 1/1 2/2 3/3\n"
            "f 2/5/1 4/4/1 3/3/1\n");
  const MeshData mesh = ReadMesh(Path("uv.obj"));
  ASSERT_EQ(mesh.triangles.size(), 2u);
  ASSERT_EQ(mesh.uvs.size(), mesh.positions.size());
  // Position 2 is used with vt 2 and vt 5: split; position 3 with vt 3 twice: shared.
  EXPECT_EQ(mesh.positions.size(), 5u);
  const Eigen::Vector3f expected_positions[2][3] = {{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}},
                                                    {{1, 0, 0}, {1, 1, 0}, {0, 1, 0}}};
  const Eigen::Vector2f expected_uvs[2][3] = {{{0, 0}, {1, 0}, {0, 1}}, {{0.5f, 0.5f}, {1, 1}, {0, 1}}};
  for (int t = 0; t < 2; ++t)
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(mesh.positions[mesh.triangles[t][k]], expected_positions[t][k]) << t << " " << k;
      EXPECT_EQ(mesh.uvs[mesh.triangles[t][k]], expected_uvs[t][k]) << t << " " << k;
    }
  EXPECT_EQ(mesh.triangles[0][2], mesh.triangles[1][2]);
}

TEST_F(MeshIoTest, ObjBadIndexNamesFileAndLine) {
  WriteFile(Path("bad.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 9\n");
  const std::string error = ErrorOf([&] { ReadMesh(Path("bad.obj")); });
  EXPECT_NE(error.find(Path("bad.obj") + ":5:"), std::string::npos) << error;
  EXPECT_NE(error.find("vertex 9 but there are 3 vertices"), std::string::npos) << error;

  WriteFile(Path("zero.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n");
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("zero.obj")); }).find("zero.obj:4:"), std::string::npos);
  WriteFile(Path("word.obj"), "v 0 0 zero\n");
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("word.obj")); }).find("word.obj:1: bad vertex coordinate 'zero'"),
            std::string::npos);
  WriteFile(Path("empty.obj"), "v 0 0 0\n");
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("empty.obj")); }).find("no faces"), std::string::npos);
}

TEST_F(MeshIoTest, MissingFileAndUnknownExtensionAreErrorsNamingTheFile) {
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("nothing.ply")); }).find(Path("nothing.ply")), std::string::npos);
  WriteFile(Path("mesh.stl"), "solid\n");
  const std::string error = ErrorOf([&] { ReadMesh(Path("mesh.stl")); });
  EXPECT_NE(error.find("mesh.stl"), std::string::npos) << error;
  EXPECT_NE(error.find(".obj or .ply"), std::string::npos) << error;
}

// A device (or FIFO) named as a mesh is refused before reading: /dev/zero
// would fill memory without end.
TEST_F(MeshIoTest, NonRegularFileIsRefusedBeforeReading) {
  std::filesystem::create_symlink("/dev/zero", Path("zero.obj"));
  const std::string error = ErrorOf([&] { ReadMesh(Path("zero.obj")); });
  EXPECT_NE(error.find(Path("zero.obj")), std::string::npos) << error;
  EXPECT_NE(error.find("not a regular file"), std::string::npos) << error;
}

TEST_F(MeshIoTest, PlyAsciiWithQuadUvsAndUnknownElements) {
  WriteFile(Path("ascii.ply"),
            "ply\r\n"
            "format ascii 1.0\r\n"
            "comment made by hand\r\n"
            "element vertex 4\r\n"
            "property float x\r\nproperty float y\r\nproperty double z\r\n"
            "property list uchar int extra\r\n"
            "property float s\r\nproperty float t\r\n"
            "element face 1\r\n"
            "property uchar flags\r\n"
            "property list uchar int vertex_index\r\n"
            "element edge 1\r\n"
            "property list uchar int pair\r\n"
            "end_header\r\n"
            "0 0 0 0 0 0\r\n"
            "1 0 0 2 7 8 1 0\r\n"
            "1 1 0 1 9 1 1\r\n"
            "0 1 1.5e0 0 0 1\r\n"
            "5 4 0 1 2 3\r\n"
            "2 0 1\r\n");
  const MeshData mesh = ReadMesh(Path("ascii.ply"));
  ASSERT_EQ(mesh.positions.size(), 4u);
  ASSERT_EQ(mesh.uvs.size(), 4u);
  ASSERT_EQ(mesh.triangles.size(), 2u);
  EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(mesh.positions[3], Eigen::Vector3f(0, 1, 1.5f));
  EXPECT_EQ(mesh.uvs[1], Eigen::Vector2f(1, 0));
  EXPECT_EQ(mesh.uvs[2], Eigen::Vector2f(1, 1));
}

// An element with no properties and a huge count holds no data: it is
// skipped at once (it spun through 3e12 empty iterations: a fuzz timeout).
TEST_F(MeshIoTest, PlyElementWithoutPropertiesIsSkippedWhateverItsCount) {
  for (const char* format : {"ascii", "binary_big_endian"}) {
    std::string ply = std::string("ply\nformat ") + format +
                      " 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                      "element empty 3111111111111\n"
                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
    if (std::string(format) == "ascii") {
      ply += "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    } else {
      for (float v : {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f}) Put(&ply, v, false);
      ply += '\3';
      for (int i : {0, 1, 2}) Put(&ply, i, false);
    }
    WriteFile(Path("empty_element.ply"), ply);
    const MeshData mesh = ReadMesh(Path("empty_element.ply"));
    EXPECT_EQ(mesh.positions.size(), 3u) << format;
    ASSERT_EQ(mesh.triangles.size(), 1u) << format;
    EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2)) << format;
  }
}

TEST_F(MeshIoTest, PlyAsciiBadIndexNamesFileLineAndFace) {
  WriteFile(Path("bad.ply"),
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 2\nproperty list uchar uint vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 9999\n");
  const std::string error = ErrorOf([&] { ReadMesh(Path("bad.ply")); });
  EXPECT_NE(error.find(Path("bad.ply") + ":14: face 1 references vertex 9999 but there are 3 vertices"),
            std::string::npos)
      << error;

  WriteFile(Path("short.ply"),
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar uint vertex_indices\nend_header\n0 0 0\n1 0 0\n");
  const std::string short_error = ErrorOf([&] { ReadMesh(Path("short.ply")); });
  EXPECT_NE(short_error.find("unexpected end of file inside vertex 2"), std::string::npos) << short_error;
}

// A binary PLY exercising every awkward feature: double positions, u v names,
// an unknown list in the vertex element, ushort/uint face lists, a quad, a
// skipped scalar before the index list and a trailing unknown element.
std::string BinaryPly(bool little, int bad_index = -1) {
  std::string b = std::string("ply\nformat ") + (little ? "binary_little_endian" : "binary_big_endian") +
                  " 1.0\n"
                  "element vertex 4\n"
                  "property double x\nproperty double y\nproperty double z\n"
                  "property list uchar short junk\n"
                  "property float u\nproperty float v\n"
                  "element face 2\n"
                  "property int flags\n"
                  "property list ushort uint vertex_indices\n"
                  "element material 1\nproperty list int char name\nproperty float shininess\n"
                  "end_header\n";
  const double xyz[4][3] = {{0, 0, 0}, {2, 0, 0}, {2, 3, 0}, {0, 3, -1}};
  for (int i = 0; i < 4; ++i) {
    for (double c : xyz[i]) Put<double>(&b, c, little);
    Put<std::uint8_t>(&b, static_cast<std::uint8_t>(i % 2), little);
    for (int k = 0; k < i % 2; ++k) Put<std::int16_t>(&b, -7, little);
    Put<float>(&b, 0.25f * i, little);
    Put<float>(&b, 1.0f - 0.25f * i, little);
  }
  Put<std::int32_t>(&b, 42, little);
  Put<std::uint16_t>(&b, 4, little);
  for (std::uint32_t k : {0u, 1u, 2u, 3u}) Put<std::uint32_t>(&b, k, little);
  Put<std::int32_t>(&b, 43, little);
  Put<std::uint16_t>(&b, 3, little);
  for (int k : {2, 1, bad_index >= 0 ? bad_index : 0})
    Put<std::uint32_t>(&b, static_cast<std::uint32_t>(k), little);
  Put<std::int32_t>(&b, 3, little);
  b += "abc";
  Put<float>(&b, 0.5f, little);
  return b;
}

TEST_F(MeshIoTest, PlyBinaryLittleAndBigEndian) {
  for (bool little : {true, false}) {
    SCOPED_TRACE(little ? "little endian" : "big endian");
    const std::string path = Path(little ? "le.ply" : "be.ply");
    WriteFile(path, BinaryPly(little));
    const MeshData mesh = ReadMesh(path);
    ASSERT_EQ(mesh.positions.size(), 4u);
    ASSERT_EQ(mesh.triangles.size(), 3u);
    ASSERT_EQ(mesh.uvs.size(), 4u);
    EXPECT_EQ(mesh.positions[2], Eigen::Vector3f(2, 3, 0));
    EXPECT_EQ(mesh.positions[3], Eigen::Vector3f(0, 3, -1));
    EXPECT_EQ(mesh.uvs[3], Eigen::Vector2f(0.75f, 0.25f));
    EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
    EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 2, 3));
    EXPECT_EQ(mesh.triangles[2], Eigen::Vector3i(2, 1, 0));
  }
}

TEST_F(MeshIoTest, PlyBinaryBadIndexNamesFileFaceAndCount) {
  WriteFile(Path("bad.ply"), BinaryPly(true, 9999));
  const std::string error = ErrorOf([&] { ReadMesh(Path("bad.ply")); });
  EXPECT_EQ(error, Path("bad.ply") + ": face 1 references vertex 9999 but there are 4 vertices");
}

TEST_F(MeshIoTest, TruncatedBinaryPlyIsAClearErrorAtEveryLength) {
  const std::string full = BinaryPly(false);
  const size_t body = full.find("end_header\n") + 11;
  // The trailing material element's last bytes are needed too: every cut must be caught.
  for (size_t length = body; length < full.size(); ++length) {
    WriteFile(Path("cut.ply"), full.substr(0, length));
    const std::string error = ErrorOf([&] { ReadMesh(Path("cut.ply")); });
    EXPECT_NE(error.find(Path("cut.ply") + ": file is truncated"), std::string::npos)
        << length << ": " << error;
  }
  // A cut header and a corrupt, huge count are errors too, not crashes or allocations of the count.
  WriteFile(Path("cut.ply"), full.substr(0, full.find("end_header")));
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("cut.ply")); }).find("end_header"), std::string::npos);
  std::string huge = full;
  huge.replace(huge.find("element material 1"), 18, "element material 2000000000");
  WriteFile(Path("huge.ply"), huge);
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("huge.ply")); }).find("truncated"), std::string::npos);
  huge = full;
  huge.replace(huge.find("element face 2"), 14, "element face 2000000000");
  WriteFile(Path("huge.ply"), huge);
  EXPECT_NE(ErrorOf([&] { ReadMesh(Path("huge.ply")); }).find(Path("huge.ply") + ": "), std::string::npos);
}

TEST_F(MeshIoTest, WritePlyBinaryRoundTrips) {
  MeshData mesh;
  mesh.positions = {{0, 0, 0}, {1.5f, -2.25f, 1e-7f}, {3, 4, 5}, {-1, -1, 2}};
  mesh.triangles = {{0, 1, 2}, {3, 2, 1}};
  for (bool with_uvs : {false, true}) {
    SCOPED_TRACE(with_uvs ? "with uvs" : "without uvs");
    if (with_uvs) mesh.uvs = {{0, 0}, {1, 0}, {0.3f, 0.7f}, {1, 1}};
    WritePlyBinary(Path("round.ply"), mesh);
    const std::string bytes = ReadText(Path("round.ply"));
    EXPECT_EQ(bytes.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
    EXPECT_EQ(bytes.find("property list uchar int vertex_indices") != std::string::npos, true);
    const MeshData back = ReadMesh(Path("round.ply"));
    EXPECT_EQ(back.positions, mesh.positions);
    EXPECT_EQ(back.triangles, mesh.triangles);
    EXPECT_EQ(back.uvs, mesh.uvs);
  }
  EXPECT_FALSE(fs::exists(Path("round.ply.tmp")));
  mesh.triangles.push_back({0, 1, 4});
  EXPECT_NE(ErrorOf([&] { WritePlyBinary(Path("bad.ply"), mesh); }).find("bad.ply"), std::string::npos);
}

TEST_F(MeshIoTest, SignedVolumeOfAUnitCubeIsOne) {
  MeshData cube;
  for (int i = 0; i < 8; ++i) cube.positions.emplace_back(i & 1, (i >> 1) & 1, (i >> 2) & 1);
  // Counter-clockwise seen from outside.
  cube.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                    {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  EXPECT_NEAR(SignedVolume(cube), 1.0, 1e-12);
}

// A tetrahedron in the bunny package's layout, Y up: base on y = 0, apex at y = 2.
// `outward` chooses the winding of the cells.
std::string TetrahedronJs(bool outward) {
  const std::string positions = "exports.positions=[[0,0,0],[1e0,0,0],[0,0,2.0E+0],[0.25,2,5e-1]]\n";
  // Seen from above (+y) the base is 0 -> 1 -> 2 ... counter-clockwise from below means outward.
  const std::string cells = outward ? "exports.cells=[[0,1,2],[0,3,1],[1,3,2],[2,3,0]]\n"
                                    : "exports.cells=[[0,2,1],[0,1,3],[1,2,3],[2,0,3]]\n";
  return positions + cells;
}

TEST_F(MeshIoTest, ConvertBunnyJsRotatesToZUpScalesCentresAndFacesOutward) {
  for (bool outward : {true, false}) {
    SCOPED_TRACE(outward ? "outward cells" : "inward cells");
    WriteFile(Path("index.js"), TetrahedronJs(outward));
    const BunnyConversion result = ConvertBunnyJs(Path("index.js"), Path("tetra.ply"), 0.15);
    EXPECT_EQ(result.vertices, 4);
    EXPECT_EQ(result.triangles, 4);
    EXPECT_NEAR(result.height_m, 0.15, 1e-6);
    const MeshData mesh = ReadMesh(Path("tetra.ply"));
    ASSERT_EQ(mesh.positions.size(), 4u);
    // (x, y, z)_yup -> (x, -z, y): y-up extent 2 becomes z extent 0.15; scale 0.075.
    const double s = 0.15 / 2.0;
    // Rotated points: (0,0,0) (1,0,0) (0,-2,0) (0.25,-0.5,2); x range [0,1], y range [-2,0].
    const Eigen::Vector3d centre(0.5, -1.0, 0.0);
    const Eigen::Vector3d rotated[4] = {{0, 0, 0}, {1, 0, 0}, {0, -2, 0}, {0.25, -0.5, 2}};
    for (int i = 0; i < 4; ++i)
      EXPECT_LT(((rotated[i] - centre) * s - mesh.positions[i].cast<double>()).norm(), 1e-7)
          << i << ": " << mesh.positions[i].transpose();
    Eigen::Vector3f lo = mesh.positions[0], hi = mesh.positions[0];
    for (const Eigen::Vector3f& p : mesh.positions) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    EXPECT_NEAR(lo.z(), 0.0, 1e-7);
    EXPECT_NEAR(hi.z(), 0.15, 1e-6);
    EXPECT_NEAR(lo.x() + hi.x(), 0.0, 1e-7);
    EXPECT_NEAR(lo.y() + hi.y(), 0.0, 1e-7);
    EXPECT_GT(SignedVolume(mesh), 0.0);
    // Inward cells come back with their winding reversed, outward ones unchanged.
    EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
    EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 3, 1));
    // The apex (Y-up top) is the highest point in Z up.
    EXPECT_NEAR(mesh.positions[3].z(), 0.15, 1e-6);
  }
}

TEST_F(MeshIoTest, ConvertBunnyJsErrorsNameTheFile) {
  WriteFile(Path("broken.js"), "exports.positions=[[0,0,0],[1,0,0],[0,1 0]]\nexports.cells=[[0,1,2]]\n");
  std::string error = ErrorOf([&] { ConvertBunnyJs(Path("broken.js"), Path("out.ply"), 0.15); });
  EXPECT_NE(error.find(Path("broken.js") + ":1: positions"), std::string::npos) << error;
  WriteFile(Path("nocells.js"), "exports.positions=[[0,0,0],[1,0,0],[0,1,0]]\n");
  error = ErrorOf([&] { ConvertBunnyJs(Path("nocells.js"), Path("out.ply"), 0.15); });
  EXPECT_NE(error.find(Path("nocells.js") + ": no 'cells' array"), std::string::npos) << error;
  WriteFile(Path("range.js"), "exports.positions=[[0,0,0],[1,0,0],[0,1,0]]\nexports.cells=[[0,1,3]]\n");
  error = ErrorOf([&] { ConvertBunnyJs(Path("range.js"), Path("out.ply"), 0.15); });
  EXPECT_NE(error.find("range.js: cells[0] references vertex 3"), std::string::npos) << error;
  EXPECT_NE(ErrorOf([&] { ConvertBunnyJs(Path("absent.js"), Path("out.ply"), 0.15); }).find("absent.js"),
            std::string::npos);
  EXPECT_FALSE(fs::exists(Path("out.ply")));
}

}  // namespace
}  // namespace umbra
