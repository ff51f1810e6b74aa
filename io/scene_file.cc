#include "io/scene_file.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "estimator/limits.h"
#include "io/hash.h"
#include "io/image_codec.h"
#include "io/image_header.h"
#include "io/mesh_io.h"
#include "io/strict_yaml.h"

namespace umbra {

namespace {

namespace fs = std::filesystem;

struct FileReference {
  int pos = 0;  // byte offset of the value in the scene file: the order of appearance
  std::string path;
};

Eigen::Vector3d Vector3(const YamlValue& v) {
  const std::vector<double> n = v.Vector(3);
  return Eigen::Vector3d(n[0], n[1], n[2]);
}

// rows x cols, given as `rows` lists of `cols` numbers or as rows*cols numbers (row-major).
Eigen::MatrixXd Matrix(const YamlValue& v, int rows, int cols) {
  const std::string shape = "expected a " + std::to_string(rows) + "x" + std::to_string(cols) +
                            " matrix (" + std::to_string(rows) + " lists of " + std::to_string(cols) +
                            " numbers, or " + std::to_string(rows * cols) + " numbers row by row)";
  if (!v.node.IsSequence()) v.Fail(shape + ", got " + DescribeYaml(v.node));
  Eigen::MatrixXd m(rows, cols);
  const std::vector<YamlValue> items = v.Elements();
  if (static_cast<int>(items.size()) == rows * cols) {
    for (int k = 0; k < rows * cols; ++k) m(k / cols, k % cols) = items[k].Number();
  } else if (static_cast<int>(items.size()) == rows) {
    for (int r = 0; r < rows; ++r) {
      if (!items[r].node.IsSequence() || static_cast<int>(items[r].node.size()) != cols)
        items[r].Fail(shape + ", got " + DescribeYaml(items[r].node) +
                      (items[r].node.IsSequence() ? " of " + std::to_string(items[r].node.size()) : ""));
      const std::vector<double> row = items[r].Numbers();
      for (int c = 0; c < cols; ++c) m(r, c) = row[c];
    }
  } else {
    v.Fail(shape + ", got a list of " + std::to_string(items.size()));
  }
  return m;
}

// A rotation matrix; one within 1e-3 of orthonormal (rounded decimals) is
// projected onto the nearest rotation, anything further is an error.
Eigen::Matrix3d Rotation(const YamlValue& v) {
  const Eigen::Matrix3d m = Matrix(v, 3, 3);
  const double deviation = (m.transpose() * m - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(deviation <= 1e-3) || m.determinant() <= 0)
    v.Fail("is not a rotation matrix (needs R^T R = I and det R = +1)");
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return svd.matrixU() * svd.matrixV().transpose();
}


class Loader {
 public:
  explicit Loader(std::string file) : file_(std::move(file)), dir_(fs::path(file_).parent_path()) {}

  Scene Load();
  const std::vector<FileReference>& references() const { return references_; }

  [[noreturn]] void Fail(int line, const std::string& key, const std::string& detail) const {
    throw ConfigError(file_, line, key, detail);
  }

  // A file named by the scene, relative to the scene file's directory; recorded for the hash.
  std::string FilePath(const YamlValue& v) {
    const fs::path named(v.String());
    const fs::path resolved = named.is_absolute() ? named : (dir_ / named).lexically_normal();
    std::error_code ec;
    if (!fs::exists(resolved, ec)) v.Fail("file not found: " + resolved.string());
    if (!fs::is_regular_file(resolved, ec)) v.Fail("not a regular file: " + resolved.string());
    const YAML::Mark mark = v.node.Mark();
    references_.push_back({mark.pos >= 0 ? mark.pos : 0, resolved.string()});
    return resolved.string();
  }

 private:
  void LoadCamera(const YamlValue& v, CameraModel* camera);
  void LoadModel(const YamlValue& v, ModelOptions* model);
  Mesh LoadSurface(const YamlValue& v);
  Albedo LoadAlbedo(const YamlValue& v, bool has_uvs, const std::string& mesh_file);
  std::shared_ptr<const Texture> LoadTexture(const YamlValue& v, bool srgb);
  std::vector<std::uint8_t> LoadMask(const YamlValue& v, int width, int height);
  std::vector<ConfigError::Problem> CheckProblems(const Scene& scene) const;

  std::string file_;
  fs::path dir_;
  std::vector<FileReference> references_;
  std::vector<std::pair<std::string, int>> section_lines_;       // top-level key -> line
  std::vector<std::pair<std::string, int>> surface_name_lines_;  // surface name -> line of its item
};

// Image dimensions from the header, before decoding (io/image_header.h).
void CheckImageHeader(const YamlValue& v, const std::string& path, const char* what) {
  try {
    CheckImageHeaderSize(path, what);
  } catch (const std::runtime_error& e) {
    v.Fail(e.what());
  }
}

// The decoded image (io/image_codec.h), a failure at the key's line.
cv::Mat ReadImage(const YamlValue& v, const std::string& path, const char* what) {
  try {
    return DecodeImageFile(path, ImageColour::kUnchanged, what);
  } catch (const std::runtime_error& e) {
    v.Fail(e.what());
  }
}

void Loader::LoadCamera(const YamlValue& v, CameraModel* camera) {
  const YamlMap m(v, {"width", "height", "fx", "fy", "cx", "cy", "distortion", "rvec", "tvec", "R", "t",
                      "camera_from_world"});
  camera->width = static_cast<int>(m.Require("width").Integer(1, limits::kMaxCameraSidePx));
  camera->height = static_cast<int>(m.Require("height").Integer(1, limits::kMaxCameraSidePx));
  // Bounds from estimator/limits.h, checked here to name the key (Scene::Check repeats them).
  const auto focal = [&](const char* key) {
    const YamlValue value = m.Require(key);
    const double f = value.Number();
    if (f >= limits::kMaxFocalPx) value.Fail(fmt::format("{} px is beyond the 1e6 px any camera has", f));
    return f;
  };
  camera->fx = focal("fx");
  camera->fy = focal("fy");
  const auto principal = [&](const char* key, int side) {
    const YamlValue value = m.Require(key);
    const double c = value.Number();
    if (!(std::abs(c - side / 2.0) <= limits::kMaxPrincipalPointOffsetImages * side))
      value.Fail(fmt::format("{} px is more than 4 image sizes ({} px) from the image centre", c, side));
    return c;
  };
  camera->cx = principal("cx", camera->width);
  camera->cy = principal("cy", camera->height);
  if (const auto d = m.Get("distortion")) {
    camera->distortion = d->Numbers();
    const size_t n = camera->distortion.size();
    if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14)
      d->Fail("expected 4, 5, 8, 12 or 14 coefficients (OpenCV order k1 k2 p1 p2 [k3 ...]), got " +
              std::to_string(n));
    for (double k : camera->distortion)
      if (!(std::abs(k) <= limits::kMaxDistortionCoefficient))
        d->Fail(fmt::format("coefficient {} is beyond the +-100 any lens has", k));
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
  if (present.empty()) v.FailAtKey("no extrinsics: " + forms);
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
    const YamlValue cfw = m.Require("camera_from_world");
    const Eigen::Matrix4d t = Matrix(cfw, 4, 4);
    if ((t.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9)
      cfw.Fail("the last row must be 0 0 0 1");
    const Eigen::Matrix3d r = t.topLeftCorner<3, 3>();
    const double deviation = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (!(deviation <= 1e-3) || r.determinant() <= 0)
      cfw.Fail("the top-left 3x3 block is not a rotation matrix (needs R^T R = I and det R = +1)");
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
    camera->camera_from_world_rotation = svd.matrixU() * svd.matrixV().transpose();
    camera->camera_from_world_translation = t.topRightCorner<3, 1>();
  }
  // Embree traces float rays: a camera beyond the stated bound trips its ray
  // validity assertion (an abort) or loses the scene to rounding.
  if (!(camera->CenterInWorld().cwiseAbs().maxCoeff() <= limits::kMaxSceneCoordinateM))
    m.Require(form == "rvec" ? "tvec" : form == "R" ? "t" : "camera_from_world")
        .Fail(fmt::format("puts the camera centre at {:g} m from the origin, beyond the 1e5 m float rays hold",
                          camera->CenterInWorld().cwiseAbs().maxCoeff()));
}

void Loader::LoadModel(const YamlValue& v, ModelOptions* model) {
  const YamlMap m(v, {"width", "height", "env", "samples_per_pixel", "samples_per_texel", "bounces",
                      "indirect_samples", "seed", "texel_threshold", "mask"});
  if (const auto e = m.Get("width")) model->width = static_cast<int>(e->Integer(1, limits::kMaxCameraSidePx));
  if (const auto e = m.Get("height")) model->height = static_cast<int>(e->Integer(1, limits::kMaxCameraSidePx));
  if (const auto e = m.Get("env")) {
    const YamlMap env(*e, {"height", "width"});
    if (const auto h = env.Get("height")) model->env_height = static_cast<int>(h->Integer(1, limits::kMaxEnvHeight));
    if (const auto w = env.Get("width")) model->env_width = static_cast<int>(w->Integer(1, limits::kMaxEnvWidth));
  }
  if (const auto e = m.Get("samples_per_pixel")) model->samples_per_pixel = e->Int();
  if (const auto e = m.Get("samples_per_texel")) model->samples_per_texel = e->Int();
  if (const auto e = m.Get("bounces")) model->bounces = e->Int();
  if (const auto e = m.Get("indirect_samples")) model->indirect_samples = e->Int();
  if (const auto e = m.Get("seed"))
    model->seed = static_cast<std::uint64_t>(e->Integer(0, std::numeric_limits<long long>::max()));
  if (const auto e = m.Get("texel_threshold")) model->texel_threshold = e->Number();
  if (const auto e = m.Get("mask")) model->mask = LoadMask(*e, model->width, model->height);
}

std::vector<std::uint8_t> Loader::LoadMask(const YamlValue& v, int width, int height) {
  const std::string path = FilePath(v);
  CheckImageHeader(v, path, "mask");
  const cv::Mat image = ReadImage(v, path, "mask");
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
    v.Fail("the mask " + path + " excludes every pixel (nonzero = use the pixel)");
  return mask;
}

std::shared_ptr<const Texture> Loader::LoadTexture(const YamlValue& v, bool srgb) {
  const std::string path = FilePath(v);
  CheckImageHeader(v, path, "texture");
  const cv::Mat image = ReadImage(v, path, "texture");
  double full_scale = 0;
  if (image.depth() == CV_8U) {
    full_scale = 255.0;
  } else if (image.depth() == CV_16U) {
    full_scale = 65535.0;
  } else {
    v.Fail(path + ": unsupported pixel depth (8- or 16-bit images only)");
  }
  const int channels = image.channels();
  if (channels < 1 || channels > 4) v.Fail(path + ": unsupported channel count " + std::to_string(channels));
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

Albedo Loader::LoadAlbedo(const YamlValue& v, bool has_uvs, const std::string& mesh_file) {
  Albedo albedo;
  auto in_range = [&](const YamlValue& e) {
    const double x = e.Number();
    if (!(x >= 0 && x <= 1)) e.Fail("albedo must be in [0, 1], got " + DescribeYaml(e.node));
    return static_cast<float>(x);
  };
  if (v.node.IsScalar()) {
    albedo.constant.setConstant(in_range(v));
  } else if (v.node.IsSequence()) {
    if (v.node.size() != 3) v.Fail("expected [r, g, b], got a list of " + std::to_string(v.node.size()));
    const std::vector<YamlValue> items = v.Elements();
    albedo.constant = Eigen::Vector3f(in_range(items[0]), in_range(items[1]), in_range(items[2]));
  } else if (v.node.IsMap()) {
    const YamlMap m(v, {"texture", "encoding"});
    bool srgb = true;
    if (const auto e = m.Get("encoding")) srgb = e->Enum({"srgb", "linear"}) == "srgb";
    const YamlValue texture = m.Require("texture");
    if (!has_uvs)
      texture.Fail("the surface has no texture coordinates" +
                   (mesh_file.empty() ? std::string() : " (" + mesh_file + " has no uvs)"));
    albedo.texture = LoadTexture(texture, srgb);
  } else {
    v.Fail("expected a number, [r, g, b] or {texture: FILE, encoding: srgb|linear}; got " + DescribeYaml(v.node));
  }
  return albedo;
}

Mesh Loader::LoadSurface(const YamlValue& v) {
  if (!v.node.IsMap())
    v.Fail("expected a map with 'mesh: FILE' or 'plane: {center, normal, size}', got " + DescribeYaml(v.node));
  const std::optional<YamlValue> mesh_entry = v.Peek("mesh"), plane_entry = v.Peek("plane");
  const bool has_mesh = mesh_entry.has_value(), has_plane = plane_entry.has_value();
  if (!has_mesh && !has_plane) v.Fail("a surface needs exactly one of 'mesh: FILE' or 'plane: {...}'");
  if (has_mesh && has_plane) plane_entry->FailAtKey("give only one of 'mesh' or 'plane'");

  if (has_plane) {
    const YamlMap m(v, {"plane", "name", "albedo", "observed"});
    const YamlMap plane(m.Require("plane"), {"center", "normal", "size"});
    const YamlValue center_value = plane.Require("center");
    const Eigen::Vector3d center = Vector3(center_value);
    if (!(center.cwiseAbs().maxCoeff() <= limits::kMaxSceneCoordinateM))
      center_value.Fail("beyond the 1e5 m from the origin that float rays hold");
    const YamlValue normal_value = plane.Require("normal");
    const Eigen::Vector3d normal = Vector3(normal_value);
    if (!(normal.norm() > 0)) normal_value.Fail("the normal must not be zero");
    const YamlValue size_value = plane.Require("size");
    double su = 0, sv = 0;
    if (size_value.node.IsSequence()) {
      const std::vector<double> s = size_value.Numbers();
      if (s.size() != 2) size_value.Fail("expected a number or [size_u, size_v]");
      su = s[0];
      sv = s[1];
    } else {
      su = sv = size_value.Number();
    }
    if (!(su > 0 && sv > 0)) size_value.Fail("plane sizes must be positive (metres)");
    if (!(su <= 2 * limits::kMaxSceneCoordinateM && sv <= 2 * limits::kMaxSceneCoordinateM))
      size_value.Fail("plane sizes must be at most 2e5 m (float rays hold 1e5 m from the origin)");
    Albedo albedo;
    if (const auto e = m.Get("albedo")) albedo = LoadAlbedo(*e, true, "");
    const std::string name = m.Has("name") ? m.Require("name").String() : "plane";
    Mesh mesh = MakePlane(center, normal, su, sv, albedo, name);
    if (const auto e = m.Get("observed")) mesh.observed = e->Boolean();
    return mesh;
  }

  const YamlMap m(v, {"mesh", "name", "transform", "translation", "rotation", "scale", "albedo", "observed"});
  const YamlValue mesh_value = m.Require("mesh");
  const std::string path = FilePath(mesh_value);
  MeshData data;
  try {
    data = ReadMesh(path);
  } catch (const std::runtime_error& e) {
    mesh_value.Fail(e.what());
  }
  Mesh mesh;
  mesh.name = m.Has("name") ? m.Require("name").String() : fs::path(path).stem().string();

  // p_world = translation * rotation * scale * p_file.
  Eigen::Matrix3d linear = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  if (const auto t = m.Get("transform")) {
    for (const char* other : {"translation", "rotation", "scale"})
      if (const auto e = m.Get(other))
        e->FailAtKey("give either 'transform' or translation/rotation/scale, not both");
    const Eigen::Matrix4d transform = Matrix(*t, 4, 4);
    if ((transform.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9)
      t->Fail("the last row must be 0 0 0 1");
    linear = transform.topLeftCorner<3, 3>();
    translation = transform.topRightCorner<3, 1>();
    if (!(std::abs(linear.determinant()) > 1e-12)) t->Fail("the transform is singular");
  } else {
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d scale = Eigen::Vector3d::Ones();
    if (const auto e = m.Get("translation")) {
      translation = Vector3(*e);
      if (!(translation.cwiseAbs().maxCoeff() <= limits::kMaxSceneCoordinateM))
        e->Fail("beyond the 1e5 m from the origin that float rays hold");
    }
    if (const auto e = m.Get("rotation")) {
      if (e->node.IsMap()) {
        const YamlMap r(*e, {"axis", "degrees"});
        const YamlValue axis_value = r.Require("axis");
        const Eigen::Vector3d axis = Vector3(axis_value);
        if (!(axis.norm() > 0)) axis_value.Fail("the rotation axis must not be zero");
        const double degrees = r.Require("degrees").Number();
        rotation = Eigen::AngleAxisd(degrees * kPi / 180.0, axis.normalized()).toRotationMatrix();
      } else {
        rotation = Rotation(*e);
      }
    }
    if (const auto e = m.Get("scale")) {
      if (e->node.IsSequence()) {
        scale = Vector3(*e);
      } else {
        scale.setConstant(e->Number());
      }
      if (!(scale.cwiseAbs().minCoeff() > 0)) e->Fail("scale factors must not be zero");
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
  if (const auto e = m.Get("observed")) mesh.observed = e->Boolean();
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
  const YamlDocument doc = LoadYamlDocument(file_, "scene file");
  const std::string& text = doc.text;
  if (doc.empty()) Fail(1, "", "the scene file is empty (it needs camera: and surfaces:)");

  Scene scene;
  scene.source = file_;
  const YamlMap top(doc.Root(), {"camera", "model", "surfaces", "regularization", "input"});
  for (const char* key : {"camera", "model", "surfaces", "regularization", "input"})
    if (const auto e = top.Get(key)) section_lines_.emplace_back(key, e->key_line);
  LoadCamera(top.Require("camera"), &scene.camera);
  if (const auto e = top.Get("model")) LoadModel(*e, &scene.model);
  const YamlValue surfaces = top.Require("surfaces");
  const std::vector<YamlValue> items = surfaces.Elements();
  if (items.empty()) surfaces.Fail("at least one surface is needed");
  for (const YamlValue& item : items) {
    scene.surfaces.push_back(LoadSurface(item));
    surface_name_lines_.emplace_back(scene.surfaces.back().name, item.line);
  }
  if (const auto e = top.Get("regularization")) {
    const YamlMap m(*e, {"lambda_s", "lambda_r"});
    if (const auto x = m.Get("lambda_s")) scene.regularization.lambda_s = x->Number();
    if (const auto x = m.Get("lambda_r")) scene.regularization.lambda_r = x->Number();
  }
  if (const auto e = top.Get("input")) {
    const YamlMap m(*e, {"encoding", "gamma", "saturation", "mono"});
    if (const auto x = m.Get("encoding")) {
      const std::string encoding = x->Enum({"srgb", "gamma", "linear"});
      scene.input.encoding = encoding == "srgb"    ? Encoding::kSrgb
                             : encoding == "gamma" ? Encoding::kGamma
                                                   : Encoding::kLinear;
    }
    if (const auto x = m.Get("gamma")) scene.input.gamma = x->Number();
    if (const auto x = m.Get("saturation")) scene.input.saturation = x->Number();
    if (const auto x = m.Get("mono")) scene.input.mono = x->Boolean();
  }

  const std::vector<ConfigError::Problem> problems = CheckProblems(scene);
  if (!problems.empty()) throw ConfigError(file_, problems);

  std::stable_sort(references_.begin(), references_.end(),
                   [](const FileReference& a, const FileReference& b) { return a.pos < b.pos; });
  const std::uint32_t version = static_cast<std::uint32_t>(kConventionsVersion);
  const unsigned char version_bytes[4] = {
      static_cast<unsigned char>(version), static_cast<unsigned char>(version >> 8),
      static_cast<unsigned char>(version >> 16), static_cast<unsigned char>(version >> 24)};
  std::uint64_t hash = Fnv1a64(version_bytes, sizeof(version_bytes), kLegacyFnvOffset);  // stable scene hashes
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

std::vector<std::string> NonUniformAlbedoSurfaces(const Scene& scene, float* value) {
  std::vector<std::string> bad;
  std::vector<const Mesh*> grey;
  for (const Mesh& m : scene.surfaces) {
    const Eigen::Vector3f& c = m.albedo.constant;
    if (m.albedo.texture)
      bad.push_back(m.name + " (a texture)");
    else if (!(c[0] == c[1] && c[1] == c[2]))
      bad.push_back(m.name + " (colour)");
    else
      grey.push_back(&m);
  }
  const bool same = std::all_of(grey.begin(), grey.end(), [&](const Mesh* m) {
    return m->albedo.constant[0] == grey.front()->albedo.constant[0];
  });
  if (!same)
    for (const Mesh* m : grey) bad.push_back(fmt::format("{} ({:g})", m->name, m->albedo.constant[0]));
  if (bad.empty() && value) *value = grey.empty() ? 1.0f : grey.front()->albedo.constant[0];
  return bad;
}

}  // namespace umbra
