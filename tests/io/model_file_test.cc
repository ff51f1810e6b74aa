// The model cache file: a real (ray-traced) model survives SaveModel/LoadModel
// bit for bit and solves identically; every kind of damage is refused with a
// message that says which; ModelIsUpToDate says why a model must be rebuilt.
#include "io/model_file.h"

#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>

#include <gtest/gtest.h>

#include "estimator/conventions.h"
#include "estimator/model.h"
#include "estimator/scene.h"
#include "estimator/transport.h"
#include "io/hash.h"
#include "tests/support/test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

constexpr std::size_t kHeaderBytes = 8 + 4 + 4 + 8;  // magic, format, conventions, payload size

// A sphere on a white plane, seen from above at an angle (see the brief in
// the file comment): small enough to trace in well under a second.
Scene SmallScene() {
  Scene scene;
  Albedo ground;
  ground.constant.setConstant(0.8f);
  scene.surfaces.push_back(MakePlane({0, 0, 0}, {0, 0, 1}, 50, 50, ground, "ground"));
  scene.surfaces.push_back(MakeSphere({0, 0, 0.1}, 0.1, 16, 32, Albedo{}, "ball"));
  scene.camera = MakeLookAtCamera({0, -0.6, 0.5}, {0, 0, 0.05}, 24, 24, 40);
  CameraModel& cam = scene.camera;
  cam.distortion = {0.11, -0.052, 0.0013, -0.0021, 0.0074};
  scene.model.width = scene.model.height = 24;
  scene.model.env_height = 8;
  scene.model.env_width = 16;
  scene.model.samples_per_pixel = 4;
  scene.model.samples_per_texel = 16;
  // Non-default everything, so that a field silently left at its default by
  // the loader is caught.
  scene.regularization.lambda_s = 3e-2;
  scene.regularization.lambda_r = 2e-4;
  scene.input.encoding = Encoding::kGamma;
  scene.input.gamma = 2.4;
  scene.input.saturation = 0.95;
  scene.input.mono = true;
  scene.hash = "abc";
  scene.source = "scenes/sphere_on_plane.yaml";
  return scene;
}

// Traced once for the whole test program.
const Model& RealModel() {
  static const Model model = [] {
    const Scene scene = SmallScene();
    return BuildModel(BuildTransport(scene), scene);
  }();
  return model;
}

std::vector<char> ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void WriteBytes(const fs::path& path, const std::vector<char>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

// Recomputes the trailing checksum, so that a patched payload reaches the
// loader's content checks instead of the checksum check.
void Rehash(std::vector<char>* bytes) {
  std::uint32_t version;
  std::memcpy(&version, bytes->data() + 8, 4);
  const std::uint64_t sum = ModelChecksum(version, bytes->data() + kHeaderBytes, bytes->size() - kHeaderBytes - 8);
  std::memcpy(bytes->data() + bytes->size() - 8, &sum, 8);
}

template <typename T>
void Patch(std::vector<char>* bytes, std::size_t offset, T value) {
  ASSERT_LE(offset + sizeof(T), bytes->size());
  std::memcpy(bytes->data() + offset, &value, sizeof(T));
}

// File offsets of fields, from the payload layout in model_file.cc (this pins it).
std::size_t RotationOffset(const Model& m) {
  return kHeaderBytes + (8 + m.scene_hash.size()) + (8 + m.scene_source.size()) + 4 /*transport_version*/ +
         8 /*width, height*/ + 32 /*fx fy cx cy*/ + 8 + 8 * m.camera.distortion.size();
}
std::size_t EncodingOffset(const Model& m) { return RotationOffset(m) + (16 + 72) + (16 + 24); }
std::size_t ChannelsOffset(const Model& m) {
  return EncodingOffset(m) + 4 + 8 + 8 + 1 /*input*/ + 16 /*lambdas*/ + 16 /*grid, image size*/;
}
std::size_t KeptTexelsOffset(const Model& m) { return ChannelsOffset(m) + 4; }

::testing::AssertionResult Contains(const std::string& text, const std::string& part) {
  if (text.find(part) != std::string::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "'" << text << "' does not contain '" << part << "'";
}

// The message of the ModelFileError LoadModel throws ("" + a failure if none).
std::string LoadError(const fs::path& path) {
  try {
    LoadModel(path.string());
  } catch (const ModelFileError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "LoadModel threw something other than ModelFileError: " << e.what();
    return e.what();
  }
  ADD_FAILURE() << "LoadModel accepted " << path;
  return "";
}

template <typename M>
::testing::AssertionResult BitwiseEqual(const M& got, const M& want) {
  if (got.rows() != want.rows() || got.cols() != want.cols())
    return ::testing::AssertionFailure() << "shape " << got.rows() << "x" << got.cols() << " != " << want.rows()
                                         << "x" << want.cols();
  if (want.size() > 0 && std::memcmp(got.data(), want.data(), want.size() * sizeof(typename M::Scalar)) != 0)
    return ::testing::AssertionFailure() << "contents differ";
  return ::testing::AssertionSuccess();
}

Eigen::MatrixXf RandomFrame(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n(0.0f, 0.05f);
  Eigen::MatrixXf y(rows, cols);
  for (Eigen::Index j = 0; j < y.cols(); ++j)
    for (Eigen::Index i = 0; i < y.rows(); ++i) y(i, j) = n(rng);
  return y;
}

// An explicit pivoted LDL^T of B, as FactorSpd's fallback would store it.
Factor LdltFactor(const Eigen::MatrixXd& B) {
  Eigen::LDLT<Eigen::MatrixXd> ldlt(B);
  Factor f;
  f.kind = FactorKind::kLdlt;
  f.L = ldlt.matrixL();
  f.d = ldlt.vectorD();
  f.transpositions = ldlt.transpositionsP().indices();
  f.rcond = ldlt.rcond();
  return f;
}

class ModelFile : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("model_file"); }
  void TearDown() override {
    std::error_code ec;
    fs::permissions(dir_, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(dir_, ec);
  }
  // A saved copy of the real model; returns its path.
  fs::path Saved(const std::string& name, const Model& model = RealModel()) {
    const fs::path path = dir_ / name;
    SaveModel(model, path.string());
    return path;
  }
  fs::path dir_;
};

TEST_F(ModelFile, TheRealModelIsNotTrivial) {
  // What the other tests round-trip: pruned texels and pixels, a traced A.
  const Model& m = RealModel();
  ASSERT_EQ(m.transport.channels, 1);
  ASSERT_EQ(m.systems.size(), 1u);
  EXPECT_GT(m.kept_pixels(), 300);
  EXPECT_LT(m.kept_texels(), 8 * 16);  // the ground hides the lower hemisphere
  EXPECT_GT(m.kept_texels(), 30);
  EXPECT_GT(m.transport.stats.rays, 0u);
  EXPECT_GT(m.transport.A[0].maxCoeff(), 0.0f);
  EXPECT_EQ(m.systems[0].factor.kind, FactorKind::kLlt);
}

TEST_F(ModelFile, RoundTripPreservesEveryField) {
  const Model& want = RealModel();
  const Model got = LoadModel(Saved("model.umbra").string());

  EXPECT_EQ(got.scene_hash, "abc");
  EXPECT_EQ(got.scene_source, want.scene_source);
  EXPECT_EQ(got.transport_version, kTransportVersion);
  EXPECT_EQ(got.factor_note, want.factor_note);
  EXPECT_FALSE(got.factor_note.empty());

  const CameraModel &c = got.camera, &wc = want.camera;
  EXPECT_EQ(c.width, wc.width);
  EXPECT_EQ(c.height, wc.height);
  EXPECT_EQ(c.fx, wc.fx);
  EXPECT_EQ(c.fy, wc.fy);
  EXPECT_EQ(c.cx, wc.cx);
  EXPECT_EQ(c.cy, wc.cy);
  EXPECT_EQ(c.distortion, wc.distortion);
  ASSERT_EQ(c.distortion.size(), 5u);
  EXPECT_TRUE(BitwiseEqual(Eigen::Matrix3d(c.camera_from_world_rotation), wc.camera_from_world_rotation));
  EXPECT_TRUE(BitwiseEqual(Eigen::Vector3d(c.camera_from_world_translation), wc.camera_from_world_translation));
  EXPECT_FALSE(wc.camera_from_world_rotation.isIdentity());

  EXPECT_EQ(got.input.encoding, Encoding::kGamma);
  EXPECT_EQ(got.input.gamma, 2.4);
  EXPECT_EQ(got.input.saturation, 0.95);
  EXPECT_TRUE(got.input.mono);
  EXPECT_EQ(got.regularization.lambda_s, 3e-2);
  EXPECT_EQ(got.regularization.lambda_r, 2e-4);

  const Transport &t = got.transport, &wt = want.transport;
  EXPECT_EQ(t.grid.height, 8);
  EXPECT_EQ(t.grid.width, 16);
  EXPECT_EQ(t.image_width, 24);
  EXPECT_EQ(t.image_height, 24);
  EXPECT_EQ(t.channels, wt.channels);
  EXPECT_EQ(t.kept_texels, wt.kept_texels);
  EXPECT_EQ(t.kept_pixels, wt.kept_pixels);
  ASSERT_EQ(t.A.size(), wt.A.size());
  for (size_t k = 0; k < t.A.size(); ++k) EXPECT_TRUE(BitwiseEqual(t.A[k], wt.A[k])) << "A[" << k << "]";

  const TransportStats &s = t.stats, &ws = wt.stats;
  EXPECT_EQ(s.rays, ws.rays);
  EXPECT_EQ(s.seconds, ws.seconds);
  EXPECT_EQ(s.pixels_total, ws.pixels_total);
  EXPECT_EQ(s.pixels_masked, ws.pixels_masked);
  EXPECT_EQ(s.pixels_missed, ws.pixels_missed);
  EXPECT_EQ(s.pixels_partial, ws.pixels_partial);
  EXPECT_EQ(s.pixels_unobserved, ws.pixels_unobserved);
  EXPECT_EQ(s.pixels_kept, ws.pixels_kept);
  EXPECT_EQ(s.texels_total, ws.texels_total);
  EXPECT_EQ(s.texels_dropped, ws.texels_dropped);
  EXPECT_EQ(s.texels_kept, ws.texels_kept);
  EXPECT_EQ(s.max_column_norm, ws.max_column_norm);
  EXPECT_EQ(s.bounce_pass, ws.bounce_pass);
  EXPECT_EQ(s.pixels_total, 24 * 24);

  ASSERT_EQ(got.systems.size(), want.systems.size());
  for (size_t k = 0; k < got.systems.size(); ++k) {
    const ChannelSystem &g = got.systems[k], &w = want.systems[k];
    EXPECT_EQ(g.scale, w.scale);
    EXPECT_TRUE(BitwiseEqual(g.B, w.B));
    EXPECT_EQ(g.factor.kind, w.factor.kind);
    EXPECT_EQ(g.factor.rcond, w.factor.rcond);
    EXPECT_TRUE(BitwiseEqual(g.factor.L, w.factor.L));
    EXPECT_TRUE(BitwiseEqual(g.factor.d, w.factor.d));
    EXPECT_TRUE(BitwiseEqual(g.factor.transpositions, w.factor.transpositions));
  }
  EXPECT_EQ(got.ConditionEstimate(), want.ConditionEstimate());
}

// Equal models give equal files: nothing but the fields (no struct padding,
// i.e. no uninitialised memory) reaches the file.
TEST_F(ModelFile, EqualModelsGiveEqualBytes) {
  const Model& m = RealModel();
  Model poisoned = m;
  TransportStats& s = poisoned.transport.stats;
  const TransportStats& o = m.transport.stats;
  std::memset(static_cast<void*>(&s), 0xA5, sizeof(s));  // padding included
  s.rays = o.rays;
  s.seconds = o.seconds;
  s.pixels_total = o.pixels_total;
  s.pixels_masked = o.pixels_masked;
  s.pixels_missed = o.pixels_missed;
  s.pixels_partial = o.pixels_partial;
  s.pixels_unobserved = o.pixels_unobserved;
  s.pixels_kept = o.pixels_kept;
  s.texels_total = o.texels_total;
  s.texels_dropped = o.texels_dropped;
  s.texels_kept = o.texels_kept;
  s.max_column_norm = o.max_column_norm;
  s.bounce_pass = o.bounce_pass;
  const std::vector<char> want = ReadBytes(Saved("clean.umbra"));
  EXPECT_EQ(ReadBytes(Saved("poisoned.umbra", poisoned)), want);
  EXPECT_EQ(ReadBytes(Saved("reloaded.umbra", LoadModel((dir_ / "poisoned.umbra").string()))), want);
}

TEST_F(ModelFile, LoadedModelSolvesIdentically) {
  const Model& want = RealModel();
  const Model got = LoadModel(Saved("model.umbra").string());
  const int m = want.kept_pixels();
  for (int channels : {1, 3}) {
    const Eigen::MatrixXf dy = RandomFrame(m, channels, 7 + channels);
    Eigen::MatrixXd dx_want, dx_got;
    ASSERT_TRUE(SolveDifferential(want, dy, {}, &dx_want).ok());
    ASSERT_TRUE(SolveDifferential(got, dy, {}, &dx_got).ok());
    EXPECT_TRUE(BitwiseEqual(dx_got, dx_want)) << channels << " channels";
    EXPECT_GT(dx_want.norm(), 0);
  }
  // With excluded pixels the solve refactors B minus their rows: B itself must survive.
  std::vector<std::uint8_t> valid(m, 1);
  for (int i = 0; i < m; i += 37) valid[i] = 0;
  const Eigen::MatrixXf dy = RandomFrame(m, 1, 99);
  Eigen::MatrixXd dx_want, dx_got;
  const SolveStatus sw = SolveDifferential(want, dy, valid, &dx_want);
  const SolveStatus sg = SolveDifferential(got, dy, valid, &dx_got);
  ASSERT_TRUE(sw.ok()) << sw.message;
  ASSERT_TRUE(sg.ok()) << sg.message;
  EXPECT_GT(sg.excluded_pixels, 0);
  EXPECT_TRUE(BitwiseEqual(dx_got, dx_want));
}

TEST_F(ModelFile, LdltFactorRoundTripsAndSolves) {
  Model ldlt = RealModel();
  ldlt.systems[0].factor = LdltFactor(ldlt.systems[0].B);
  ldlt.factor_note = "LDLT fallback (by hand)";
  const Factor& want = ldlt.systems[0].factor;
  // A non-trivial permutation, so that losing it would change the solve.
  bool permuted = false;
  for (Eigen::Index i = 0; i < want.transpositions.size(); ++i) permuted |= want.transpositions[i] != i;
  ASSERT_TRUE(permuted);

  const Model got = LoadModel(Saved("ldlt.umbra", ldlt).string());
  const Factor& f = got.systems[0].factor;
  EXPECT_EQ(f.kind, FactorKind::kLdlt);
  EXPECT_EQ(f.rcond, want.rcond);
  EXPECT_TRUE(BitwiseEqual(f.L, want.L));
  EXPECT_TRUE(BitwiseEqual(f.d, want.d));
  EXPECT_TRUE(BitwiseEqual(f.transpositions, want.transpositions));
  EXPECT_EQ(got.factor_note, "LDLT fallback (by hand)");

  const Eigen::MatrixXf dy = RandomFrame(got.kept_pixels(), 3, 5);
  Eigen::MatrixXd dx_ldlt, dx_got, dx_llt;
  ASSERT_TRUE(SolveDifferential(ldlt, dy, {}, &dx_ldlt).ok());
  ASSERT_TRUE(SolveDifferential(got, dy, {}, &dx_got).ok());
  ASSERT_TRUE(SolveDifferential(RealModel(), dy, {}, &dx_llt).ok());
  EXPECT_TRUE(BitwiseEqual(dx_got, dx_ldlt));
  // And it is the same solution as the Cholesky factor's.
  EXPECT_LT((dx_got - dx_llt).norm(), 1e-8 * dx_llt.norm());
}

TEST_F(ModelFile, RefusesAMissingFileNamingIt) {
  const fs::path path = dir_ / "no_such_model.umbra";
  const std::string message = LoadError(path);
  EXPECT_TRUE(Contains(message, path.string()));
  EXPECT_TRUE(Contains(message, "cannot open"));
}

TEST_F(ModelFile, RefusesAFileThatIsNotAModel) {
  const fs::path yaml = dir_ / "scene.yaml";
  const std::string text =
      "camera:\n  width: 640\n  height: 480\n  fx: 500\n  fy: 500\n  cx: 319.5\n  cy: 239.5\nsurfaces: []\n";
  WriteBytes(yaml, std::vector<char>(text.begin(), text.end()));
  std::string message = LoadError(yaml);
  EXPECT_TRUE(Contains(message, "not an umbra model"));
  EXPECT_TRUE(Contains(message, yaml.string()));
  // Shorter than a header, but plainly not the start of a model either.
  const fs::path tiny = dir_ / "tiny.txt";
  WriteBytes(tiny, {'h', 'i', '\n'});
  EXPECT_TRUE(Contains(LoadError(tiny), "not an umbra model"));
}

TEST_F(ModelFile, RefusesADirectory) {
  const std::string message = LoadError(dir_);
  EXPECT_TRUE(Contains(message, dir_.string()));
}

TEST_F(ModelFile, RefusesAnotherFormatVersion) {
  const fs::path path = Saved("model.umbra");
  std::vector<char> bytes = ReadBytes(path);
  Patch<std::uint32_t>(&bytes, 8, kModelFormatVersion + 1);
  WriteBytes(path, bytes);
  const std::string message = LoadError(path);
  EXPECT_TRUE(Contains(message, "format version " + std::to_string(kModelFormatVersion + 1)));
  EXPECT_TRUE(Contains(message, "umbra build"));
}

TEST_F(ModelFile, RefusesAnotherConventionsVersion) {
  const fs::path path = Saved("model.umbra");
  std::vector<char> bytes = ReadBytes(path);
  Patch<std::uint32_t>(&bytes, 12, static_cast<std::uint32_t>(kConventionsVersion + 7));
  WriteBytes(path, bytes);
  const std::string message = LoadError(path);
  EXPECT_TRUE(Contains(message, "conventions version " + std::to_string(kConventionsVersion + 7)));
}

TEST_F(ModelFile, RefusesTruncatedFiles) {
  const fs::path path = Saved("model.umbra");
  const std::vector<char> bytes = ReadBytes(path);
  const std::size_t payload = bytes.size() - kHeaderBytes - 8;
  for (std::size_t size : {std::size_t{0}, std::size_t{5}, kHeaderBytes, kHeaderBytes + 8, kHeaderBytes + payload / 2,
                           kHeaderBytes + payload, bytes.size() - 1}) {
    const fs::path cut = dir_ / ("cut_" + std::to_string(size));
    WriteBytes(cut, std::vector<char>(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(size)));
    const std::string message = LoadError(cut);
    EXPECT_TRUE(Contains(message, "truncated")) << "at " << size << " of " << bytes.size() << " bytes";
    EXPECT_TRUE(Contains(message, cut.string()));
  }
}

TEST_F(ModelFile, RefusesAnAppendedByte) {
  const fs::path path = Saved("model.umbra");
  std::vector<char> bytes = ReadBytes(path);
  bytes.push_back('\0');
  WriteBytes(path, bytes);
  EXPECT_TRUE(Contains(LoadError(path), "padded"));
}

TEST_F(ModelFile, RefusesASingleFlippedBit) {
  const fs::path path = Saved("model.umbra");
  const std::vector<char> bytes = ReadBytes(path);
  const std::size_t payload = bytes.size() - kHeaderBytes - 8;
  // First payload byte, inside the camera, inside A, B and L, the last payload
  // byte, and the checksum itself.
  for (std::size_t offset : {kHeaderBytes, RotationOffset(RealModel()) + 20, kHeaderBytes + payload / 3,
                             kHeaderBytes + payload / 2, kHeaderBytes + payload * 9 / 10, kHeaderBytes + payload - 1,
                             bytes.size() - 3}) {
    for (int bit : {0, 5}) {
      std::vector<char> flipped = bytes;
      flipped[offset] = static_cast<char>(flipped[offset] ^ (1 << bit));
      WriteBytes(path, flipped);
      const std::string message = LoadError(path);
      EXPECT_TRUE(Contains(message, "corrupt")) << "byte " << offset << " bit " << bit;
      EXPECT_TRUE(Contains(message, "checksum")) << "byte " << offset << " bit " << bit;
    }
  }
}

// With the checksum made to match, the loader's own content checks must still
// refuse what no writer produces.
TEST_F(ModelFile, RefusesInconsistentContentsWithAValidChecksum) {
  const Model& m = RealModel();
  const std::vector<char> bytes = ReadBytes(Saved("model.umbra"));
  struct Case {
    std::string name;
    std::size_t offset;
    std::int64_t value;
    int width;  // bytes patched
    std::string expect;
  };
  const std::vector<Case> cases = {
      {"channels = 2", ChannelsOffset(m), 2, 4, "channel count"},
      {"encoding = 9", EncodingOffset(m), 9, 4, "encoding"},
      {"rotation stored as 1 x 9", RotationOffset(m), 1, 8, "rotation"},
      {"kept texel count too large", KeptTexelsOffset(m), 1 << 20, 8, "array"},
      {"scene hash longer than the file", kHeaderBytes, 1 << 30, 8, "runs past the end"},
  };
  const fs::path path = dir_ / "patched.umbra";
  for (const Case& c : cases) {
    std::vector<char> patched = bytes;
    if (c.width == 4)
      Patch<std::int32_t>(&patched, c.offset, static_cast<std::int32_t>(c.value));
    else
      Patch<std::int64_t>(&patched, c.offset, c.value);
    if (c.name == "rotation stored as 1 x 9") Patch<std::int64_t>(&patched, c.offset + 8, 9);
    Rehash(&patched);
    WriteBytes(path, patched);
    const std::string message = LoadError(path);
    EXPECT_TRUE(Contains(message, c.expect)) << c.name;
    EXPECT_TRUE(Contains(message, path.string())) << c.name;
  }
  // A kept texel index outside the env grid (the array stays the same length).
  std::vector<char> patched = bytes;
  Patch<std::int32_t>(&patched, KeptTexelsOffset(m) + 8, 8 * 16);
  Rehash(&patched);
  WriteBytes(path, patched);
  EXPECT_TRUE(Contains(LoadError(path), "kept texel index is out of range"));
}

// A NaN in the stored transport (written by a broken build, checksum valid)
// is refused at load, naming the file: the fixed-point copy of A made on
// load would otherwise be garbage.
TEST_F(ModelFile, RefusesANonFiniteTransportEntry) {
  Model m = RealModel();
  m.transport.A.Mutable()[0](3, 5) = std::numeric_limits<float>::quiet_NaN();
  const fs::path path = dir_ / "nan.umbra";
  SaveModel(m, path.string());
  const std::string message = LoadError(path);
  EXPECT_TRUE(Contains(message, "non-finite")) << message;
  EXPECT_TRUE(Contains(message, path.string())) << message;
}

// A transport column whose entries are all below ~4.6e-41 (finite, so
// accepted): the fixed-point copy made on load had a zero scale and cast NaN
// to int16 (UBSan; found by the model fuzz target). It loads, that column zero.
TEST_F(ModelFile, LoadsATransportColumnTooSmallForFixedPoint) {
  Model m = RealModel();
  m.transport.A.Mutable()[0].col(2).setConstant(1e-44f);
  m.transport.A.Mutable()[0](0, 2) = 0.0f;
  const fs::path path = dir_ / "denormal.umbra";
  SaveModel(m, path.string());
  const Model loaded = LoadModel(path.string());
  ASSERT_EQ(loaded.compact_a.size(), loaded.transport.A.size());
  EXPECT_TRUE(std::isfinite(loaded.compact_a[0].relative_error()));
}

// An LDLT factor whose transpositions point outside the matrix (checksum
// valid) is refused at load instead of crashing the first solve.
TEST_F(ModelFile, RefusesOutOfRangeTranspositions) {
  for (const int bad : {-1, 1 << 20}) {
    Model m = RealModel();
    m.systems[0].factor = LdltFactor(m.systems[0].B);
    m.systems[0].factor.transpositions[2] = bad;
    const fs::path path = Saved("transpositions.umbra", m);
    const std::string message = LoadError(path);
    EXPECT_TRUE(Contains(message, "transposition")) << message;
    EXPECT_TRUE(Contains(message, path.string())) << message;
  }
}

// Every stored floating-point field is checked after the checksum: a NaN or
// an infinity anywhere is refused naming the field.
TEST_F(ModelFile, RefusesNonFiniteValuesNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  struct Case {
    std::string expect;
    std::function<void(Model*)> damage;
  };
  const std::vector<Case> cases = {
      {"B", [&](Model* m) { m->systems[0].B(1, 1) = nan; }},
      {"fx", [&](Model* m) { m->camera.fx = nan; }},
      {"cy", [&](Model* m) { m->camera.cy = inf; }},
      {"distortion", [&](Model* m) { m->camera.distortion[1] = nan; }},
      {"lambda_s", [&](Model* m) { m->regularization.lambda_s = nan; }},
      {"lambda_r", [&](Model* m) { m->regularization.lambda_r = inf; }},
      {"rotation", [&](Model* m) { m->camera.camera_from_world_rotation(0, 1) = nan; }},
      {"translation", [&](Model* m) { m->camera.camera_from_world_translation(2) = inf; }},
      {"scale", [&](Model* m) { m->systems[0].scale = nan; }},
      {"factor", [&](Model* m) { m->systems[0].factor.L(3, 1) = nan; }},
      {"gamma", [&](Model* m) { m->input.gamma = nan; }},
      {"rcond", [&](Model* m) { m->systems[0].factor.rcond = nan; }},
  };
  for (const Case& c : cases) {
    Model m = RealModel();
    c.damage(&m);
    const fs::path path = Saved("nonfinite.umbra", m);
    const std::string message = LoadError(path);
    EXPECT_TRUE(Contains(message, "non-finite")) << c.expect << ": " << message;
    EXPECT_TRUE(Contains(message, c.expect)) << message;
    EXPECT_TRUE(Contains(message, path.string())) << message;
  }
}

// What no factorisation of an SPD matrix produces: a non-positive pivot, an
// asymmetric B, a non-positive diagonal of B, an LDLT factor without a unit
// diagonal, camera intrinsics no camera has.
TEST_F(ModelFile, RefusesImpossibleFactorsAndSystems) {
  struct Case {
    std::string expect;
    std::function<void(Model*)> damage;
  };
  const std::vector<Case> cases = {
      {"diagonal of the factor", [](Model* m) { m->systems[0].factor.L(4, 4) = 0; }},
      {"diagonal of the factor", [](Model* m) { m->systems[0].factor.L(0, 0) = -1; }},
      {"symmetric", [](Model* m) { m->systems[0].B(0, 1) += 1; }},
      {"diagonal of B", [](Model* m) { m->systems[0].B(2, 2) = -m->systems[0].B(2, 2); }},
      {"LDLT", [](Model* m) {
         m->systems[0].factor = LdltFactor(m->systems[0].B);
         m->systems[0].factor.d[1] = 0;
       }},
      {"unit diagonal", [](Model* m) {
         m->systems[0].factor = LdltFactor(m->systems[0].B);
         m->systems[0].factor.L(1, 1) = 2;
       }},
      {"fx", [](Model* m) { m->camera.fx = -5; }},
      {"camera width", [](Model* m) { m->camera.width = 0; }},
      {"image size", [](Model* m) { m->transport.image_width = -3; }},
  };
  for (const Case& c : cases) {
    Model m = RealModel();
    c.damage(&m);
    const fs::path path = Saved("impossible.umbra", m);
    const std::string message = LoadError(path);
    EXPECT_TRUE(Contains(message, c.expect)) << message;
    EXPECT_TRUE(Contains(message, path.string())) << message;
  }
}

// Format 2's checksum is FastHash64; format 1 files (the standard FNV-1a 64,
// offset basis 14695981039346656037, whose hash of "a" is af63dc4c8601ec8c,
// or the old mistyped basis) still load, and a flipped byte in either is
// caught.
TEST_F(ModelFile, ChecksumOfBothFormatsAndOldFilesStillLoad) {
  EXPECT_EQ(Fnv1a64("a", 1), 0xaf63dc4c8601ec8cull);
  std::vector<char> bytes = ReadBytes(Saved("model.umbra"));
  std::uint32_t version;
  std::memcpy(&version, bytes.data() + 8, 4);
  EXPECT_EQ(version, 2u);
  std::uint64_t stored;
  std::memcpy(&stored, bytes.data() + bytes.size() - 8, 8);
  EXPECT_EQ(stored, FastHash64(bytes.data() + kHeaderBytes, bytes.size() - kHeaderBytes - 8));
  std::vector<char> flipped = bytes;
  flipped[kHeaderBytes + 100] ^= 4;
  WriteBytes(dir_ / "flipped2.umbra", flipped);
  EXPECT_THROW(LoadModel((dir_ / "flipped2.umbra").string()), ModelFileError);
  version = 1;  // the same payload as format 1
  std::memcpy(bytes.data() + 8, &version, 4);
  const std::uint64_t fnv = Fnv1a64(bytes.data() + kHeaderBytes, bytes.size() - kHeaderBytes - 8, 14695981039346656037ull);
  std::memcpy(bytes.data() + bytes.size() - 8, &fnv, 8);
  WriteBytes(dir_ / "format1.umbra", bytes);
  EXPECT_EQ(LoadModel((dir_ / "format1.umbra").string()).kept_texels(), RealModel().kept_texels());
  flipped = bytes;
  flipped[kHeaderBytes + 100] ^= 4;
  WriteBytes(dir_ / "flipped1.umbra", flipped);
  EXPECT_THROW(LoadModel((dir_ / "flipped1.umbra").string()), ModelFileError);
  const std::uint64_t legacy =
      Fnv1a64(bytes.data() + kHeaderBytes, bytes.size() - kHeaderBytes - 8, 1469598103934665603ull);
  std::memcpy(bytes.data() + bytes.size() - 8, &legacy, 8);
  const fs::path path = dir_ / "legacy.umbra";
  WriteBytes(path, bytes);
  const Model got = LoadModel(path.string());
  EXPECT_EQ(got.kept_texels(), RealModel().kept_texels());
}

TEST_F(ModelFile, IsUpToDateOnlyForTheSameSceneHash) {
  const fs::path path = Saved("model.umbra");
  std::string reason = "untouched";
  EXPECT_TRUE(ModelIsUpToDate(path.string(), "abc", &reason));
  EXPECT_TRUE(ModelIsUpToDate(path.string(), "abc", nullptr));

  reason.clear();
  EXPECT_FALSE(ModelIsUpToDate(path.string(), "abd", &reason));
  EXPECT_TRUE(Contains(reason, "changed"));
  EXPECT_TRUE(Contains(reason, "abc -> abd"));
  EXPECT_FALSE(ModelIsUpToDate(path.string(), "", nullptr));
}

TEST_F(ModelFile, IsNotUpToDateWhenMissingOrCorrupt) {
  std::string reason;
  EXPECT_FALSE(ModelIsUpToDate((dir_ / "missing.umbra").string(), "abc", &reason));
  EXPECT_TRUE(Contains(reason, "no model file"));

  const fs::path path = Saved("model.umbra");
  std::vector<char> bytes = ReadBytes(path);
  bytes[bytes.size() / 2] ^= 0x10;
  WriteBytes(path, bytes);
  reason.clear();
  EXPECT_FALSE(ModelIsUpToDate(path.string(), "abc", &reason));
  EXPECT_TRUE(Contains(reason, "corrupt"));

  reason.clear();
  EXPECT_FALSE(ModelIsUpToDate(dir_.string(), "abc", &reason));
  EXPECT_FALSE(reason.empty());
}

TEST_F(ModelFile, IsNotUpToDateWhenBuiltByAnotherTransportVersion) {
  Model old = RealModel();
  old.transport_version = kTransportVersion - 1;
  const fs::path path = Saved("old.umbra", old);
  EXPECT_EQ(LoadModel(path.string()).transport_version, kTransportVersion - 1);
  std::string reason;
  EXPECT_FALSE(ModelIsUpToDate(path.string(), "abc", &reason));
  EXPECT_TRUE(Contains(reason, "transport version " + std::to_string(kTransportVersion - 1)));
  EXPECT_TRUE(Contains(reason, std::to_string(kTransportVersion)));
}

TEST_F(ModelFile, SaveReplacesAnExistingModelAndLeavesNoTemporary) {
  const fs::path path = Saved("model.umbra");
  Model changed = RealModel();
  changed.scene_hash = "def";
  SaveModel(changed, path.string());
  EXPECT_EQ(LoadModel(path.string()).scene_hash, "def");
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 1);
}

TEST_F(ModelFile, SaveToAnUnwritablePlaceThrowsAndLeavesNoTemporary) {
  // A path under a regular file and under a missing directory: refused even for root.
  WriteBytes(dir_ / "file", {'x'});
  for (const fs::path& path : {dir_ / "file" / "model.umbra", dir_ / "missing" / "model.umbra"}) {
    try {
      SaveModel(RealModel(), path.string());
      ADD_FAILURE() << "SaveModel wrote " << path;
    } catch (const ModelFileError& e) {
      EXPECT_TRUE(Contains(e.what(), path.string())) << path;
    }
    EXPECT_FALSE(fs::exists(path));
    EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  }
  // The temporary is written but cannot replace the target (a directory):
  // the error must not leave the temporary behind.
  const fs::path target = dir_ / "model.umbra";
  fs::create_directories(target / "child");
  EXPECT_THROW(SaveModel(RealModel(), target.string()), ModelFileError);
  EXPECT_FALSE(fs::exists(target.string() + ".tmp"));
  EXPECT_TRUE(fs::is_directory(target / "child"));
}

TEST_F(ModelFile, SaveToAReadOnlyDirectoryThrowsAndLeavesNoTemporary) {
  if (geteuid() == 0) GTEST_SKIP() << "skipped: running as root, directory permissions do not apply";
  const fs::path locked = dir_ / "locked";
  fs::create_directories(locked);
  fs::permissions(locked, fs::perms::owner_read | fs::perms::owner_exec);
  const fs::path path = locked / "model.umbra";
  EXPECT_THROW(SaveModel(RealModel(), path.string()), ModelFileError);
  fs::permissions(locked, fs::perms::owner_all);
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
}

TEST(MemoryOf, CountsTheBytesOfEveryArray) {
  const Model& m = RealModel();
  const std::size_t p = m.kept_pixels(), n = m.kept_texels();
  const ModelMemory mem = MemoryOf(m);
  EXPECT_EQ(mem.transport_bytes, p * n * 4);
  EXPECT_EQ(mem.system_bytes, n * n * 8);
  EXPECT_EQ(mem.factor_bytes, n * n * 8);
  EXPECT_EQ(mem.index_bytes, (p + n) * 4);
  EXPECT_EQ(mem.Total(), p * n * 4 + 2 * n * n * 8 + (p + n) * 4);

  Model ldlt = m;
  ldlt.systems[0].factor = LdltFactor(ldlt.systems[0].B);
  EXPECT_EQ(MemoryOf(ldlt).factor_bytes, n * n * 8 + n * 8 + n * 4);

  // Three channels: three A's, B's and L's.
  Model rgb = m;
  rgb.transport.channels = 3;
  rgb.transport.A = std::vector<Eigen::MatrixXf>{m.transport.A[0], m.transport.A[0], m.transport.A[0]};
  rgb.systems = {m.systems[0], m.systems[0], m.systems[0]};
  const ModelMemory mem3 = MemoryOf(rgb);
  EXPECT_EQ(mem3.transport_bytes, 3 * p * n * 4);
  EXPECT_EQ(mem3.system_bytes, 3 * n * n * 8);
  EXPECT_EQ(mem3.factor_bytes, 3 * n * n * 8);
  EXPECT_EQ(mem3.index_bytes, (p + n) * 4);
}

TEST_F(ModelFile, FileSizeIsTheStoredArraysPlusSmallFields) {
  const fs::path path = Saved("model.umbra");
  const std::size_t bytes = fs::file_size(path);
  const std::size_t arrays = MemoryOf(RealModel()).Total();
  EXPECT_GT(bytes, arrays);
  EXPECT_LT(bytes, arrays + 1024);
}

}  // namespace
}  // namespace umbra
