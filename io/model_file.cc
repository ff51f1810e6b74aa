#include "io/model_file.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <type_traits>
#include <vector>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "estimator/conventions.h"
#include "estimator/limits.h"
#include "io/atomic_file.h"
#include "io/hash.h"
#include "io/huge_pages.h"

namespace umbra {
namespace {

constexpr char kMagic[8] = {'U', 'M', 'B', 'R', 'A', 'M', 'D', 'L'};
constexpr std::size_t kHeaderBytes = 8 + 4 + 4 + 8;

class Writer {
 public:
  template <typename T>
  void Pod(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    const auto* p = reinterpret_cast<const char*>(&value);
    bytes_.insert(bytes_.end(), p, p + sizeof(T));
  }
  void Raw(const void* data, std::size_t size) {
    if (size == 0) return;  // data may be null for empty arrays
    const auto* p = static_cast<const char*>(data);
    bytes_.insert(bytes_.end(), p, p + size);
  }
  void String(const std::string& s) {
    Pod<std::uint64_t>(s.size());
    Raw(s.data(), s.size());
  }
  template <typename T>
  void Vector(const std::vector<T>& v) {
    Pod<std::uint64_t>(v.size());
    Raw(v.data(), v.size() * sizeof(T));
  }
  template <typename Derived>
  void Matrix(const Eigen::PlainObjectBase<Derived>& m) {
    Pod<std::int64_t>(m.rows());
    Pod<std::int64_t>(m.cols());
    Raw(m.data(), static_cast<std::size_t>(m.size()) * sizeof(typename Derived::Scalar));
  }
  const std::vector<char>& bytes() const { return bytes_; }

 private:
  std::vector<char> bytes_;
};

// Reads the payload field by field straight from the file into the model
// (never the whole payload in memory beside the model it becomes: that
// doubled the peak memory of a start), each byte fed to the checksum.
class Reader {
 public:
  using Feed = std::function<void(const void*, std::size_t)>;
  Reader(std::istream& in, std::size_t size, std::string path, Feed feed)
      : in_(in), size_(size), path_(std::move(path)), feed_(std::move(feed)) {}
  template <typename T>
  T Pod() {
    T value;
    Need(sizeof(T), "a field");
    Read(&value, sizeof(T));
    return value;
  }
  std::string String() {
    const auto n = Pod<std::uint64_t>();
    Need(n, "a string");
    std::string s(n, '\0');
    if (n > 0) Read(s.data(), n);
    return s;
  }
  template <typename T>
  std::vector<T> Vector() {
    const auto n = Pod<std::uint64_t>();
    if (n > size_ / sizeof(T) + 1) Fail("an array claims more elements than the file holds");
    Need(n * sizeof(T), "an array");
    std::vector<T> v(n);
    if (n > 0) Read(v.data(), n * sizeof(T));
    return v;
  }
  template <typename M>
  M Matrix() {
    const auto rows = Pod<std::int64_t>(), cols = Pod<std::int64_t>();
    using Scalar = typename M::Scalar;
    if (rows < 0 || cols < 0 || (cols > 0 && static_cast<std::uint64_t>(rows) > size_ / sizeof(Scalar) / cols + 1))
      Fail("a matrix has impossible dimensions");
    const std::size_t bytes = static_cast<std::size_t>(rows * cols) * sizeof(Scalar);
    Need(bytes, "a matrix");
    M m(rows, cols);
    AdviseHugePages(m.data(), bytes);
    // Never read into a null data() (empty matrix).
    if (bytes > 0) Read(m.data(), bytes);
    return m;
  }
  bool AtEnd() const { return pos_ == size_; }
  // The payload's remaining bytes through the checksum (after a field that
  // could not be parsed: a corrupt file is then named corrupt).
  void Drain() {
    // At most what is left: a zeroed 1 MB buffer for every rejected input was the model fuzz target's main cost.
    std::vector<char> chunk(std::min<std::size_t>(1 << 20, size_ - pos_));
    while (pos_ < size_) {
      const std::size_t n = std::min(chunk.size(), size_ - pos_);
      Read(chunk.data(), n);
    }
  }
  [[noreturn]] void Fail(const std::string& what) const {
    throw ModelFileError(fmt::format("model file '{}': {} (at payload byte {})", path_, what, pos_));
  }

 private:
  void Need(std::size_t n, const char* what) const {
    if (n > size_ - pos_) Fail(std::string("inconsistent contents: ") + what + " runs past the end of the payload");
  }
  void Read(void* dst, std::size_t n) {
    // In 1 MB pieces, each through the checksum while it is still in the
    // cache (one pass over memory instead of two; the start-up's real cost
    // was the first touch of fresh pages: AdviseHugePages in Matrix()).
    constexpr std::size_t kPiece = 1 << 20;
    char* out = static_cast<char*>(dst);
    for (std::size_t done = 0; done < n;) {
      const std::size_t k = std::min(kPiece, n - done);
      in_.read(out + done, static_cast<std::streamsize>(k));
      if (!in_) throw ModelFileError("read error in model file '" + path_ + "'");
      feed_(out + done, k);
      done += k;
    }
    pos_ += n;
  }
  std::istream& in_;
  std::size_t size_;
  std::size_t pos_ = 0;
  std::string path_;
  Feed feed_;
};

// TransportStats is stored as its in-memory image (format version 1), but
// built field by field into zeroed bytes: copying the struct itself would put
// its padding - uninitialised memory - into the file, so that equal models
// gave different files and checksums.
static_assert(sizeof(TransportStats) == 72, "TransportStats changed: the model file format changes with it");
using StatsImage = std::array<char, sizeof(TransportStats)>;

template <typename Fn>
void ForEachStatsField(Fn fn) {
  fn(&TransportStats::rays);
  fn(&TransportStats::seconds);
  fn(&TransportStats::pixels_total);
  fn(&TransportStats::pixels_masked);
  fn(&TransportStats::pixels_missed);
  fn(&TransportStats::pixels_partial);
  fn(&TransportStats::pixels_unobserved);
  fn(&TransportStats::pixels_kept);
  fn(&TransportStats::texels_total);
  fn(&TransportStats::texels_dropped);
  fn(&TransportStats::texels_kept);
  fn(&TransportStats::max_column_norm);
  fn(&TransportStats::bounce_pass);
}

template <typename Member>
std::size_t OffsetOf(const TransportStats& s, Member member) {
  return static_cast<std::size_t>(reinterpret_cast<const char*>(&(s.*member)) - reinterpret_cast<const char*>(&s));
}

StatsImage ToImage(const TransportStats& s) {
  StatsImage image{};
  ForEachStatsField(
      [&](auto member) { std::memcpy(image.data() + OffsetOf(s, member), &(s.*member), sizeof(s.*member)); });
  return image;
}

TransportStats FromImage(const StatsImage& image) {
  TransportStats s;
  ForEachStatsField([&](auto member) {
    using T = std::remove_reference_t<decltype(s.*member)>;
    if constexpr (std::is_same_v<T, bool>)
      s.*member = image[OffsetOf(s, member)] != 0;  // any byte but 0/1 in a bool would be undefined
    else
      std::memcpy(&(s.*member), image.data() + OffsetOf(s, member), sizeof(T));
  });
  return s;
}

void WritePayload(const Model& m, Writer& w) {
  w.String(m.scene_hash);
  w.String(m.scene_source);
  w.Pod<std::int32_t>(m.transport_version);
  const CameraModel& c = m.camera;
  w.Pod<std::int32_t>(c.width);
  w.Pod<std::int32_t>(c.height);
  for (double v : {c.fx, c.fy, c.cx, c.cy}) w.Pod(v);
  w.Vector(c.distortion);
  w.Matrix(Eigen::Matrix3d(c.camera_from_world_rotation));
  w.Matrix(Eigen::Vector3d(c.camera_from_world_translation));
  w.Pod<std::int32_t>(static_cast<std::int32_t>(m.input.encoding));
  w.Pod(m.input.gamma);
  w.Pod(m.input.saturation);
  w.Pod<std::uint8_t>(m.input.mono);
  w.Pod(m.regularization.lambda_s);
  w.Pod(m.regularization.lambda_r);
  const Transport& t = m.transport;
  w.Pod<std::int32_t>(t.grid.height);
  w.Pod<std::int32_t>(t.grid.width);
  w.Pod<std::int32_t>(t.image_width);
  w.Pod<std::int32_t>(t.image_height);
  w.Pod<std::int32_t>(t.channels);
  w.Vector(t.kept_texels);
  w.Vector(t.kept_pixels);
  w.Pod(ToImage(t.stats));
  for (const Eigen::MatrixXf& a : t.A) w.Matrix(a);
  w.String(m.factor_note);
  w.Pod<std::int32_t>(static_cast<std::int32_t>(m.systems.size()));
  for (const ChannelSystem& s : m.systems) {
    w.Pod(s.scale);
    w.Matrix(s.B);
    w.Pod<std::uint32_t>(static_cast<std::uint32_t>(s.factor.kind));
    w.Pod(s.factor.rcond);
    w.Matrix(s.factor.L);
    w.Matrix(s.factor.d);
    w.Matrix(s.factor.transpositions);
  }
}

// A factor every solve can use: finite, a positive diagonal (LLT) or a unit
// diagonal with positive pivots (LDLT: what FactorSpd stores for an SPD B),
// and transpositions that stay inside the matrix (SolveInPlace indexes with
// them unchecked).
void CheckFactor(const Factor& f, const Reader& r, int k) {
  if (!f.L.allFinite()) r.Fail(fmt::format("system {}: the factor L has non-finite entries", k));
  if (!std::isfinite(f.rcond) || f.rcond < 0) r.Fail(fmt::format("system {}: non-finite or negative rcond", k));
  const Eigen::Index n = f.L.rows();
  if (f.kind == FactorKind::kLlt) {
    for (Eigen::Index i = 0; i < n; ++i)
      if (!(f.L(i, i) > 0)) r.Fail(fmt::format("system {}: the diagonal of the factor is not positive at {}", k, i));
    return;
  }
  if (!f.d.allFinite()) r.Fail(fmt::format("system {}: the LDLT pivots are non-finite", k));
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!(f.d[i] > 0)) r.Fail(fmt::format("system {}: LDLT pivot {} is not positive (B is not SPD)", k, i));
    if (f.L(i, i) != 1) r.Fail(fmt::format("system {}: the LDLT factor has no unit diagonal at {}", k, i));
    if (f.transpositions[i] < 0 || f.transpositions[i] >= n)
      r.Fail(fmt::format("system {}: transposition {} = {} is outside 0..{}", k, i, f.transpositions[i], n - 1));
  }
}

// What a checksum cannot vouch for: a file written by a broken build (or
// forged) with the checksum made to match. Checked after the checksum, before
// any solve touches the contents.
void CheckContents(const Model& m, const Reader& r) {
  const CameraModel& c = m.camera;
  const std::pair<const char*, double> scalars[] = {
      {"camera fx", c.fx}, {"camera fy", c.fy}, {"camera cx", c.cx}, {"camera cy", c.cy},
      {"input gamma", m.input.gamma}, {"input saturation", m.input.saturation},
      {"regularization lambda_s", m.regularization.lambda_s}, {"regularization lambda_r", m.regularization.lambda_r}};
  for (const auto& [name, value] : scalars)
    if (!std::isfinite(value)) r.Fail(fmt::format("{} is non-finite", name));
  for (double v : c.distortion)
    if (!std::isfinite(v)) r.Fail("camera distortion has non-finite coefficients");
  if (!c.camera_from_world_rotation.allFinite()) r.Fail("camera rotation is non-finite");
  if (!c.camera_from_world_translation.allFinite()) r.Fail("camera translation is non-finite");
  for (const std::string& problem : c.Check()) r.Fail(problem);
  const Transport& t = m.transport;
  for (const Eigen::MatrixXf& a : t.A)
    if (!a.allFinite()) r.Fail("the transport matrix has non-finite entries");
  for (std::size_t k = 0; k < m.systems.size(); ++k) {
    const ChannelSystem& s = m.systems[k];
    if (!std::isfinite(s.scale) || !(s.scale > 0))
      r.Fail(fmt::format("system {}: non-finite or non-positive scale", k));
    if (!s.B.allFinite()) r.Fail(fmt::format("system {}: B has non-finite entries", k));
    for (Eigen::Index i = 0; i < s.B.rows(); ++i)
      if (!(s.B(i, i) > 0)) r.Fail(fmt::format("system {}: the diagonal of B is not positive at {}", k, i));
    // B is formed symmetric; allow rounding in case a writer symmetrised it differently.
    const double tolerance = 1e-12 * s.B.cwiseAbs().maxCoeff();
    if (s.B.rows() > 0 && (s.B - s.B.transpose()).cwiseAbs().maxCoeff() > tolerance)
      r.Fail(fmt::format("system {}: B is not symmetric", k));
    CheckFactor(s.factor, r, static_cast<int>(k));
  }
}

// The fields; CheckContents comes after the checksum (LoadModel).
Model ReadPayload(Reader& r) {
  Model m;
  m.scene_hash = r.String();
  m.scene_source = r.String();
  m.transport_version = r.Pod<std::int32_t>();
  CameraModel& c = m.camera;
  c.width = r.Pod<std::int32_t>();
  c.height = r.Pod<std::int32_t>();
  c.fx = r.Pod<double>();
  c.fy = r.Pod<double>();
  c.cx = r.Pod<double>();
  c.cy = r.Pod<double>();
  c.distortion = r.Vector<double>();
  // Check the shapes before assigning to fixed-size matrices (Eigen does not in release builds).
  const Eigen::MatrixXd rotation = r.Matrix<Eigen::MatrixXd>();
  if (rotation.rows() != 3 || rotation.cols() != 3) r.Fail("the camera rotation is not 3 x 3");
  c.camera_from_world_rotation = rotation;
  const Eigen::MatrixXd translation = r.Matrix<Eigen::MatrixXd>();
  if (translation.rows() != 3 || translation.cols() != 1) r.Fail("the camera translation is not 3 x 1");
  c.camera_from_world_translation = translation;
  const auto encoding = r.Pod<std::int32_t>();
  if (encoding < 0 || encoding > 2) r.Fail("unknown input encoding");
  m.input.encoding = static_cast<Encoding>(encoding);
  m.input.gamma = r.Pod<double>();
  m.input.saturation = r.Pod<double>();
  m.input.mono = r.Pod<std::uint8_t>() != 0;
  m.regularization.lambda_s = r.Pod<double>();
  m.regularization.lambda_r = r.Pod<double>();
  Transport& t = m.transport;
  t.grid.height = r.Pod<std::int32_t>();
  t.grid.width = r.Pod<std::int32_t>();
  t.image_width = r.Pod<std::int32_t>();
  t.image_height = r.Pod<std::int32_t>();
  t.channels = r.Pod<std::int32_t>();
  if (t.channels != 1 && t.channels != 3) r.Fail("transport channel count must be 1 or 3");
  // Before grid.size() and image_width * image_height are formed (int).
  if (t.grid.height <= 0 || t.grid.width <= 0 || t.grid.height > limits::kMaxEnvHeight ||
      t.grid.width > limits::kMaxEnvWidth)
    r.Fail(fmt::format("env grid {} x {} is outside 1..{} x 1..{}", t.grid.height, t.grid.width,
                       limits::kMaxEnvHeight, limits::kMaxEnvWidth));
  if (t.image_width <= 0 || t.image_height <= 0 || t.image_width > limits::kMaxCameraSidePx ||
      t.image_height > limits::kMaxCameraSidePx)
    r.Fail(fmt::format("model image size {} x {} is outside 1..{}", t.image_width, t.image_height,
                       limits::kMaxCameraSidePx));
  t.kept_texels = r.Vector<int>();
  t.kept_pixels = r.Vector<int>();
  t.stats = FromImage(r.Pod<StatsImage>());
  for (int k = 0; k < t.channels; ++k) t.A.push_back(r.Matrix<Eigen::MatrixXf>());
  m.factor_note = r.String();
  const auto systems = r.Pod<std::int32_t>();
  if (systems != t.channels) r.Fail("system count differs from the transport's channel count");
  const auto n = static_cast<Eigen::Index>(t.kept_texels.size());
  const auto pixels = static_cast<Eigen::Index>(t.kept_pixels.size());
  for (const Eigen::MatrixXf& a : t.A)
    if (a.rows() != pixels || a.cols() != n) r.Fail("transport matrix shape does not match the index maps");
  for (int texel : t.kept_texels)
    if (texel < 0 || texel >= t.grid.size()) r.Fail("a kept texel index is out of range");
  for (int pixel : t.kept_pixels)
    if (pixel < 0 || pixel >= t.image_width * t.image_height) r.Fail("a kept pixel index is out of range");
  for (int k = 0; k < systems; ++k) {
    ChannelSystem s;
    s.scale = r.Pod<double>();
    s.B = r.Matrix<Eigen::MatrixXd>();
    s.b_norm = s.B.norm();
    const auto kind = r.Pod<std::uint32_t>();
    if (kind != static_cast<std::uint32_t>(FactorKind::kLlt) && kind != static_cast<std::uint32_t>(FactorKind::kLdlt))
      r.Fail("unknown factor kind");
    s.factor.kind = static_cast<FactorKind>(kind);
    s.factor.rcond = r.Pod<double>();
    s.factor.L = r.Matrix<Eigen::MatrixXd>();
    // Vectors are stored as one-column matrices: any other shape is a bad file, not a vector.
    const Eigen::MatrixXd d = r.Matrix<Eigen::MatrixXd>();
    const Eigen::MatrixXi transpositions = r.Matrix<Eigen::MatrixXi>();
    if ((d.size() > 0 && d.cols() != 1) || (transpositions.size() > 0 && transpositions.cols() != 1))
      r.Fail("LDLT pivots or transpositions are not a column vector");
    s.factor.d = d.size() > 0 ? Eigen::VectorXd(d.col(0)) : Eigen::VectorXd();
    s.factor.transpositions = transpositions.size() > 0 ? Eigen::VectorXi(transpositions.col(0)) : Eigen::VectorXi();
    if (s.B.rows() != n || s.B.cols() != n || s.factor.L.rows() != n || s.factor.L.cols() != n)
      r.Fail("system or factor shape does not match the kept texels");
    if (s.factor.kind == FactorKind::kLdlt && (s.factor.d.size() != n || s.factor.transpositions.size() != n))
      r.Fail("LDLT factor is incomplete");
    m.systems.push_back(std::move(s));
  }
  if (!r.AtEnd()) r.Fail("unexpected bytes after the last field");
  return m;
}

}  // namespace

std::uint64_t SaveModel(const Model& model, const std::string& path) {
  Writer w;
  WritePayload(model, w);
  const std::vector<char>& payload = w.bytes();
  const std::uint64_t checksum = ModelChecksum(kModelFormatVersion, payload.data(), payload.size());
  std::vector<char> file;
  file.reserve(kHeaderBytes + payload.size() + 8);
  auto append = [&](const void* p, std::size_t n) {
    file.insert(file.end(), static_cast<const char*>(p), static_cast<const char*>(p) + n);
  };
  const std::uint32_t version = kModelFormatVersion, conventions = kConventionsVersion;
  const std::uint64_t size = payload.size();
  append(kMagic, sizeof(kMagic));
  append(&version, 4);
  append(&conventions, 4);
  append(&size, 8);
  append(payload.data(), payload.size());
  append(&checksum, 8);
  try {
    WriteFileAtomically(path, file.data(), file.size());
  } catch (const std::runtime_error& e) {
    throw ModelFileError(std::string("cannot save model: ") + e.what());
  }
  return checksum;
}

std::uint64_t ModelChecksum(std::uint32_t format_version, const void* payload, std::size_t size) {
  // Format 1's byte-wise FNV-1a was a sixth of the demo's start-up.
  return format_version == 1 ? Fnv1a64(payload, size) : FastHash64(payload, size);
}

Model LoadModel(const std::string& path, bool derive_compact) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw ModelFileError("cannot open model file '" + path + "'");
  const auto file_size = static_cast<std::uint64_t>(in.tellg());
  in.seekg(0);
  // The magic first, so that a short file that is not a model is not called truncated.
  char header[kHeaderBytes] = {};
  const auto head = static_cast<std::size_t>(std::min<std::uint64_t>(file_size, kHeaderBytes));
  in.read(header, static_cast<std::streamsize>(head));
  if (!in) throw ModelFileError("read error in model file '" + path + "'");
  if (std::memcmp(header, kMagic, std::min(head, sizeof(kMagic))) != 0)
    throw ModelFileError("'" + path + "' is not an umbra model file (bad magic); build one with `umbra build`");
  if (file_size < kHeaderBytes + 8)
    throw ModelFileError(fmt::format("model file '{}' is truncated: {} bytes, less than a header", path, file_size));
  std::uint32_t version, conventions;
  std::uint64_t payload_size;
  std::memcpy(&version, header + 8, 4);
  std::memcpy(&conventions, header + 12, 4);
  std::memcpy(&payload_size, header + 16, 8);
  if (version != kModelFormatVersion && version != 1)
    throw ModelFileError(fmt::format("model file '{}' has format version {}, this build reads 1 and {}: rebuild it with "
                                     "`umbra build`",
                                     path, version, kModelFormatVersion));
  if (conventions != static_cast<std::uint32_t>(kConventionsVersion))
    throw ModelFileError(fmt::format("model file '{}' was made under conventions version {}, this build uses {}: "
                                     "rebuild it with `umbra build`",
                                     path, conventions, kConventionsVersion));
  if (payload_size != file_size - kHeaderBytes - 8)
    throw ModelFileError(fmt::format("model file '{}' is truncated or padded: the header promises {} payload bytes, "
                                     "the file holds {}",
                                     path, payload_size, file_size - kHeaderBytes - 8));
  // Format 1: FNV-1a with the standard basis or (builds before it) the
  // mistyped one, both accepted as the same bit-flip protection; format 2: FastHash64.
  FastHasher fast;
  std::uint64_t fnv = kFnvOffset, fnv_legacy = kLegacyFnvOffset;
  Reader r(in, static_cast<std::size_t>(payload_size), path, [&](const void* p, std::size_t n) {
    if (version == 1) {
      fnv = Fnv1a64(p, n, fnv);
      fnv_legacy = Fnv1a64(p, n, fnv_legacy);
    } else {
      fast.Feed(p, n);
    }
  });
  Model model;
  std::string parse_error;
  try {
    model = ReadPayload(r);
  } catch (const ModelFileError& e) {
    parse_error = e.what();
    r.Drain();  // a bit flip is "corrupt", whatever field it landed in
  }
  std::uint64_t stored;
  in.read(reinterpret_cast<char*>(&stored), 8);
  if (!in) throw ModelFileError("read error in model file '" + path + "'");
  const bool standard = version == 1 ? fnv == stored : fast.Digest() == stored;
  if (!standard && !(version == 1 && fnv_legacy == stored))
    throw ModelFileError("model file '" + path + "' is corrupt: checksum mismatch; rebuild it with `umbra build`");
  if (!parse_error.empty()) throw ModelFileError(parse_error);
  if (!standard)
    spdlog::warn("model file '{}' has an old-style checksum (non-standard FNV-1a basis); `umbra build --force` "
                 "rewrites it",
                 path);
  CheckContents(model, r);
  if (derive_compact) model.DeriveCompactTransport();
  model.content_hash = stored;
  return model;
}

bool ModelIsUpToDate(const std::string& path, const std::string& scene_hash, std::string* reason) {
  if (!std::filesystem::exists(path)) {
    if (reason) *reason = "no model file yet";
    return false;
  }
  try {
    return ModelMatchesScene(LoadModel(path, /*derive_compact=*/false), scene_hash, reason);
  } catch (const ModelFileError& e) {
    if (reason) *reason = e.what();
    return false;
  }
}

bool ModelMatchesScene(const Model& m, const std::string& scene_hash, std::string* reason) {
  if (m.transport_version != kTransportVersion) {
    if (reason)
      *reason = fmt::format("it was built by transport version {}, this build is version {}", m.transport_version,
                            kTransportVersion);
    return false;
  }
  if (m.scene_hash != scene_hash) {
    if (reason) *reason = "the scene or one of its files changed (hash " + m.scene_hash + " -> " + scene_hash + ")";
    return false;
  }
  return true;
}

ModelMemory MemoryOf(const Model& model) {
  ModelMemory mem;
  for (const Eigen::MatrixXf& a : model.transport.A) mem.transport_bytes += a.size() * sizeof(float);
  for (const ChannelSystem& s : model.systems) {
    mem.system_bytes += s.B.size() * sizeof(double);
    mem.factor_bytes += s.factor.L.size() * sizeof(double) + s.factor.d.size() * sizeof(double) +
                        s.factor.transpositions.size() * sizeof(int);
  }
  mem.index_bytes = (model.transport.kept_pixels.size() + model.transport.kept_texels.size()) * sizeof(int);
  return mem;
}

}  // namespace umbra
