#include "cli/setup_commands.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>

#include <CLI/CLI.hpp>
#include <Eigen/Geometry>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "estimator/conventions.h"
#include "io/atomic_file.h"
#include "io/image_codec.h"
#include "io/calibration.h"
#include "io/scene_file.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<spdlog::logger> Log() {
  auto log = spdlog::get("cli");
  return log ? log : spdlog::default_logger();
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string SiblingPath(const std::string& path, const std::string& suffix) {
  fs::path p(path);
  return (p.parent_path() / (p.stem().string() + suffix)).string();
}

ChessboardSpec SpecFrom(const CalibrateCliOptions& o, bool squares_allowed) {
  ChessboardSpec spec;
  if (!o.squares.empty()) {
    if (!squares_allowed) throw std::invalid_argument("--squares applies to --make-pattern; calibrate takes --pattern");
    const auto s = ParseGridSize(o.squares, "--squares");
    spec.cols = s[0] - 1;
    spec.rows = s[1] - 1;
  } else {
    const auto p = ParseGridSize(o.pattern, "--pattern");
    spec.cols = p[0];
    spec.rows = p[1];
  }
  spec.square_m = o.square_mm / 1000.0;
  if (const auto errors = spec.Check(); !errors.empty()) {
    std::string all;
    for (const std::string& e : errors) all += (all.empty() ? "" : "; ") + e;
    throw std::invalid_argument(all);
  }
  return spec;
}

int MakePattern(const CalibrateCliOptions& o) {
  if (!o.images.empty() || !o.ground.empty() || !o.output.empty())
    throw std::invalid_argument("--make-pattern only writes the pattern: calibrate in a second run");
  const ChessboardSpec spec = SpecFrom(o, true);
  const double margin_m = o.margin_mm >= 0 ? o.margin_mm / 1000.0 : spec.square_m / 2;
  const std::string ext = Lower(fs::path(o.make_pattern).extension().string());
  const double width_mm = ((spec.cols + 1) * spec.square_m + 2 * margin_m) * 1000;
  const double height_mm = ((spec.rows + 1) * spec.square_m + 2 * margin_m) * 1000;
  if (ext == ".pdf") {
    WritePatternPdf(o.make_pattern, spec, margin_m);
    std::printf("wrote %s: %s, one vector page of %.1f x %.1f mm (%.1f mm white margin)\n", o.make_pattern.c_str(),
                spec.Describe().c_str(), width_mm, height_mm, margin_m * 1000);
  } else if (ext == ".png") {
    const PatternImage p = MakeChessboardImage(spec, o.dpi, margin_m);
    WritePatternPng(o.make_pattern, p);
    std::printf("wrote %s: %s, %dx%d px at %.2f dpi (%d px per square; resolution stored in the PNG) = %.1f x %.1f "
                "mm (%.1f mm white margin)\n",
                o.make_pattern.c_str(), spec.Describe().c_str(), p.image.cols, p.image.rows,
                0.0254 / p.metres_per_px, p.px_per_square, p.width_m() * 1000, p.height_m() * 1000,
                p.margin_px * p.metres_per_px * 1000);
  } else {
    throw std::invalid_argument("--make-pattern: '" + o.make_pattern + "' must end in .png or .pdf");
  }
  std::printf("  print at 100%% (\"actual size\", no fit-to-page), measure one square and pass it as --square-mm;\n"
              "  calibrate with --pattern %dx%d. Pattern frame: origin at the bottom-left inner corner of the print,\n"
              "  X to the right along the %d-corner side, Y up (away from you), Z out of the paper.\n",
              spec.cols, spec.rows, spec.cols);
  return 0;
}

}  // namespace

int RunCalibrate(const CalibrateCliOptions& o) {
  if (!o.make_pattern.empty()) return MakePattern(o);
  if (o.ground.empty())
    throw std::invalid_argument("--ground IMAGE is required: a view of the pattern lying flat on the ground");
  if (o.output.empty()) throw std::invalid_argument("-o camera.yaml is required");
  if (o.scene.empty() != o.scene_out.empty())
    throw std::invalid_argument("--scene and --scene-out go together (a copy of SCENE with the new camera)");
  CalibrationOptions options;
  options.pattern = SpecFrom(o, false);
  options.distortion_coefficients = o.distortion;
  if (!o.placement.empty()) {
    if (o.placement.size() != 3 && o.placement.size() != 4)
      throw std::invalid_argument("--placement takes X,Y,YAW_DEG or X,Y,YAW_DEG,Z (metres, degrees)");
    options.placement.x = o.placement[0];
    options.placement.y = o.placement[1];
    options.placement.yaw_deg = o.placement[2];
    if (o.placement.size() == 4) options.placement.z = o.placement[3];
  }
  const bool known_k = o.fx > 0 || o.fy > 0 || o.cx >= 0 || o.cy >= 0 || !o.dist.empty();
  if (known_k && !o.intrinsics_from.empty())
    throw std::invalid_argument("give either --intrinsics-from FILE or --fx/--fy/--cx/--cy, not both");
  if (!o.intrinsics_from.empty()) {
    options.known_intrinsics = ReadCameraIntrinsics(o.intrinsics_from);
  } else if (known_k) {
    if (!(o.fx > 0 && o.fy > 0 && o.cx >= 0 && o.cy >= 0))
      throw std::invalid_argument("known intrinsics need all of --fx, --fy, --cx and --cy (native pixels)");
    if (!fs::is_regular_file(o.ground)) throw std::runtime_error(o.ground + ": no such file");
    const cv::Mat ground = DecodeImageFile(o.ground, ImageColour::kUnchanged, "ground image");
    CameraModel k;
    k.width = ground.cols;
    k.height = ground.rows;
    k.fx = o.fx;
    k.fy = o.fy;
    k.cx = o.cx;
    k.cy = o.cy;
    k.distortion = o.dist;
    options.known_intrinsics = k;
  }
  if (options.known_intrinsics && !o.images.empty())
    throw std::invalid_argument(fmt::format(
        "known intrinsics are given, so the {} calibration image(s) would not be used: leave them out (only --ground "
        "is needed)",
        o.images.size()));
  if (!options.known_intrinsics && o.images.empty())
    throw std::invalid_argument(
        "no calibration images: give several views of the pattern (10 to 20, tilted in different directions), or "
        "known intrinsics with --intrinsics-from / --fx --fy --cx --cy");

  const CalibrationResult r = CalibrateFromImages(o.images, o.ground, options);
  const CameraModel& c = r.camera;
  std::printf("pattern %s; %s\n", options.pattern.Describe().c_str(),
              r.intrinsics_estimated ? fmt::format("{} views (ground image included)", r.views).c_str()
                                     : "known intrinsics");
  auto sd = [&](size_t k) {
    return k < r.intrinsics_stddev.size() ? fmt::format(" +- {:.3g}", r.intrinsics_stddev[k]) : std::string();
  };
  std::printf("intrinsics (%dx%d): fx %.3f%s, fy %.3f%s, cx %.3f%s, cy %.3f%s\n", c.width, c.height, c.fx,
              sd(0).c_str(), c.fy, sd(1).c_str(), c.cx, sd(2).c_str(), c.cy, sd(3).c_str());
  if (!c.distortion.empty()) {
    std::string d;
    for (size_t k = 0; k < c.distortion.size(); ++k) d += fmt::format("{}{:.6g}{}", k ? ", " : "", c.distortion[k], sd(4 + k));
    std::printf("distortion (k1 k2 p1 p2 [k3 ...]): %s\n", d.c_str());
  } else {
    std::printf("distortion: none\n");
  }
  if (r.intrinsics_estimated) std::printf("RMS reprojection error %.4f px over %d views\n", r.rms_px, r.views);
  for (const ImageError& e : r.per_image)
    std::printf("  %-40s RMS %.4f px, max %.4f px%s\n", e.source.c_str(), e.rms_px, e.max_px,
                e.source == r.ground.source ? "  (ground)" : "");
  const Eigen::Vector3d centre = c.CenterInWorld();
  const Eigen::Vector3d axis = c.camera_from_world_rotation.transpose() * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d origin = options.placement.ToWorld(Eigen::Vector3d::Zero());
  std::printf("pose from %s (pattern origin at world (%.4f, %.4f, %.4f) m, yaw %.2f deg): RMS %.4f px, max %.4f px\n",
              o.ground.c_str(), origin.x(), origin.y(), origin.z(), options.placement.yaw_deg, r.ground.rms_px,
              r.ground.max_px);
  std::printf("  camera centre (%.4f, %.4f, %.4f) m, %.4f m from the pattern origin, looking %.1f deg below the "
              "horizon towards azimuth %.1f deg\n",
              centre.x(), centre.y(), centre.z(), (centre - origin).norm(), std::asin(-axis.z()) * 180 / kPi,
              std::atan2(axis.y(), axis.x()) * 180 / kPi);
  for (const std::string& w : r.warnings) Log()->warn("{}", w);

  std::vector<std::string> comment = {
      fmt::format("umbra calibrate: pattern {}", options.pattern.Describe()),
      r.intrinsics_estimated ? fmt::format("intrinsics from {} views, RMS reprojection error {:.4f} px", r.views, r.rms_px)
                             : std::string("known intrinsics") +
                                   (o.intrinsics_from.empty() ? "" : " from " + o.intrinsics_from),
      fmt::format("pose from {} (pattern origin at ({}, {}, {}) m, yaw {} deg), RMS {:.4f} px", o.ground,
                  origin.x(), origin.y(), origin.z(), options.placement.yaw_deg, r.ground.rms_px)};
  const std::string yaml = CameraYaml(c, comment);
  WriteFileAtomically(o.output, yaml.data(), yaml.size());
  const std::string overlay = o.overlay.empty() ? SiblingPath(o.output, "_ground.png") : o.overlay;
  WriteCalibrationOverlay(overlay, o.ground, r, options.pattern, options.placement);
  std::printf("wrote %s (the camera: block of a scene file) and %s (green: detected, red: reprojected corners)\n",
              o.output.c_str(), overlay.c_str());
  if (!o.scene.empty()) {
    WriteSceneWithCamera(o.scene, o.scene_out, c, comment);
    LoadScene(o.scene_out);  // the copy must load
    std::printf("wrote %s: %s with this camera\n", o.scene_out.c_str(), o.scene.c_str());
  }
  return 0;
}

int RunAlign(const AlignCliOptions& o) {
  if (o.output.empty()) throw std::invalid_argument("-o SCENE_OUT.yaml is required");
  const Scene scene = LoadScene(o.scene);
  if (!fs::exists(o.frame)) throw std::runtime_error(o.frame + ": no such file");
  const cv::Mat frame = DecodeImageFile(o.frame, ImageColour::kUnchanged, "frame");
  AlignOptions options;
  options.object = o.object;
  options.fit_scale = o.fit_scale;
  options.search_m = o.search_cm / 100.0;
  options.search_deg = o.search_deg;
  AlignResult r;
  try {
    r = AlignObject(scene, frame, options);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(o.frame + ": " + e.what());
  }
  const std::string name = scene.surfaces[r.object].name;
  const Eigen::Vector3d& p = r.pivot_in_world;
  std::printf("aligned '%s' to %s: moved dx %+.2f mm, dy %+.2f mm, rotated %+.3f deg about +Z%s\n", name.c_str(),
              o.frame.c_str(), r.delta.dx * 1000, r.delta.dy * 1000, r.delta.theta_deg,
              o.fit_scale ? fmt::format(", scaled by {:.5f}", r.delta.scale).c_str() : "");
  std::printf("  about its base centre (%.4f, %.4f, %.4f) m in the scene's placement\n", p.x(), p.y(), p.z());
  std::printf("  contrast across the silhouette: %.4f -> %.4f (grey levels)\n", r.contrast_before, r.contrast_after);
  std::printf("  residual: contour to the nearest frame edge mean %.2f px, 90%% within %.2f px (%d contour pixels)\n",
              r.residual_mean_px, r.residual_p90_px, r.contour_pixels);
  std::printf("  %d silhouettes ray cast in %.1f s\n", r.evaluations, r.seconds);
  if (std::abs(r.delta.dx) >= options.search_m || std::abs(r.delta.dy) >= options.search_m ||
      std::abs(r.delta.theta_deg) >= options.search_deg)
    Log()->warn("the correction reaches the edge of the search range (+-{} cm, +-{} deg): the scene's placement may "
                "be further off; fix it roughly by hand or widen --search-cm / --search-deg",
                o.search_cm, o.search_deg);
  if (r.residual_mean_px > 1.5)
    Log()->warn("the aligned silhouette does not sit on the frame's edges (mean {:.2f} px): check the overlay",
                r.residual_mean_px);
  WriteAlignedScene(o.scene, o.output, name, r.delta, r.pivot_in_world);
  LoadScene(o.output);  // the copy must load
  const std::string overlay = o.overlay.empty() ? SiblingPath(o.output, "_align.png") : o.overlay;
  WriteAlignOverlay(overlay, frame, r);
  std::printf("wrote %s (placement of '%s' corrected) and %s (red: before, green: after)\n", o.output.c_str(),
              name.c_str(), overlay.c_str());
  return 0;
}

void AddCalibrateCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<CalibrateCliOptions>();
  auto* c = app.add_subcommand(
      "calibrate", "camera intrinsics from chessboard views and its pose from the pattern on the ground "
                   "(or --make-pattern to print the pattern)");
  c->add_option("images", o->images, "views of the pattern for the intrinsics (10-20, tilted in different directions)");
  c->add_option("--make-pattern", o->make_pattern, "write the printable pattern (.png or vector .pdf) and stop");
  c->add_option("--pattern", o->pattern, "inner corners COLSxROWS (one odd, one even)")->capture_default_str();
  c->add_option("--squares", o->squares, "with --make-pattern: squares COLSxROWS instead (inner corners + 1)");
  c->add_option("--square-mm", o->square_mm, "side of one square in mm (measure the print)")->capture_default_str()
      ->check(CLI::PositiveNumber);
  c->add_option("--dpi", o->dpi, "--make-pattern PNG resolution")->capture_default_str()->check(CLI::PositiveNumber);
  c->add_option("--margin-mm", o->margin_mm, "--make-pattern white margin (default: half a square)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--ground", o->ground, "image of the pattern lying flat on the ground, camera in its final place");
  c->add_option("--placement", o->placement, "X,Y,YAW_DEG[,Z]: the pattern origin in the world (metres) and the "
                                              "angle of its X axis from world +X towards +Y (default 0,0,0)")
      ->delimiter(',')
      ->allow_extra_args(false);
  c->add_option("--distortion", o->distortion, "distortion coefficients to estimate: 0, 4, 5 or 8")->capture_default_str()
      ->check(CLI::IsMember({0, 4, 5, 8}));
  c->add_option("--intrinsics-from", o->intrinsics_from, "known intrinsics: a camera.yaml or scene file")
      ->check(CLI::ExistingFile);
  c->add_option("--fx", o->fx, "known intrinsics: focal length x, pixels");
  c->add_option("--fy", o->fy, "known intrinsics: focal length y, pixels");
  c->add_option("--cx", o->cx, "known intrinsics: principal point x, pixels");
  c->add_option("--cy", o->cy, "known intrinsics: principal point y, pixels");
  c->add_option("--dist", o->dist, "known intrinsics: distortion k1,k2,p1,p2[,k3...]")
      ->delimiter(',')
      ->allow_extra_args(false);
  c->add_option("-o,--output", o->output, "camera.yaml to write (the camera: block of a scene file)");
  c->add_option("--overlay", o->overlay, "overlay PNG of the ground image (default: OUTPUT_ground.png)");
  c->add_option("--scene", o->scene, "also write a copy of this scene file with the new camera")->check(CLI::ExistingFile);
  c->add_option("--scene-out", o->scene_out, "where to write that copy");
  c->callback([o, &run] { run = [o] { return RunCalibrate(*o); }; });
}

void AddAlignCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<AlignCliOptions>();
  auto* a = app.add_subcommand("align", "refine an object's placement on the ground from its silhouette in a frame");
  a->add_option("scene", o->scene, "scene YAML file (calibrated camera, object roughly placed)")
      ->required()
      ->check(CLI::ExistingFile);
  a->add_option("frame", o->frame, "camera frame (PNG/JPEG) showing the object")->required()->check(CLI::ExistingFile);
  a->add_option("--object", o->object, "surface to move (default: the scene's only mesh)");
  a->add_flag("--scale", o->fit_scale, "also fit a uniform scale");
  a->add_option("--search-cm", o->search_cm, "coarse search half-width in X and Y, cm")->capture_default_str()->check(CLI::Range(0.5, 50.0));
  a->add_option("--search-deg", o->search_deg, "coarse search half-width in rotation, degrees")->capture_default_str()
      ->check(CLI::Range(0.0, 180.0));
  a->add_option("-o,--output", o->output, "scene file to write (a copy with the corrected placement)")->required();
  a->add_option("--overlay", o->overlay, "overlay PNG (default: OUTPUT_align.png)");
  a->callback([o, &run] { run = [o] { return RunAlign(*o); }; });
}

void AddSetupCommands(CLI::App& app, std::function<int()>& run) {
  AddCalibrateCommand(app, run);
  AddAlignCommand(app, run);
}

}  // namespace umbra
