#include "cli/sequence.h"

#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <optional>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include "cli/render_frame.h"
#include "estimator/conventions.h"
#include "io/atomic_file.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/recording.h"
#include "io/scene_file.h"
#include "io/strict_yaml.h"

namespace umbra {

namespace fs = std::filesystem;

namespace {

std::shared_ptr<spdlog::logger> Log() { return spdlog::get("cli"); }

double WrapDeg(double a) {
  a = std::fmod(a + 180.0, 360.0);
  if (a < 0) a += 360.0;
  return a - 180.0;
}

}  // namespace

double SequenceSpec::GlobalScale(int i) const {
  if (kind == SequenceKind::kDrift) return 1 + amplitude * std::sin(2 * kPi * (i / fps) / period_s);
  if (kind == SequenceKind::kJump) return i < frame_index ? 1.0 : factor;
  return 1.0;
}

SequenceSpec LoadSequenceSpec(const std::string& path) {
  SequenceSpec spec;
  spec.file = path;
  const YamlDocument doc = LoadYamlDocument(path);
  spec.text = doc.text;
  const YamlValue root = doc.Root();
  if (!root.node.IsMap()) root.Fail("must be a mapping (frames, fps, kind, ...)");
  // The kind decides which other keys are allowed, so it is read first.
  const std::optional<YamlValue> kind_value = root.Peek("kind");
  if (!kind_value) throw ConfigError(path, root.line, "kind", "required key is missing");
  const std::string kind =
      kind_value->Enum({"distant_occluder", "walking_occluder", "drift", "jump", "static", "near_object"});
  std::vector<std::string> allowed = {"frames", "fps", "start_time", "kind", "render_seed"};
  std::vector<std::string> required;
  if (kind == "distant_occluder") {
    spec.kind = SequenceKind::kDistantOccluder;
    required = {"azimuth_start_deg", "azimuth_end_deg", "elevation_deg", "width_deg"};
    allowed.push_back("transmission");
    allowed.push_back("present_frames");
  } else if (kind == "walking_occluder") {
    spec.kind = SequenceKind::kWalkingOccluder;
    required = {"path_start", "path_end"};
    for (const char* k : {"height_m", "radius_m", "albedo", "ground_z", "present_frames"}) allowed.push_back(k);
  } else if (kind == "near_object") {
    spec.kind = SequenceKind::kNearObject;
    required = {"box_center", "box_size_m"};
    for (const char* k : {"albedo", "ground_z", "present_frames"}) allowed.push_back(k);
  } else if (kind == "drift") {
    spec.kind = SequenceKind::kDrift;
    required = {"amplitude", "period_s"};
  } else if (kind == "jump") {
    spec.kind = SequenceKind::kJump;
    required = {"frame_index", "factor"};
  } else {
    spec.kind = SequenceKind::kStatic;
  }
  for (const std::string& r : required) allowed.push_back(r);
  required.push_back("frames");
  required.push_back("fps");
  const YamlMap top(root, allowed, " for kind " + kind);
  top.RequireKeys(required, " (kind " + kind + ")");
  auto number = [&](const std::string& key) { return top.Require(key).Number(); };
  auto fail = [&](const std::string& key, const std::string& detail) { top.Fail(key, detail); };
  spec.frames = top.Require("frames").Int(1, 10000000);
  spec.fps = number("fps");
  if (!(spec.fps > 0)) fail("fps", "must be > 0");
  if (const auto e = top.Get("start_time")) {
    if (!e->node.IsScalar()) e->Fail("must be an ISO 8601 string");
    spec.start_time = e->node.Scalar();
  }
  if (const auto e = top.Get("render_seed")) spec.common_render_seed = e->Enum({"per_frame", "common"}) == "common";
  if (const auto e = top.Get("present_frames")) {
    const std::array<double, 2> p = e->Pair();
    if (p[0] != std::floor(p[0]) || p[1] != std::floor(p[1]) || p[0] < 0 || p[1] < p[0] || p[1] >= spec.frames)
      e->Fail("must be [first, last], integers with 0 <= first <= last < frames");
    spec.present_first = static_cast<int>(p[0]);
    spec.present_last = static_cast<int>(p[1]);
  }
  switch (spec.kind) {
    case SequenceKind::kDistantOccluder:
      spec.azimuth_start_deg = number("azimuth_start_deg");
      spec.azimuth_end_deg = number("azimuth_end_deg");
      spec.elevation_deg = top.Require("elevation_deg").Pair();
      if (!(spec.elevation_deg[0] >= -90 && spec.elevation_deg[0] < spec.elevation_deg[1] &&
            spec.elevation_deg[1] <= 90))
        fail("elevation_deg", "must be [lo, hi] with -90 <= lo < hi <= 90");
      spec.width_deg = number("width_deg");
      if (!(spec.width_deg > 0 && spec.width_deg <= 360)) fail("width_deg", "must be in (0, 360]");
      if (top.Has("transmission")) spec.transmission = number("transmission");
      if (!(spec.transmission >= 0 && spec.transmission <= 1)) fail("transmission", "must be in [0, 1]");
      break;
    case SequenceKind::kWalkingOccluder:
      spec.path_start = top.Require("path_start").Pair();
      spec.path_end = top.Require("path_end").Pair();
      if (top.Has("height_m")) spec.height_m = number("height_m");
      if (top.Has("radius_m")) spec.radius_m = number("radius_m");
      if (top.Has("albedo")) spec.albedo = number("albedo");
      if (top.Has("ground_z")) spec.ground_z = number("ground_z");
      if (!(spec.radius_m > 0)) fail("radius_m", "must be > 0");
      if (!(spec.height_m > 2 * spec.radius_m)) fail("height_m", "must exceed twice radius_m");
      if (!(spec.albedo >= 0 && spec.albedo <= 1)) fail("albedo", "must be in [0, 1]");
      break;
    case SequenceKind::kDrift:
      spec.amplitude = number("amplitude");
      spec.period_s = number("period_s");
      if (!(std::fabs(spec.amplitude) < 1)) fail("amplitude", "must be in (-1, 1) so the scale stays positive");
      if (!(spec.period_s > 0)) fail("period_s", "must be > 0");
      break;
    case SequenceKind::kJump:
      spec.frame_index = top.Require("frame_index").Int(0, spec.frames - 1);
      spec.factor = number("factor");
      if (!(spec.factor >= 0)) fail("factor", "must be >= 0");
      break;
    case SequenceKind::kNearObject: {
      spec.box_center = top.Require("box_center").Pair();
      const YamlValue size = top.Require("box_size_m");
      if (!size.node.IsSequence() || size.node.size() != 3) size.Fail("must be [x, y, z] metres");
      for (int k = 0; k < 3; ++k) {
        spec.box_size[k] = size.node[k].as<double>();
        if (!(spec.box_size[k] > 0 && spec.box_size[k] <= 100)) size.Fail("each size must be in (0, 100] metres");
      }
      if (top.Has("albedo")) spec.albedo = number("albedo");
      if (top.Has("ground_z")) spec.ground_z = number("ground_z");
      if (!(spec.albedo >= 0 && spec.albedo <= 1)) fail("albedo", "must be in [0, 1]");
      for (double c : spec.box_center)
        if (!(std::fabs(c) <= 1e4)) fail("box_center", "must be finite metres within 1e4 of the origin");
      break;
    }
    case SequenceKind::kStatic:
      break;
  }
  return spec;
}

// An axis-aligned box standing on z = ground_z, outward-facing triangles.
Mesh MakeBox(const std::array<double, 2>& center, double ground_z, const std::array<double, 3>& size,
             const Albedo& albedo, const std::string& name) {
  Mesh mesh;
  mesh.name = name;
  mesh.albedo = albedo;
  const double x0 = center[0] - size[0] / 2, x1 = center[0] + size[0] / 2;
  const double y0 = center[1] - size[1] / 2, y1 = center[1] + size[1] / 2;
  const double z0 = ground_z, z1 = ground_z + size[2];
  for (int k = 0; k < 8; ++k)  // bit 0: x, bit 1: y, bit 2: z
    mesh.positions.push_back(Eigen::Vector3f(k & 1 ? x1 : x0, k & 2 ? y1 : y0, k & 4 ? z1 : z0));
  // Each face as a quad (a, b, c, d) counter-clockwise seen from outside.
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    mesh.triangles.push_back({f[0], f[1], f[2]});
    mesh.triangles.push_back({f[0], f[2], f[3]});
  }
  return mesh;
}

// The near object of frame i: a box added to the frame's scene, its truth
// (with how many of its corners the camera sees), and its description.
std::string PlaceNearObject(const SequenceSpec& spec, const Scene& scene, Scene* frame_scene, YAML::Emitter& truth) {
  Albedo albedo;
  albedo.constant = Eigen::Vector3f::Constant(static_cast<float>(spec.albedo));
  Mesh box = MakeBox(spec.box_center, spec.ground_z, spec.box_size, albedo, "near_box");
  int visible = 0;
  for (const Eigen::Vector3f& p : box.positions) {
    double u, v;
    if (scene.camera.Project(p.cast<double>(), &u, &v) && u >= -0.5 && v >= -0.5 &&
        u <= scene.camera.width - 0.5 && v <= scene.camera.height - 0.5)
      ++visible;
  }
  frame_scene->surfaces.push_back(std::move(box));
  truth << YAML::Key << "occluder" << YAML::Value << YAML::BeginMap << YAML::Key << "kind" << YAML::Value << "box"
        << YAML::Key << "center_m" << YAML::Value << YAML::Flow << YAML::BeginSeq << spec.box_center[0]
        << spec.box_center[1] << spec.ground_z << YAML::EndSeq << YAML::Key << "size_m" << YAML::Value << YAML::Flow
        << YAML::BeginSeq << spec.box_size[0] << spec.box_size[1] << spec.box_size[2] << YAML::EndSeq << YAML::Key
        << "visible_corners" << YAML::Value << visible << YAML::Key << "in_view" << YAML::Value << (visible > 0)
        << YAML::EndMap;
  return fmt::format("near box at ({}, {}) m, {} x {} x {} m, {} of 8 corners in view", spec.box_center[0],
                     spec.box_center[1], spec.box_size[0], spec.box_size[1], spec.box_size[2], visible);
}

// The distant occluder of frame i: darkens the HDRI, writes its truth and
// returns its one-line description.
std::string PlaceDistantOccluder(const SequenceSpec& spec, int i, double rotate_deg, EnvImage* hdri_image,
                                 YAML::Emitter& truth) {
  EnvImage& hdri = *hdri_image;
  double az = spec.azimuth_start_deg + (spec.azimuth_end_deg - spec.azimuth_start_deg) * spec.Progress(i);
  az = std::fmod(az, 360.0);
  if (az < 0) az += 360.0;
  const double lo = spec.elevation_deg[0] * kPi / 180, hi = spec.elevation_deg[1] * kPi / 180;
  const double half = spec.width_deg / 2;
  const long covered = DarkenHdri(&hdri, rotate_deg, spec.transmission, [&](double azimuth, double elevation) {
    return elevation >= lo && elevation <= hi && std::fabs(WrapDeg(azimuth * 180 / kPi - az)) <= half;
  });
  truth << YAML::Key << "occluder" << YAML::Value << YAML::BeginMap << YAML::Key << "kind" << YAML::Value
        << "distant" << YAML::Key << "azimuth_deg" << YAML::Value << az << YAML::Key << "elevation_deg"
        << YAML::Value << YAML::Flow << YAML::BeginSeq << spec.elevation_deg[0] << spec.elevation_deg[1]
        << YAML::EndSeq << YAML::Key << "elevation_centre_deg" << YAML::Value
        << (spec.elevation_deg[0] + spec.elevation_deg[1]) / 2 << YAML::Key << "width_deg" << YAML::Value
        << spec.width_deg << YAML::Key << "height_deg" << YAML::Value
        << spec.elevation_deg[1] - spec.elevation_deg[0] << YAML::Key << "transmission" << YAML::Value
        << spec.transmission << YAML::Key << "hdri_pixels" << YAML::Value << covered << YAML::EndMap;
  return fmt::format("distant: azimuth {:.2f} deg, elevation [{}, {}] deg, width {} deg, transmission {}",
                     az, spec.elevation_deg[0], spec.elevation_deg[1], spec.width_deg, spec.transmission);
}

// The walking occluder of frame i: a capsule added to the frame's scene (a
// warning if the camera sees it or it is outside 2-5 m), its truth, and its
// one-line description.
std::string PlaceWalkingOccluder(const SequenceSpec& spec, int i, const Scene& scene, Scene* frame_scene,
                                 YAML::Emitter& truth) {
  const double f = spec.Progress(i);
  const double x = spec.path_start[0] + (spec.path_end[0] - spec.path_start[0]) * f;
  const double y = spec.path_start[1] + (spec.path_end[1] - spec.path_start[1]) * f;
  Albedo albedo;
  albedo.constant = Eigen::Vector3f::Constant(static_cast<float>(spec.albedo));
  Mesh capsule = MakeCapsule(x, y, spec.ground_z, spec.height_m, spec.radius_m, albedo);
  capsule.observed = true;
  // Is it in the camera's view (it should not be)?
  int visible = 0;
  for (const Eigen::Vector3f& p : capsule.positions) {
    double u, v;
    if (scene.camera.Project(p.cast<double>(), &u, &v) && u >= -0.5 && v >= -0.5 &&
        u <= scene.camera.width - 0.5 && v <= scene.camera.height - 0.5)
      ++visible;
  }
  if (visible > 0) Log()->warn("frame {}: the walking occluder is in the camera's view ({} vertices)", i, visible);
  frame_scene->surfaces.push_back(std::move(capsule));
  const double rho = std::hypot(x, y);
  if (rho < 2 || rho > 5)
    Log()->warn("frame {}: the walking occluder is {:.2f} m from the object (2-5 m intended)", i, rho);
  const double cz = spec.ground_z + spec.height_m / 2;
  double az = std::atan2(y, x) * 180 / kPi;
  if (az < 0) az += 360;
  const double el = std::atan2(cz, rho) * 180 / kPi;
  const double width = 2 * std::asin(std::min(1.0, spec.radius_m / std::max(rho, 1e-9))) * 180 / kPi;
  const double height =
      (std::atan2(spec.ground_z + spec.height_m, rho) - std::atan2(spec.ground_z, rho)) * 180 / kPi;
  truth << YAML::Key << "occluder" << YAML::Value << YAML::BeginMap << YAML::Key << "kind" << YAML::Value
        << "capsule" << YAML::Key << "position_m" << YAML::Value << YAML::Flow << YAML::BeginSeq << x << y
        << spec.ground_z << YAML::EndSeq << YAML::Key << "height_m" << YAML::Value << spec.height_m << YAML::Key
        << "radius_m" << YAML::Value << spec.radius_m << YAML::Key << "distance_m" << YAML::Value
        << std::sqrt(rho * rho + cz * cz) << YAML::Key << "azimuth_deg" << YAML::Value << az << YAML::Key
        << "elevation_deg" << YAML::Value << el << YAML::Key << "width_deg" << YAML::Value << width << YAML::Key
        << "height_deg" << YAML::Value << height << YAML::Key << "in_view" << YAML::Value << (visible > 0)
        << YAML::EndMap;
  return fmt::format("capsule at ({:.3f}, {:.3f}) m: azimuth {:.2f} deg, elevation {:.2f} deg", x, y,
                     az, el);
}

// recording.yaml of a rendered sequence: its frames, the scene (relative
// when the two share a top folder), the ground truth and how it was made.
void WriteSequenceRecording(const SequenceRunSettings& o, const SequenceSpec& spec, const Scene& scene,
                            const EnvImage& base, const std::string& frame_pattern, bool has_diff) {
  const fs::path dir(o.output_dir);
  const int env_h = scene.model.env_height, env_w = scene.model.env_width;
  RecordingInfo info;
  info.fps = spec.fps;
  info.start_time = spec.start_time;
  info.frame_pattern = frame_pattern;
  info.frame_count = spec.frames;
  info.encoding = o.sensor.bits == 0 ? Encoding::kLinear : (o.sensor.srgb ? Encoding::kSrgb : Encoding::kLinear);
  info.bit_depth = o.sensor.bits == 0 ? 32 : o.sensor.bits;
  std::error_code ec;
  const fs::path scene_abs = fs::absolute(o.scene);
  const fs::path dir_abs = fs::absolute(dir).lexically_normal();
  const fs::path scene_rel = fs::relative(scene_abs, dir_abs, ec);
  // Relative when the two share more than the root (a recording moved with its scene tree stays valid).
  const bool share_top = std::next(scene_abs.lexically_normal().begin()) != scene_abs.lexically_normal().end() &&
                         std::next(dir_abs.begin()) != dir_abs.end() &&
                         *std::next(scene_abs.lexically_normal().begin()) == *std::next(dir_abs.begin());
  info.scene = (ec || scene_rel.empty() || !share_top) ? scene_abs.lexically_normal().string() : scene_rel.string();
  info.ground_truth.per_frame = "truth/frame_%05d.yaml";
  if (has_diff) info.ground_truth.diff_pattern = "truth/diff_%05d.exr";
  YAML::Node generator;
  generator["tool"] = "umbra render --sequence";
  generator["command"] = fmt::format(
      "umbra render {} --env {} --sequence {} -o {}{} --spp {} --max-bounces {} --seed {}{}{} --exposure {} "
      "--photons-per-unit {} --read-noise {} --vignetting {}{}",
      o.scene, o.env, o.spec, o.output_dir, o.linear ? " --linear" : "", o.render.samples_per_pixel,
      o.render.max_bounces, o.render.seed, o.width > 0 ? fmt::format(" --width {}", o.width) : "",
      o.rotate_deg != 0 ? fmt::format(" --rotate {}", o.rotate_deg) : "", o.sensor.exposure, o.sensor.photons_per_unit,
      o.sensor.read_noise, o.sensor.vignetting, o.linear ? "" : fmt::format(" --bits {}", o.sensor.bits));
  if (o.sensor.prnu > 0 || o.sensor.hot_pixels > 0)
    generator["command"] = generator["command"].as<std::string>() +
                           fmt::format(" --prnu {} --hot-pixels {} --hot-pixel-level {} --pattern-seed {}",
                                       o.sensor.prnu, o.sensor.hot_pixels, o.sensor.hot_pixel_level,
                                       o.sensor.pattern_seed);
  if (o.sensor.flicker_depth > 0)
    generator["command"] = generator["command"].as<std::string>() +
                           fmt::format(" --flicker-depth {} --flicker-hz {} --exposure-time {}",
                                       o.sensor.flicker_depth, o.sensor.flicker_hz, o.sensor.exposure_time_s);
  generator["env"] = o.env;  // as given (relative to where the command ran), never a machine-specific path
  generator["env_size"] = fmt::format("{}x{}", base.height, base.width);
  generator["rotation_deg"] = o.rotate_deg;
  generator["samples_per_pixel"] = o.render.samples_per_pixel;
  generator["max_bounces"] = o.render.max_bounces;
  generator["rr_start"] = o.render.rr_start;
  generator["base_seed"] = o.render.seed;
  generator["exposure"] = o.sensor.exposure;
  generator["photons_per_unit"] = o.sensor.photons_per_unit;
  generator["read_noise"] = o.sensor.read_noise;
  generator["vignetting"] = o.sensor.vignetting;
  generator["saturation"] = o.sensor.saturation;
  if (o.sensor.prnu > 0 || o.sensor.hot_pixels > 0) {
    generator["prnu"] = o.sensor.prnu;
    generator["hot_pixels"] = o.sensor.hot_pixels;
    generator["hot_pixel_level"] = o.sensor.hot_pixel_level;
    generator["pattern_seed"] = o.sensor.pattern_seed;
  }
  if (o.sensor.flicker_depth > 0) {
    generator["flicker_depth"] = o.sensor.flicker_depth;
    generator["flicker_hz"] = o.sensor.flicker_hz;
    generator["exposure_time_s"] = o.sensor.exposure_time_s;
  }
  generator["bits"] = o.sensor.bits;
  generator["scene_hash"] = scene.hash;
  generator["truth_env_resolution"] = fmt::format("{}x{}", env_h, env_w);
  generator["spec_file"] = o.spec;
  generator["spec"] = YAML::Load(spec.text);
  YAML::Emitter g;
  g.SetDoublePrecision(12);
  g << generator;
  info.generator_yaml = g.c_str();
  WriteRecordingYaml((dir / "recording.yaml").string(), info);
}

int RunSequence(const SequenceRunSettings& in) {
  SequenceRunSettings o = in;
  if (o.linear) {
    if (o.bits_given) throw std::invalid_argument("--bits applies to PNG frames; --linear frames are float EXR");
    o.sensor.bits = 0;
  }
  CheckRenderSettings(o.render, o.sensor, o.rotate_deg);
  const SequenceSpec spec = LoadSequenceSpec(o.spec);
  Scene loaded = LoadScene(o.scene);
  UseScaledCamera(o.width, o.scene, &loaded);
  const Scene scene = std::move(loaded);
  UseSceneEncoding(scene, o.scene, &o.sensor);
  HdriClampCounts clamp;
  const EnvImage base = ReadHdriClamped(o.env, &clamp);
  const int env_h = scene.model.env_height, env_w = scene.model.env_width;
  const EnvImage reference = ResampleEquirect(base, env_h, env_w, o.rotate_deg);

  const fs::path dir(o.output_dir);
  fs::create_directories(dir / "truth");
  const std::string ext = o.sensor.bits == 0 ? ".exr" : ".png";
  const std::string frame_pattern = "frame_%05d" + ext;
  // A scene object has no differential environment map.
  const bool has_diff = spec.kind != SequenceKind::kWalkingOccluder && spec.kind != SequenceKind::kNearObject;

  static const char* kKindNames[] = {"distant_occluder", "walking_occluder", "drift", "jump", "static", "near_object"};
  const std::string kind_name = kKindNames[static_cast<int>(spec.kind)];
  Log()->info("sequence '{}': {} frames of kind {} at {} fps under '{}' into '{}' ({} spp, base seed {})", o.spec,
              spec.frames, kind_name, spec.fps, o.env, o.output_dir, o.render.samples_per_pixel, o.render.seed);
  const auto started = std::chrono::steady_clock::now();
  RenderedFrame previous;
  std::string previous_occluder;
  double previous_scale = 0;
  for (int i = 0; i < spec.frames; ++i) {
    const double t = i / spec.fps;
    const double scale = spec.GlobalScale(i);
    EnvImage hdri = base;
    if (scale != 1.0)
      for (float& v : hdri.data) v *= static_cast<float>(scale);
    Scene frame_scene = scene;
    YAML::Emitter truth;
    truth.SetDoublePrecision(12);
    truth << YAML::BeginMap << YAML::Key << "frame" << YAML::Value << i << YAML::Key << "time_s" << YAML::Value << t
          << YAML::Key << "kind" << YAML::Value << kind_name << YAML::Key << "global_scale" << YAML::Value << scale;
    std::string occluder_text = "none";
    if (spec.kind == SequenceKind::kDistantOccluder && spec.Present(i)) {
      occluder_text = PlaceDistantOccluder(spec, i, o.rotate_deg, &hdri, truth);
    } else if (spec.kind == SequenceKind::kWalkingOccluder && spec.Present(i)) {
      occluder_text = PlaceWalkingOccluder(spec, i, scene, &frame_scene, truth);
    } else if (spec.kind == SequenceKind::kNearObject && spec.Present(i)) {
      occluder_text = PlaceNearObject(spec, scene, &frame_scene, truth);
    } else {
      truth << YAML::Key << "occluder" << YAML::Value << YAML::Null;
    }

    RenderOptions render = o.render;
    const std::uint64_t frame_seed = o.render.seed + static_cast<std::uint64_t>(i);
    render.seed = spec.common_render_seed ? o.render.seed : frame_seed;
    SensorOptions sensor = o.sensor;
    sensor.seed = frame_seed;  // sensor noise is always independent per frame
    sensor.time_s = t;         // the flicker's phase
    // With common random numbers a frame whose light and scene are those of
    // the one before renders to the same image: only the sensor runs again.
    const bool unchanged = spec.common_render_seed && occluder_text == previous_occluder && scale == previous_scale &&
                           previous.frame.size() > 0;
    if (!unchanged) {
      const EnvironmentLight env(hdri.height, hdri.width, hdri.channels, hdri.data, o.rotate_deg);
      previous = RenderSensorFrame(frame_scene, env, render, sensor, {});
    } else {
      previous.frame = ApplySensorFor(frame_scene, previous.linear, sensor);
    }
    previous_occluder = occluder_text;
    previous_scale = scale;
    const RenderedFrame& rendered = previous;
    FrameSettings settings = BasicFrameSettings(scene, o.scene, o.env, base, clamp.negatives + clamp.non_finite,
                                                o.rotate_deg, occluder_text, render, sensor, rendered.stats);
    settings.push_back({"frame_index", std::to_string(i)});
    settings.push_back({"time_s", fmt::format("{}", t)});
    settings.push_back({"global_scale", fmt::format("{}", scale)});
    const std::string frame_name = FormatFramePattern(frame_pattern, i);
    WriteRenderedFrame((dir / frame_name).string(), rendered.frame, scene.camera, sensor.bits, settings, false);

    if (has_diff) {
      const std::string diff_name = FormatFramePattern("truth/diff_%05d.exr", i);
      EnvImage diff = ResampleEquirect(hdri, env_h, env_w, o.rotate_deg);
      for (std::size_t k = 0; k < diff.data.size(); ++k) diff.data[k] -= reference.data[k];
      WriteEnvExr((dir / diff_name).string(), diff,
                  {{"kind", "true differential map"},
                   {"conventions_version", std::to_string(kConventionsVersion)},
                   {"frame_index", std::to_string(i)},
                   {"units", "HDRI radiance (times the exposure " + fmt::format("{}", o.sensor.exposure) +
                                 " = image-value units)"},
                   {"reference", "the unmodified HDRI " + o.env + " (scale 1, no occluder)"}});
      truth << YAML::Key << "diff" << YAML::Value << fs::path(diff_name).filename().string();
    }
    truth << YAML::Key << "seed" << YAML::Value << render.seed << YAML::Key << "sensor_seed" << YAML::Value
          << sensor.seed << YAML::EndMap;
    const std::string truth_text = std::string(truth.c_str()) + "\n";
    WriteFileAtomically((dir / FormatFramePattern("truth/frame_%05d.yaml", i)).string(), truth_text.data(),
                        truth_text.size());
    if (unchanged)
      Log()->info("frame {}/{} (t = {:.3f} s, {}): the render of the frame before, a new sensor pass, {}", i + 1,
                  spec.frames, t, frame_name, occluder_text);
    else
      Log()->info("frame {}/{} (t = {:.3f} s, {}): rendered in {:.2f} s, {}", i + 1, spec.frames, t, frame_name,
                  rendered.stats.seconds, occluder_text);
  }

  WriteSequenceRecording(o, spec, scene, base, frame_pattern, has_diff);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  std::printf("wrote %s: %d frames (%s), recording.yaml and truth/ in %.2f s (%.2f s per frame)\n",
              o.output_dir.c_str(), spec.frames, frame_pattern.c_str(), seconds, seconds / spec.frames);
  return 0;
}

}  // namespace umbra
