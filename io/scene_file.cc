#include "io/scene_file.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "io/hash.h"
#include "io/mesh_io.h"

namespace umbra {

std::string ConfigError::Format(const std::string& file, int line, const std::string& key,
                                const std::string& detail) {
  std::string text = file;
  if (line > 0) text += ":" + std::to_string(line);
  text += ": ";
  if (!key.empty()) text += key + ": ";
  return text + detail;
}

namespace {

std::string FormatAll(const std::string& file, const std::vector<ConfigError::Problem>& problems) {
  std::string text;
  for (const ConfigError::Problem& p : problems) {
    if (!text.empty()) text += "\n";
    text += ConfigError::Format(file, p.line, p.key, p.detail);
  }
  return problems.empty() ? ConfigError::Format(file, 0, "", "invalid scene") : text;
}

}  // namespace

ConfigError::ConfigError(const std::string& file, int line, const std::string& key, const std::string& detail)
    : std::runtime_error(Format(file, line, key, detail)),
      file_(file),
      line_(line),
      key_(key),
      detail_(detail) {}

ConfigError::ConfigError(const std::string& file, const std::vector<Problem>& problems)
    : std::runtime_error(FormatAll(file, problems)), file_(file) {
  if (!problems.empty()) {
    line_ = problems[0].line;
    key_ = problems[0].key;
    detail_ = problems[0].detail;
  }
}

namespace {

namespace fs = std::filesystem;

// A node of the document with the key path that leads to it and where it is.
struct Value {
  YAML::Node node;
  std::string key;   // dotted key path, e.g. "surfaces[1].albedo"
  int line = 0;      // 1-based line of the value (or of its key when the value has no position)
  int key_line = 0;  // 1-based line of the key naming it
};

int LineOf(const YAML::Node& node, int fallback) {
  const YAML::Mark mark = node.Mark();
  return mark.line >= 0 ? mark.line + 1 : fallback;
}

std::string Join(const std::vector<std::string>& items, const std::string& separator) {
  std::string text;
  for (const std::string& item : items) text += (text.empty() ? "" : separator) + item;
  return text;
}

std::string Describe(const YAML::Node& node) {
  if (!node.IsDefined() || node.IsNull()) return "nothing";
  if (node.IsMap()) return "a map";
  if (node.IsSequence()) return "a list";
  std::string s = node.Scalar();
  if (s.size() > 40) s = s.substr(0, 40) + "...";
  return node.Tag() == "!" ? "the string \"" + s + "\"" : "'" + s + "'";
}

// A quoted scalar ("1.5") is a string, never a number or a boolean.
bool IsPlainScalar(const YAML::Node& node) { return node.IsScalar() && node.Tag() != "!"; }

struct FileReference {
  int pos = 0;  // byte offset of the value in the scene file: the order of appearance
  std::string path;
};

class Loader;

// The entries of a map node, checked against the allowed keys.
class Map {
 public:
  Map(const Loader& loader, const Value& value, std::vector<std::string> allowed);
  bool Has(const std::string& key) const { return Find(key) != nullptr; }
  std::optional<Value> Get(const std::string& key) const {
    const Value* v = Find(key);
    return v ? std::optional<Value>(*v) : std::nullopt;
  }
  Value Require(const std::string& key) const;
  const Value& self() const { return self_; }
  std::string ChildKey(const std::string& key) const {
    return self_.key.empty() ? key : self_.key + "." + key;
  }

 private:
  const Value* Find(const std::string& key) const {
    for (const auto& [k, v] : entries_)
      if (k == key) return &v;
    return nullptr;
  }
  const Loader& loader_;
  Value self_;
  std::vector<std::pair<std::string, Value>> entries_;
};

class Loader {
 public:
  explicit Loader(std::string file) : file_(std::move(file)), dir_(fs::path(file_).parent_path()) {}

  Scene Load();
  const std::vector<FileReference>& references() const { return references_; }

  [[noreturn]] void Fail(int line, const std::string& key, const std::string& detail) const {
    throw ConfigError(file_, line, key, detail);
  }
  [[noreturn]] void Fail(const Value& v, const std::string& detail) const { Fail(v.line, v.key, detail); }

  double Number(const Value& v) const {
    if (!IsPlainScalar(v.node)) Fail(v, "expected a number, got " + Describe(v.node));
    std::string_view s = v.node.Scalar();
    if (!s.empty() && s[0] == '+') s.remove_prefix(1);
    double value = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
    if (s.empty() || ec != std::errc() || end != s.data() + s.size())
      Fail(v, "expected a number, got " + Describe(v.node));
    if (!std::isfinite(value)) Fail(v, "expected a finite number, got " + Describe(v.node));
    return value;
  }

  long long Integer(const Value& v, long long lo, long long hi) const {
    if (!IsPlainScalar(v.node)) Fail(v, "expected an integer, got " + Describe(v.node));
    std::string_view s = v.node.Scalar();
    if (!s.empty() && s[0] == '+') s.remove_prefix(1);
    long long value = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
    if (s.empty() || ec != std::errc() || end != s.data() + s.size())
      Fail(v, "expected an integer, got " + Describe(v.node));
    if (value < lo || value > hi)
      Fail(v, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                  std::to_string(value));
    return value;
  }

  int Int(const Value& v) const { return static_cast<int>(Integer(v, -2147483647LL - 1, 2147483647LL)); }

  bool Boolean(const Value& v) const {
    bool value = false;
    if (!IsPlainScalar(v.node) || !YAML::convert<bool>::decode(v.node, value))
      Fail(v, "expected true or false, got " + Describe(v.node));
    return value;
  }

  std::string String(const Value& v) const {
    if (!v.node.IsScalar() || v.node.Scalar().empty()) Fail(v, "expected a string, got " + Describe(v.node));
    return v.node.Scalar();
  }

  // One of `choices` (the enum names in the file).
  std::string Choice(const Value& v, const std::vector<std::string>& choices) const {
    const std::string s = v.node.IsScalar() ? v.node.Scalar() : "";
    if (std::find(choices.begin(), choices.end(), s) == choices.end())
      Fail(v, "expected one of " + Join(choices, ", ") + "; got " + Describe(v.node));
    return s;
  }

  std::vector<Value> Elements(const Value& v) const {
    if (!v.node.IsSequence()) Fail(v, "expected a list, got " + Describe(v.node));
    std::vector<Value> out;
    for (size_t i = 0; i < v.node.size(); ++i) {
      const YAML::Node child = v.node[i];
      out.push_back(
          {child, v.key + "[" + std::to_string(i) + "]", LineOf(child, v.line), LineOf(child, v.line)});
    }
    return out;
  }

  std::vector<double> Numbers(const Value& v) const {
    std::vector<double> out;
    for (const Value& e : Elements(v)) out.push_back(Number(e));
    return out;
  }

  Eigen::Vector3d Vector3(const Value& v) const {
    if (!v.node.IsSequence() || v.node.size() != 3)
      Fail(v, "expected a list of 3 numbers, got " + Describe(v.node));
    const std::vector<double> n = Numbers(v);
    return Eigen::Vector3d(n[0], n[1], n[2]);
  }

  // rows x cols, given as `rows` lists of `cols` numbers or as rows*cols numbers (row-major).
  Eigen::MatrixXd Matrix(const Value& v, int rows, int cols) const {
    const std::string shape = "expected a " + std::to_string(rows) + "x" + std::to_string(cols) +
                              " matrix (" + std::to_string(rows) + " lists of " + std::to_string(cols) +
                              " numbers, or " + std::to_string(rows * cols) + " numbers row by row)";
    if (!v.node.IsSequence()) Fail(v, shape + ", got " + Describe(v.node));
    Eigen::MatrixXd m(rows, cols);
    const std::vector<Value> items = Elements(v);
    if (static_cast<int>(items.size()) == rows * cols) {
      for (int k = 0; k < rows * cols; ++k) m(k / cols, k % cols) = Number(items[k]);
    } else if (static_cast<int>(items.size()) == rows) {
      for (int r = 0; r < rows; ++r) {
        if (!items[r].node.IsSequence() || static_cast<int>(items[r].node.size()) != cols)
          Fail(items[r],
               shape + ", got " + Describe(items[r].node) +
                   (items[r].node.IsSequence() ? " of " + std::to_string(items[r].node.size()) : ""));
        const std::vector<double> row = Numbers(items[r]);
        for (int c = 0; c < cols; ++c) m(r, c) = row[c];
      }
    } else {
      Fail(v, shape + ", got a list of " + std::to_string(items.size()));
    }
    return m;
  }

  // A rotation matrix; one within 1e-3 of orthonormal (rounded decimals) is
  // projected onto the nearest rotation, anything further is an error.
  Eigen::Matrix3d Rotation(const Value& v) const {
    const Eigen::Matrix3d m = Matrix(v, 3, 3);
    const double deviation = (m.transpose() * m - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (!(deviation <= 1e-3) || m.determinant() <= 0)
      Fail(v, "is not a rotation matrix (needs R^T R = I and det R = +1)");
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
    return svd.matrixU() * svd.matrixV().transpose();
  }

  // A file named by the scene, relative to the scene file's directory; recorded for the hash.
  std::string FilePath(const Value& v) {
    const fs::path named(String(v));
    const fs::path resolved = named.is_absolute() ? named : (dir_ / named).lexically_normal();
    std::error_code ec;
    if (!fs::exists(resolved, ec)) Fail(v, "file not found: " + resolved.string());
    if (!fs::is_regular_file(resolved, ec)) Fail(v, "not a regular file: " + resolved.string());
    const YAML::Mark mark = v.node.Mark();
    references_.push_back({mark.pos >= 0 ? mark.pos : 0, resolved.string()});
    return resolved.string();
  }

 private:
  void LoadCamera(const Value& v, CameraModel* camera);
  void LoadModel(const Value& v, ModelOptions* model);
  Mesh LoadSurface(const Value& v);
  Albedo LoadAlbedo(const Value& v, bool has_uvs, const std::string& mesh_file);
  std::shared_ptr<const Texture> LoadTexture(const Value& v, bool srgb);
  std::vector<std::uint8_t> LoadMask(const Value& v, int width, int height);
  std::vector<ConfigError::Problem> CheckProblems(const Scene& scene) const;

  std::string file_;
  fs::path dir_;
  std::vector<FileReference> references_;
  std::vector<std::pair<std::string, int>> section_lines_;       // top-level key -> line
  std::vector<std::pair<std::string, int>> surface_name_lines_;  // surface name -> line of its item
};

Map::Map(const Loader& loader, const Value& value, std::vector<std::string> allowed)
    : loader_(loader), self_(value) {
  const std::string allowed_text = Join(allowed, ", ");
  if (!value.node.IsMap())
    loader.Fail(value, "expected a map with keys " + allowed_text + "; got " + Describe(value.node));
  for (auto it = value.node.begin(); it != value.node.end(); ++it) {
    const YAML::Node key_node = it->first;
    const int key_line = LineOf(key_node, value.line);
    if (!key_node.IsScalar())
      loader.Fail(key_line, value.key, "keys must be plain names, got " + Describe(key_node));
    const std::string key = key_node.Scalar();
    const std::string path = ChildKey(key);
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
      loader.Fail(key_line, path, "unknown key '" + key + "' (allowed: " + allowed_text + ")");
    if (Find(key)) loader.Fail(key_line, path, "duplicate key '" + key + "'");
    // An empty value's mark is wherever the parser stopped (often the next line): use the key's.
    const int line = it->second.IsNull() ? key_line : LineOf(it->second, key_line);
    entries_.emplace_back(key, Value{it->second, path, line, key_line});
  }
}

Value Map::Require(const std::string& key) const {
  const Value* v = Find(key);
  if (!v) loader_.Fail(self_.key_line, ChildKey(key), "required key is missing");
  return *v;
}

void Loader::LoadCamera(const Value& v, CameraModel* camera) {
  const Map m(*this, v,
              {"width", "height", "fx", "fy", "cx", "cy", "distortion", "rvec", "tvec", "R", "t",
               "camera_from_world"});
  camera->width = static_cast<int>(Integer(m.Require("width"), 1, 1 << 20));
  camera->height = static_cast<int>(Integer(m.Require("height"), 1, 1 << 20));
  camera->fx = Number(m.Require("fx"));
  camera->fy = Number(m.Require("fy"));
  camera->cx = Number(m.Require("cx"));
  camera->cy = Number(m.Require("cy"));
  if (const auto d = m.Get("distortion")) {
    camera->distortion = Numbers(*d);
    const size_t n = camera->distortion.size();
    if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14)
      Fail(*d, "expected 4, 5, 8, 12 or 14 coefficients (OpenCV order k1 k2 p1 p2 [k3 ...]), got " +
                   std::to_string(n));
  }
  const std::string forms = "give exactly one of rvec + tvec, R + t or camera_from_world (world-to-camera)";
  // The extrinsic forms present, in document order of their first key.
  std::vector<std::pair<int, std::string>> present;
  for (const auto& [form, keys] : std::vector<std::pair<std::string, std::vector<std::string>>>{
           {"rvec", {"rvec", "tvec"}}, {"R", {"R", "t"}}, {"camera_from_world", {"camera_from_world"}}}) {
    int line = 0;
    std::string first;
    for (const std::string& key : keys)
      if (const auto e = m.Get(key))
        if (first.empty() || e->key_line < line) {
          line = e->key_line;
          first = key;
        }
    if (!first.empty()) present.emplace_back(line, form);
  }
  if (present.empty()) Fail(v.key_line, v.key, "no extrinsics: " + forms);
  if (present.size() > 1) {
    std::sort(present.begin(), present.end());
    Fail(present[1].first, m.ChildKey(present[1].second), "more than one extrinsics form: " + forms);
  }
  const std::string& form = present[0].second;
  if (form == "rvec") {
    const Eigen::Vector3d rvec = Vector3(m.Require("rvec"));
    const Eigen::Vector3d tvec = Vector3(m.Require("tvec"));
    // OpenCV Rodrigues: rotation by |rvec| radians about rvec / |rvec|.
    const double angle = rvec.norm();
    camera->camera_from_world_rotation =
        angle > 0 ? Eigen::AngleAxisd(angle, rvec / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
    camera->camera_from_world_translation = tvec;
  } else if (form == "R") {
    camera->camera_from_world_rotation = Rotation(m.Require("R"));
    camera->camera_from_world_translation = Vector3(m.Require("t"));
  } else {
    const Value cfw = m.Require("camera_from_world");
    const Eigen::Matrix4d t = Matrix(cfw, 4, 4);
    if ((t.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9)
      Fail(cfw, "the last row must be 0 0 0 1");
    const Eigen::Matrix3d r = t.topLeftCorner<3, 3>();
    const double deviation = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (!(deviation <= 1e-3) || r.determinant() <= 0)
      Fail(cfw, "the top-left 3x3 block is not a rotation matrix (needs R^T R = I and det R = +1)");
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
    camera->camera_from_world_rotation = svd.matrixU() * svd.matrixV().transpose();
    camera->camera_from_world_translation = t.topRightCorner<3, 1>();
  }
}

void Loader::LoadModel(const Value& v, ModelOptions* model) {
  const Map m(*this, v,
              {"width", "height", "env", "samples_per_pixel", "samples_per_texel", "bounces",
               "indirect_samples", "seed", "texel_threshold", "mask"});
  constexpr long long kBig = 1 << 20;
  if (const auto e = m.Get("width")) model->width = static_cast<int>(Integer(*e, 1, kBig));
  if (const auto e = m.Get("height")) model->height = static_cast<int>(Integer(*e, 1, kBig));
  if (const auto e = m.Get("env")) {
    const Map env(*this, *e, {"height", "width"});
    if (const auto h = env.Get("height")) model->env_height = static_cast<int>(Integer(*h, 1, kBig));
    if (const auto w = env.Get("width")) model->env_width = static_cast<int>(Integer(*w, 1, kBig));
  }
  if (const auto e = m.Get("samples_per_pixel")) model->samples_per_pixel = Int(*e);
  if (const auto e = m.Get("samples_per_texel")) model->samples_per_texel = Int(*e);
  if (const auto e = m.Get("bounces")) model->bounces = Int(*e);
  if (const auto e = m.Get("indirect_samples")) model->indirect_samples = Int(*e);
  if (const auto e = m.Get("seed"))
    model->seed = static_cast<std::uint64_t>(Integer(*e, 0, std::numeric_limits<long long>::max()));
  if (const auto e = m.Get("texel_threshold")) model->texel_threshold = Number(*e);
  if (const auto e = m.Get("mask")) model->mask = LoadMask(*e, model->width, model->height);
}

std::vector<std::uint8_t> Loader::LoadMask(const Value& v, int width, int height) {
  const std::string path = FilePath(v);
  const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) Fail(v, "cannot read the image " + path);
  // Nonzero in any colour channel (alpha ignored) = use the pixel.
  std::vector<cv::Mat> channels;
  cv::split(image, channels);
  if (channels.size() == 4) channels.pop_back();
  cv::Mat any = channels[0] != 0;
  for (size_t c = 1; c < channels.size(); ++c) any |= channels[c] != 0;
  cv::Mat resized;
  cv::resize(any, resized, cv::Size(width, height), 0, 0, cv::INTER_NEAREST);
  std::vector<std::uint8_t> mask(static_cast<size_t>(width) * height);
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c)
      mask[static_cast<size_t>(r) * width + c] = resized.at<std::uint8_t>(r, c) ? 1 : 0;
  if (std::none_of(mask.begin(), mask.end(), [](std::uint8_t x) { return x != 0; }))
    Fail(v, "the mask " + path + " excludes every pixel (nonzero = use the pixel)");
  return mask;
}

std::shared_ptr<const Texture> Loader::LoadTexture(const Value& v, bool srgb) {
  const std::string path = FilePath(v);
  const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (image.empty()) Fail(v, "cannot read the image " + path);
  double full_scale = 0;
  if (image.depth() == CV_8U) {
    full_scale = 255.0;
  } else if (image.depth() == CV_16U) {
    full_scale = 65535.0;
  } else {
    Fail(v, path + ": unsupported pixel depth (8- or 16-bit images only)");
  }
  const int channels = image.channels();
  if (channels < 1 || channels > 4) Fail(v, path + ": unsupported channel count " + std::to_string(channels));
  cv::Mat values;
  image.convertTo(values, CV_MAKETYPE(CV_64F, channels), 1.0 / full_scale);
  auto decode = [srgb](double c) {
    c = std::clamp(c, 0.0, 1.0);
    if (!srgb) return static_cast<float>(c);
    // IEC 61966-2-1 sRGB decoding.
    return static_cast<float>(c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4));
  };
  auto texture = std::make_shared<Texture>();
  texture->width = image.cols;
  texture->height = image.rows;
  texture->texels.resize(static_cast<size_t>(image.cols) * image.rows);
  for (int r = 0; r < image.rows; ++r) {
    const double* row = values.ptr<double>(r);
    for (int c = 0; c < image.cols; ++c) {
      const double* px = row + static_cast<size_t>(c) * channels;
      Eigen::Vector3f rgb;
      if (channels < 3) {
        rgb.setConstant(decode(px[0]));
      } else {
        rgb = Eigen::Vector3f(decode(px[2]), decode(px[1]), decode(px[0]));  // OpenCV stores BGR(A)
      }
      texture->texels[static_cast<size_t>(r) * image.cols + c] = rgb;
    }
  }
  return texture;
}

Albedo Loader::LoadAlbedo(const Value& v, bool has_uvs, const std::string& mesh_file) {
  Albedo albedo;
  auto in_range = [&](const Value& e) {
    const double x = Number(e);
    if (!(x >= 0 && x <= 1)) Fail(e, "albedo must be in [0, 1], got " + Describe(e.node));
    return static_cast<float>(x);
  };
  if (v.node.IsScalar()) {
    albedo.constant.setConstant(in_range(v));
  } else if (v.node.IsSequence()) {
    if (v.node.size() != 3) Fail(v, "expected [r, g, b], got a list of " + std::to_string(v.node.size()));
    const std::vector<Value> items = Elements(v);
    albedo.constant = Eigen::Vector3f(in_range(items[0]), in_range(items[1]), in_range(items[2]));
  } else if (v.node.IsMap()) {
    const Map m(*this, v, {"texture", "encoding"});
    bool srgb = true;
    if (const auto e = m.Get("encoding")) srgb = Choice(*e, {"srgb", "linear"}) == "srgb";
    const Value texture = m.Require("texture");
    if (!has_uvs)
      Fail(texture, "the surface has no texture coordinates" +
                        (mesh_file.empty() ? std::string() : " (" + mesh_file + " has no uvs)"));
    albedo.texture = LoadTexture(texture, srgb);
  } else {
    Fail(v,
         "expected a number, [r, g, b] or {texture: FILE, encoding: srgb|linear}; got " + Describe(v.node));
  }
  return albedo;
}

Mesh Loader::LoadSurface(const Value& v) {
  if (!v.node.IsMap())
    Fail(v, "expected a map with 'mesh: FILE' or 'plane: {center, normal, size}', got " + Describe(v.node));
  bool has_mesh = false, has_plane = false;
  int plane_line = v.line;
  for (auto it = v.node.begin(); it != v.node.end(); ++it) {
    if (!it->first.IsScalar()) continue;
    if (it->first.Scalar() == "mesh") has_mesh = true;
    if (it->first.Scalar() == "plane") {
      has_plane = true;
      plane_line = LineOf(it->first, v.line);
    }
  }
  if (!has_mesh && !has_plane) Fail(v, "a surface needs exactly one of 'mesh: FILE' or 'plane: {...}'");
  if (has_mesh && has_plane) Fail(plane_line, v.key + ".plane", "give only one of 'mesh' or 'plane'");

  if (has_plane) {
    const Map m(*this, v, {"plane", "name", "albedo", "observed"});
    const Map plane(*this, m.Require("plane"), {"center", "normal", "size"});
    const Eigen::Vector3d center = Vector3(plane.Require("center"));
    const Value normal_value = plane.Require("normal");
    const Eigen::Vector3d normal = Vector3(normal_value);
    if (!(normal.norm() > 0)) Fail(normal_value, "the normal must not be zero");
    const Value size_value = plane.Require("size");
    double su = 0, sv = 0;
    if (size_value.node.IsSequence()) {
      const std::vector<double> s = Numbers(size_value);
      if (s.size() != 2) Fail(size_value, "expected a number or [size_u, size_v]");
      su = s[0];
      sv = s[1];
    } else {
      su = sv = Number(size_value);
    }
    if (!(su > 0 && sv > 0)) Fail(size_value, "plane sizes must be positive (metres)");
    Albedo albedo;
    if (const auto e = m.Get("albedo")) albedo = LoadAlbedo(*e, true, "");
    const std::string name = m.Has("name") ? String(m.Require("name")) : "plane";
    Mesh mesh = MakePlane(center, normal, su, sv, albedo, name);
    if (const auto e = m.Get("observed")) mesh.observed = Boolean(*e);
    return mesh;
  }

  const Map m(*this, v,
              {"mesh", "name", "transform", "translation", "rotation", "scale", "albedo", "observed"});
  const Value mesh_value = m.Require("mesh");
  const std::string path = FilePath(mesh_value);
  MeshData data;
  try {
    data = ReadMesh(path);
  } catch (const std::runtime_error& e) {
    Fail(mesh_value, e.what());
  }
  Mesh mesh;
  mesh.name = m.Has("name") ? String(m.Require("name")) : fs::path(path).stem().string();

  // p_world = translation * rotation * scale * p_file.
  Eigen::Matrix3d linear = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  if (const auto t = m.Get("transform")) {
    for (const char* other : {"translation", "rotation", "scale"})
      if (const auto e = m.Get(other))
        Fail(e->key_line, e->key, "give either 'transform' or translation/rotation/scale, not both");
    const Eigen::Matrix4d transform = Matrix(*t, 4, 4);
    if ((transform.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9)
      Fail(*t, "the last row must be 0 0 0 1");
    linear = transform.topLeftCorner<3, 3>();
    translation = transform.topRightCorner<3, 1>();
    if (!(std::abs(linear.determinant()) > 1e-12)) Fail(*t, "the transform is singular");
  } else {
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d scale = Eigen::Vector3d::Ones();
    if (const auto e = m.Get("translation")) translation = Vector3(*e);
    if (const auto e = m.Get("rotation")) {
      if (e->node.IsMap()) {
        const Map r(*this, *e, {"axis", "degrees"});
        const Value axis_value = r.Require("axis");
        const Eigen::Vector3d axis = Vector3(axis_value);
        if (!(axis.norm() > 0)) Fail(axis_value, "the rotation axis must not be zero");
        const double degrees = Number(r.Require("degrees"));
        rotation = Eigen::AngleAxisd(degrees * kPi / 180.0, axis.normalized()).toRotationMatrix();
      } else {
        rotation = Rotation(*e);
      }
    }
    if (const auto e = m.Get("scale")) {
      if (e->node.IsSequence()) {
        scale = Vector3(*e);
      } else {
        scale.setConstant(Number(*e));
      }
      if (!(scale.cwiseAbs().minCoeff() > 0)) Fail(*e, "scale factors must not be zero");
    }
    linear = rotation * scale.asDiagonal();
  }
  mesh.positions.reserve(data.positions.size());
  for (const Eigen::Vector3f& p : data.positions)
    mesh.positions.push_back((linear * p.cast<double>() + translation).cast<float>());
  mesh.triangles = std::move(data.triangles);
  // A mirroring transform turns counter-clockwise into clockwise: restore the fronts.
  if (linear.determinant() < 0)
    for (Eigen::Vector3i& t : mesh.triangles) std::swap(t[1], t[2]);
  mesh.uvs = std::move(data.uvs);
  if (const auto e = m.Get("albedo")) mesh.albedo = LoadAlbedo(*e, !mesh.uvs.empty(), path);
  if (const auto e = m.Get("observed")) mesh.observed = Boolean(*e);
  return mesh;
}

std::vector<ConfigError::Problem> Loader::CheckProblems(const Scene& scene) const {
  std::vector<ConfigError::Problem> problems;
  auto section = [&](const std::string& key) {
    for (const auto& [k, line] : section_lines_)
      if (k == key) return line;
    return 0;
  };
  // Scene::Check names the section each message belongs to; point at it.
  for (const std::string& error : scene.Check()) {
    ConfigError::Problem p;
    p.detail = error;
    for (const char* key : {"camera", "model", "regularization", "input"})
      if (error.rfind(std::string(key) + " ", 0) == 0) {
        p.key = key;
        p.line = section(key);
      }
    if (error.rfind("scene has no surfaces", 0) == 0) {
      p.key = "surfaces";
      p.line = section("surfaces");
    }
    if (error.rfind("surface '", 0) == 0)
      for (size_t i = 0; i < surface_name_lines_.size(); ++i)
        if (error.rfind("surface '" + surface_name_lines_[i].first + "'", 0) == 0) {
          p.key = "surfaces[" + std::to_string(i) + "]";
          p.line = surface_name_lines_[i].second;
          break;
        }
    problems.push_back(p);
  }
  return problems;
}

Scene Loader::Load() {
  std::string text;
  {
    std::ifstream in(file_, std::ios::binary);
    std::error_code ec;
    if (!in || fs::is_directory(file_, ec))
      Fail(0, "", fs::exists(file_, ec) ? "cannot read the scene file" : "no such scene file");
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    if (in.bad()) Fail(0, "", "read error");
  }
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    Fail(e.mark.line >= 0 ? e.mark.line + 1 : 0, "", "invalid YAML: " + e.msg);
  }
  if (!root.IsDefined() || root.IsNull())
    Fail(1, "", "the scene file is empty (it needs camera: and surfaces:)");

  Scene scene;
  scene.source = file_;
  const Map top(*this, Value{root, "", LineOf(root, 1), 1},
                {"camera", "model", "surfaces", "regularization", "input"});
  for (const char* key : {"camera", "model", "surfaces", "regularization", "input"})
    if (const auto e = top.Get(key)) section_lines_.emplace_back(key, e->key_line);
  LoadCamera(top.Require("camera"), &scene.camera);
  if (const auto e = top.Get("model")) LoadModel(*e, &scene.model);
  const Value surfaces = top.Require("surfaces");
  const std::vector<Value> items = Elements(surfaces);
  if (items.empty()) Fail(surfaces, "at least one surface is needed");
  for (const Value& item : items) {
    scene.surfaces.push_back(LoadSurface(item));
    surface_name_lines_.emplace_back(scene.surfaces.back().name, item.line);
  }
  if (const auto e = top.Get("regularization")) {
    const Map m(*this, *e, {"lambda_s", "lambda_r"});
    if (const auto x = m.Get("lambda_s")) scene.regularization.lambda_s = Number(*x);
    if (const auto x = m.Get("lambda_r")) scene.regularization.lambda_r = Number(*x);
  }
  if (const auto e = top.Get("input")) {
    const Map m(*this, *e, {"encoding", "gamma", "saturation", "mono"});
    if (const auto x = m.Get("encoding")) {
      const std::string encoding = Choice(*x, {"srgb", "gamma", "linear"});
      scene.input.encoding = encoding == "srgb"    ? Encoding::kSrgb
                             : encoding == "gamma" ? Encoding::kGamma
                                                   : Encoding::kLinear;
    }
    if (const auto x = m.Get("gamma")) scene.input.gamma = Number(*x);
    if (const auto x = m.Get("saturation")) scene.input.saturation = Number(*x);
    if (const auto x = m.Get("mono")) scene.input.mono = Boolean(*x);
  }

  const std::vector<ConfigError::Problem> problems = CheckProblems(scene);
  if (!problems.empty()) throw ConfigError(file_, problems);

  std::stable_sort(references_.begin(), references_.end(),
                   [](const FileReference& a, const FileReference& b) { return a.pos < b.pos; });
  const std::uint32_t version = static_cast<std::uint32_t>(kConventionsVersion);
  const unsigned char version_bytes[4] = {
      static_cast<unsigned char>(version), static_cast<unsigned char>(version >> 8),
      static_cast<unsigned char>(version >> 16), static_cast<unsigned char>(version >> 24)};
  std::uint64_t hash = Fnv1a64(version_bytes, sizeof(version_bytes));
  hash = Fnv1a64(text.data(), text.size(), hash);
  for (const FileReference& ref : references_) {
    try {
      hash = HashFile(ref.path, hash);
    } catch (const std::runtime_error& e) {
      Fail(0, "", e.what());
    }
  }
  scene.hash = HexDigest(hash);
  return scene;
}

}  // namespace

Scene LoadScene(const std::string& path) { return Loader(path).Load(); }

std::vector<std::string> SceneInputFiles(const std::string& path) {
  Loader loader(path);
  loader.Load();
  std::vector<std::string> files = {path};
  for (const FileReference& ref : loader.references()) files.push_back(ref.path);
  return files;
}

}  // namespace umbra
