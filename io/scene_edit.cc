// Scene-file edits that keep the user's layout and comments: aligned placements, a new camera.
#include "io/calibration.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <numeric>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/fmt/fmt.h>
#include <yaml-cpp/yaml.h>

#include "estimator/conventions.h"
#include "estimator/path_tracer.h"
#include "io/atomic_file.h"
#include "io/calibration_internal.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {

using calibration_internal::CameraMatrix;
using calibration_internal::DistortionVector;
using calibration_internal::FindObject;
using calibration_internal::GreyFloat;
using calibration_internal::Join;
using calibration_internal::Num;
using calibration_internal::NumList;
using calibration_internal::ReadImage;
using calibration_internal::RotationZ;
using calibration_internal::ToBgr8;
using calibration_internal::WritePngAtomically;
namespace fs = std::filesystem;

// ------------------------------------------------------------ scene file edits

namespace {

// A scene file as lines, edited in place so that everything not touched
// (comments, layout, other sections) stays as the user wrote it.
struct SceneText {
  std::string file;
  std::vector<std::string> lines;
  YAML::Node root;

  static SceneText Load(const std::string& path) {
    const YamlDocument doc = LoadYamlDocument(path, "scene file");
    SceneText s;
    s.file = path;
    s.root = doc.root;
    std::stringstream in(doc.text);
    for (std::string line; std::getline(in, line);) s.lines.push_back(line);
    return s;
  }
  std::string Text() const {
    std::string out;
    for (const std::string& l : lines) out += l + "\n";
    return out;
  }
};

// Column of the first character, -1 for a blank or comment-only line.
int IndentOf(const std::string& line) {
  const size_t i = line.find_first_not_of(' ');
  if (i == std::string::npos || line[i] == '#' || line[i] == '\r') return -1;
  return static_cast<int>(i);
}

// The entries of a block-style map in the text: each key's first line and
// the line after its value (trailing blank and comment lines excluded).
struct MapLayout {
  int column = 0;
  std::vector<std::tuple<std::string, int, int>> keys;  // key, first line, end line (exclusive)
};

MapLayout LayoutOf(const SceneText& text, const YAML::Node& map, const std::string& what) {
  if (!map.IsMap()) throw ConfigError(text.file, map.Mark().line + 1, what, "expected a map");
  if (map.Style() == YAML::EmitterStyle::Flow)
    throw ConfigError(text.file, map.Mark().line + 1, what,
                      "written in flow style ({...}): write it in block style (one key per line) so that umbra can "
                      "edit it");
  MapLayout layout;
  std::vector<std::pair<std::string, int>> keys;
  int column = -1;
  for (auto it = map.begin(); it != map.end(); ++it) {
    const YAML::Mark mark = it->first.Mark();
    if (column < 0) column = mark.column;
    if (mark.column != column || mark.line < 0)
      throw ConfigError(text.file, mark.line + 1, what, "cannot locate the map's keys in the text");
    keys.emplace_back(it->first.as<std::string>(), mark.line);
  }
  layout.column = std::max(column, 0);
  std::sort(keys.begin(), keys.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
  const int n_lines = static_cast<int>(text.lines.size());
  for (size_t k = 0; k < keys.size(); ++k) {
    int end;
    if (k + 1 < keys.size()) {
      end = keys[k + 1].second;
    } else {  // the map ends at the first line indented less than its keys
      end = keys[k].second + 1;
      while (end < n_lines) {
        const std::string& l = text.lines[end];
        const int indent = IndentOf(l);
        if (indent >= 0 && (indent < layout.column || l.rfind("---", 0) == 0 || l.rfind("...", 0) == 0)) break;
        if (indent == layout.column && l[indent] != '-') break;
        ++end;
      }
    }
    while (end - 1 > keys[k].second && IndentOf(text.lines[end - 1]) < 0) --end;
    layout.keys.emplace_back(keys[k].first, keys[k].second, end);
  }
  return layout;
}

// Removes the entries `remove` of the map and writes `entries` (lines
// relative to the map's indentation) where the first removed one was, or
// after the last entry.
void ReplaceEntries(SceneText* text, const MapLayout& layout, const std::vector<std::string>& remove,
                    const std::vector<std::string>& entries) {
  std::vector<bool> drop(text->lines.size(), false);
  int insert_at = -1;
  for (const auto& [key, first, end] : layout.keys)
    if (std::find(remove.begin(), remove.end(), key) != remove.end()) {
      for (int l = first; l < end; ++l) drop[l] = true;
      if (insert_at < 0 || first < insert_at) insert_at = first;
    }
  std::string first_prefix(layout.column, ' ');
  if (insert_at < 0) {
    insert_at = layout.keys.empty() ? static_cast<int>(text->lines.size()) : std::get<2>(layout.keys.back());
  } else {
    // The first entry of a list item shares the line with its "- ".
    first_prefix = text->lines[insert_at].substr(0, layout.column);
  }
  std::vector<std::string> out;
  for (int l = 0; l <= static_cast<int>(text->lines.size()); ++l) {
    if (l == insert_at)
      for (size_t e = 0; e < entries.size(); ++e)
        out.push_back((e == 0 ? first_prefix : std::string(layout.column, ' ')) + entries[e]);
    if (l < static_cast<int>(text->lines.size()) && !drop[l]) out.push_back(text->lines[l]);
  }
  text->lines = std::move(out);
}

// Rewrites a relative file name at a scalar node so that it still names the
// same file from `out_dir`.
void RebaseScalar(SceneText* text, const YAML::Node& node, bool in_flow, const fs::path& in_dir,
                  const fs::path& out_dir) {
  if (!node.IsScalar()) return;
  const std::string value = node.as<std::string>();
  if (value.empty() || fs::path(value).is_absolute()) return;
  const YAML::Mark mark = node.Mark();
  if (mark.line < 0 || mark.line >= static_cast<int>(text->lines.size())) return;
  std::string& line = text->lines[mark.line];
  const size_t begin = static_cast<size_t>(mark.column);
  if (begin >= line.size()) return;
  size_t end = begin;
  if (line[begin] == '"' || line[begin] == '\'') {
    const char q = line[begin];
    end = begin + 1;
    while (end < line.size() && !(line[end] == q && line[end - 1] != '\\')) ++end;
    ++end;
  } else {
    end = line.size();
    const size_t comment = line.find(" #", begin);
    if (comment != std::string::npos) end = comment;
    if (in_flow) end = std::min(end, line.find_first_of(",}]", begin));
    while (end > begin && line[end - 1] == ' ') --end;
  }
  std::error_code ec;
  const fs::path target = fs::weakly_canonical(in_dir / value, ec);
  std::string rebased = fs::relative(ec ? in_dir / value : target, out_dir, ec).generic_string();
  if (ec || rebased.empty()) rebased = (in_dir / value).generic_string();
  static const std::regex plain(R"(^[A-Za-z0-9_./+-]+$)");
  if (!std::regex_match(rebased, plain)) {
    std::string quoted = "\"";
    for (char c : rebased) quoted += (c == '"' || c == '\\') ? std::string("\\") + c : std::string(1, c);
    rebased = quoted + "\"";
  }
  line.replace(begin, end - begin, rebased);
}

void RebaseFileNames(SceneText* text, const std::string& scene_in, const std::string& scene_out) {
  const fs::path in_dir = fs::absolute(scene_in).parent_path();
  const fs::path out_dir = fs::absolute(scene_out).parent_path();
  std::error_code e1, e2;
  if (fs::weakly_canonical(in_dir, e1) == fs::weakly_canonical(out_dir, e2) && !e1 && !e2) return;
  const YAML::Node& root = text->root;
  if (root["model"] && root["model"].IsMap() && root["model"]["mask"])
    RebaseScalar(text, root["model"]["mask"], root["model"].Style() == YAML::EmitterStyle::Flow, in_dir, out_dir);
  if (root["surfaces"] && root["surfaces"].IsSequence())
    for (const YAML::Node& s : root["surfaces"]) {
      if (!s.IsMap()) continue;
      const bool flow = s.Style() == YAML::EmitterStyle::Flow;
      if (s["mesh"]) RebaseScalar(text, s["mesh"], flow, in_dir, out_dir);
      const YAML::Node albedo = s["albedo"];
      if (albedo && albedo.IsMap() && albedo["texture"])
        RebaseScalar(text, albedo["texture"], flow || albedo.Style() == YAML::EmitterStyle::Flow, in_dir, out_dir);
    }
}

std::vector<double> FlatNumbers(const YAML::Node& node) {
  std::vector<double> out;
  if (node.IsScalar()) {
    out.push_back(node.as<double>());
  } else if (node.IsSequence()) {
    for (const YAML::Node& n : node) {
      const std::vector<double> inner = FlatNumbers(n);
      out.insert(out.end(), inner.begin(), inner.end());
    }
  }
  return out;
}

void WriteText(const std::string& path, const SceneText& text) {
  const std::string out = text.Text();
  WriteFileAtomically(path, out.data(), out.size());
}

}  // namespace

void WriteAlignedScene(const std::string& scene_in, const std::string& scene_out, const std::string& object,
                       const PlanarDelta& delta, const Eigen::Vector3d& pivot_in_world) {
  const Scene scene = LoadScene(scene_in);  // validates the file and the object's name
  const int index = FindObject(scene, object);
  SceneText text = SceneText::Load(scene_in);
  const YAML::Node item = text.root["surfaces"][index];
  const std::string key = fmt::format("surfaces[{}]", index);
  if (!item["mesh"])
    throw ConfigError(scene_in, item.Mark().line + 1, key, "only mesh surfaces can be aligned (planes stay as given)");
  const Eigen::Matrix4d d = DeltaTransform(delta, pivot_in_world);
  std::vector<std::string> entries;
  auto row = [](const Eigen::RowVectorXd& v) {
    std::vector<double> x(v.data(), v.data() + v.size());
    return NumList(x);
  };
  if (item["transform"]) {
    const std::vector<double> t = FlatNumbers(item["transform"]);
    if (t.size() != 16) throw ConfigError(scene_in, item["transform"].Mark().line + 1, key + ".transform", "expected 4x4");
    Eigen::Matrix4d old;
    for (int i = 0; i < 16; ++i) old(i / 4, i % 4) = t[i];
    const Eigen::Matrix4d now = d * old;
    entries.push_back("transform: [" + row(now.row(0)) + ", " + row(now.row(1)) + ", " + row(now.row(2)) + ", " +
                      row(now.row(3)) + "]");
  } else {
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    if (item["translation"]) {
      const std::vector<double> t = FlatNumbers(item["translation"]);
      translation = Eigen::Vector3d(t.at(0), t.at(1), t.at(2));
    }
    if (const YAML::Node r = item["rotation"]) {
      if (r.IsMap()) {
        const std::vector<double> axis = FlatNumbers(r["axis"]);
        rotation = Eigen::AngleAxisd(r["degrees"].as<double>() * kPi / 180.0,
                                     Eigen::Vector3d(axis.at(0), axis.at(1), axis.at(2)).normalized())
                       .toRotationMatrix();
      } else {
        const std::vector<double> m = FlatNumbers(r);
        for (int i = 0; i < 9; ++i) rotation(i / 3, i % 3) = m.at(i);
        const Eigen::JacobiSVD<Eigen::Matrix3d> svd(rotation, Eigen::ComputeFullU | Eigen::ComputeFullV);
        rotation = svd.matrixU() * svd.matrixV().transpose();
      }
    }
    const Eigen::Vector3d new_translation = d.topLeftCorner<3, 3>() * translation + d.topRightCorner<3, 1>();
    const Eigen::AngleAxisd aa(RotationZ(delta.theta_deg * kPi / 180.0) * rotation);
    Eigen::Vector3d axis = aa.axis();
    double degrees = aa.angle() * 180.0 / kPi;
    if (std::abs(degrees) < 1e-12) axis = Eigen::Vector3d::UnitZ(), degrees = 0;
    Eigen::Index largest = 0;
    axis.cwiseAbs().maxCoeff(&largest);
    if (axis[largest] < 0) axis = -axis, degrees = -degrees;
    entries.push_back("translation: " + NumList({new_translation.x(), new_translation.y(), new_translation.z()}));
    entries.push_back("rotation: {axis: " + NumList({axis.x(), axis.y(), axis.z()}) + ", degrees: " + Num(degrees) + "}");
    if (const YAML::Node s = item["scale"]) {
      std::vector<double> v = FlatNumbers(s);
      for (double& x : v) x *= delta.scale;
      entries.push_back("scale: " + (s.IsSequence() ? NumList(v) : Num(v.at(0))));
    } else if (delta.scale != 1) {
      entries.push_back("scale: " + Num(delta.scale));
    }
  }
  RebaseFileNames(&text, scene_in, scene_out);
  ReplaceEntries(&text, LayoutOf(text, item, key), {"transform", "translation", "rotation", "scale"}, entries);
  WriteText(scene_out, text);
}

void WriteSceneWithCamera(const std::string& scene_in, const std::string& scene_out, const CameraModel& camera,
                          const std::vector<std::string>& comment) {
  SceneText text = SceneText::Load(scene_in);
  if (!text.root.IsMap() || !text.root["camera"])
    throw ConfigError(scene_in, 1, "camera", "the scene file has no camera: block to replace");
  std::vector<std::string> entries;
  std::stringstream block(CameraYaml(camera, comment));
  for (std::string line; std::getline(block, line);) entries.push_back(line);
  RebaseFileNames(&text, scene_in, scene_out);
  ReplaceEntries(&text, LayoutOf(text, text.root, "camera"), {"camera"}, entries);
  WriteText(scene_out, text);
}


}  // namespace umbra
