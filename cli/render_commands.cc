#include "cli/render_commands.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "cli/command_support.h"
#include "cli/progress_printer.h"
#include "cli/render_frame.h"
#include "cli/sequence.h"
#include "daemon/logging.h"
#include "daemon/outputs.h"
#include "estimator/conventions.h"
#include "estimator/environment.h"
#include "estimator/metrics.h"
#include "estimator/path_tracer.h"
#include "estimator/regularizer.h"
#include "estimator/sensor.h"
#include "estimator/transport.h"
#include "io/assets.h"
#include "io/atomic_file.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/mesh_io.h"
#include "io/model_file.h"
#include "io/model_images.h"
#include "io/scene_file.h"

namespace umbra {
namespace {

using cli_internal::Log;
using cli_internal::PreviewPathFor;
namespace fs = std::filesystem;

// ----------------------------------------------------------------- synth
struct SynthOptions {
  std::string model, env, output, env_output, diff_output;
  double rotate_deg = 0;
  std::vector<double> occluder;  // azimuth, elevation, radius (degrees), remaining fraction
  double noise = 0;               // Gaussian sigma, relative to the mean kept-pixel value
  double exposure = 0;            // 0 = auto: the brightest kept pixel at 80% of full scale
  std::uint64_t seed = 1;
};

// y = A x: frames made with the model's own transport. Good for demos and
// sanity checks only: they share every modelling error with the solver.
int RunSynth(const SynthOptions& o) {
  const Model model = LoadModel(o.model);
  const Transport& t = model.transport;
  HdriStats stats;
  EnvImage env = LoadHdriAsEnv(o.env, t.grid.height, t.grid.width, o.rotate_deg, &stats);
  const EnvImage env_without_occluder = env;
  if (stats.negatives > 0)
    Log()->info("'{}': {} negative values clamped to 0 (min {:.4g})", o.env, stats.negatives, stats.min_value);
  if (!o.occluder.empty()) {
    if (o.occluder.size() != 4)
      throw std::invalid_argument("--occluder needs AZIMUTH,ELEVATION,RADIUS,TRANSMISSION (degrees, degrees, fraction)");
    const double az = o.occluder[0] * kPi / 180, el = o.occluder[1] * kPi / 180;
    const Eigen::Vector3d centre = AnglesToDirection(kPi / 2 - el, az);
    int covered = 0;
    for (int r = 0; r < t.grid.height; ++r)
      for (int c = 0; c < t.grid.width; ++c)
        if (AngleBetweenDeg(t.grid.CenterDirection(r, c), centre) <= o.occluder[2]) {
          for (int ch = 0; ch < env.channels; ++ch) env.at(r, c, ch) *= static_cast<float>(o.occluder[3]);
          ++covered;
        }
    Log()->info("occluder at azimuth {:.1f}, elevation {:.1f}, radius {:.1f} deg covers {} texels", o.occluder[0],
                o.occluder[1], o.occluder[2], covered);
  }
  Eigen::MatrixXd x = EnvImageToKept(t, env);
  if (model.input.mono) {
    Eigen::MatrixXd lum = kLuminanceR * x.col(0) + kLuminanceG * x.col(1) + kLuminanceB * x.col(2);
    x = lum;
  }
  Eigen::MatrixXf y(static_cast<Eigen::Index>(t.kept_pixels.size()), x.cols());
  for (Eigen::Index c = 0; c < x.cols(); ++c) {
    const Eigen::MatrixXf& A = t.A[t.channels == 1 ? 0 : c];
    y.col(c).noalias() = A * x.col(c).cast<float>();
  }
  // Auto exposure puts the brightest kept pixel at 80% of full scale; give
  // --exposure to keep a frame pair on the same scale.
  const float exposure =
      o.exposure > 0 ? static_cast<float>(o.exposure) : 0.8f / std::max(y.maxCoeff(), 1e-20f);
  y *= exposure;
  if (o.noise > 0) {
    std::mt19937_64 rng(o.seed);
    std::normal_distribution<float> gauss(0.f, static_cast<float>(o.noise * y.mean()));
    for (Eigen::Index i = 0; i < y.size(); ++i) y.data()[i] += gauss(rng);
  }
  const Eigen::MatrixXf full = ScatterKeptPixels(t, y);
  const std::string ext = fs::path(o.output).extension().string();
  if (ext == ".exr")
    WriteFrameExr(o.output, full, t.image_width, t.image_height, static_cast<int>(full.cols()));
  else
    WriteFramePng16(o.output, full.cwiseMax(0.f), t.image_width, t.image_height, static_cast<int>(full.cols()),
                    model.input.encoding, model.input.gamma);
  if (!o.env_output.empty()) {
    EnvImage used = KeptToEnvImage(t, x * exposure);
    WriteEnvExr(o.env_output, used, MapAttributes(model, "truth"));
    WriteEnvPreviewPng(PreviewPathFor(o.env_output), used, PreviewKind::kAbsolute);
  }
  if (!o.diff_output.empty()) {
    // The true differential map: with minus without the occluder, same exposure.
    Eigen::MatrixXd before = EnvImageToKept(t, env_without_occluder);
    if (model.input.mono) {
      Eigen::MatrixXd lum = kLuminanceR * before.col(0) + kLuminanceG * before.col(1) + kLuminanceB * before.col(2);
      before = lum;
    }
    EnvImage truth = KeptToEnvImage(t, (x - before) * exposure);
    WriteEnvExr(o.diff_output, truth, MapAttributes(model, "differential"));
    WriteEnvPreviewPng(PreviewPathFor(o.diff_output), truth, PreviewKind::kDifferential);
  }
  std::printf("wrote %s (y = A x from %s, exposure %.4g%s)\n", o.output.c_str(), o.env.c_str(), exposure,
              o.noise > 0 ? fmt::format(", noise sigma {:.3g} x mean", o.noise).c_str() : "");
  return 0;
}

// ----------------------------------------------------------------- render
struct RenderCliOptions {
  std::string scene, env, output;
  double rotate_deg = 0;
  std::vector<double> occluder;  // azimuth, elevation, radius (degrees), transmission
  RenderOptions render;
  SensorOptions sensor;
  bool bits_given = false;  // --bits was on the command line
  bool linear = false, quiet = false;
  std::string sequence;  // --sequence SPEC.yaml: -o is then a recording directory (cli/sequence.h)
  int width = 0;         // --width: render at this many pixels across (intrinsics rescaled); 0 = the scene's
};

// A frame rendered by the independent path tracer (estimator/path_tracer.h)
// through the sensor model (estimator/sensor.h): frames that share no
// integration code with the transport.
int RunRender(RenderCliOptions o) {
  if (!o.sequence.empty()) {
    if (!o.occluder.empty())
      throw std::invalid_argument("--occluder renders one frame; a sequence describes its occluder in the spec");
    SequenceRunSettings s;
    s.scene = o.scene;
    s.env = o.env;
    s.spec = o.sequence;
    s.output_dir = o.output;
    s.rotate_deg = o.rotate_deg;
    s.render = o.render;
    s.sensor = o.sensor;
    s.linear = o.linear;
    s.bits_given = o.bits_given;
    s.quiet = o.quiet;
    s.width = o.width;
    return RunSequence(s);
  }
  std::string ext = fs::path(o.output).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext != ".png" && ext != ".exr")
    throw std::invalid_argument("output '" + o.output + "' must end in .png (encoded) or .exr (linear float)");
  if (o.linear && ext != ".exr")
    throw std::invalid_argument("--linear writes a float EXR: give an .exr output, not '" + o.output + "'");
  if (ext == ".exr") {
    if (o.bits_given) throw std::invalid_argument("--bits applies to PNG output; an .exr frame is linear float");
    o.sensor.bits = 0;
  }
  o.sensor.seed = o.render.seed;  // one seed; the sensor's streams are separate from the renderer's
  // Every bad setting at once, before any file is read.
  CheckRenderSettings(o.render, o.sensor, o.rotate_deg);
  Scene scene = LoadScene(o.scene);
  UseScaledCamera(o.width, o.scene, &scene);
  UseSceneEncoding(scene, o.scene, &o.sensor);
  const CameraModel& camera = scene.camera;

  HdriClampCounts clamp;
  EnvImage hdri = ReadHdriClamped(o.env, &clamp);
  if (!o.occluder.empty()) {
    // A distant occluder: a disc of the full-resolution HDRI darkened. The
    // disc is given in world directions; HDRI column x holds azimuth
    // 2 pi (x + 0.5) / W before the rotation, phi + rotation after it.
    if (o.occluder.size() != 4 || !(o.occluder[2] > 0) || !(o.occluder[3] >= 0 && o.occluder[3] <= 1))
      throw std::invalid_argument("--occluder needs AZIMUTH,ELEVATION,RADIUS,TRANSMISSION (degrees, degrees, "
                                  "degrees > 0, fraction in [0, 1])");
    const Eigen::Vector3d centre = AnglesToDirection(kPi / 2 - o.occluder[1] * kPi / 180, o.occluder[0] * kPi / 180);
    const double radius = o.occluder[2];
    const long covered = DarkenHdri(&hdri, o.rotate_deg, o.occluder[3], [&](double azimuth, double elevation) {
      return AngleBetweenDeg(AnglesToDirection(kPi / 2 - elevation, azimuth), centre) <= radius;
    });
    Log()->info("occluder at azimuth {:.1f}, elevation {:.1f}, radius {:.1f} deg (transmission {:.2f}) covers {} "
                "HDRI pixels",
                o.occluder[0], o.occluder[1], o.occluder[2], o.occluder[3], covered);
  }
  const EnvironmentLight env(hdri.height, hdri.width, hdri.channels, hdri.data, o.rotate_deg);
  Log()->info("rendering '{}' ({} surfaces, camera {}x{}{}) under '{}' ({}x{}, rotated {:.1f} deg): {} spp, "
              "{} bounces, seed {}",
              o.scene, scene.surfaces.size(), camera.width, camera.height,
              camera.distortion.empty() ? "" : ", distorted", o.env, hdri.height, hdri.width, o.rotate_deg,
              o.render.samples_per_pixel, o.render.max_bounces, o.render.seed);

  const RenderedFrame rendered =
      RenderSensorFrame(scene, env, o.render, o.sensor, MakeProgressPrinter("render", "px", o.quiet));
  const RenderStats& stats = rendered.stats;
  const Eigen::MatrixXf& linear = rendered.linear;
  const Eigen::MatrixXf& frame = rendered.frame;
  const std::string encoding = o.sensor.bits == 0 ? "linear float" : (o.sensor.srgb ? "srgb" : "linear");
  const std::string occluder =
      o.occluder.empty() ? std::string("none")
                         : fmt::format("azimuth {} deg, elevation {} deg, radius {} deg, transmission {}",
                                       o.occluder[0], o.occluder[1], o.occluder[2], o.occluder[3]);
  const FrameSettings settings = BasicFrameSettings(scene, o.scene, o.env, hdri, clamp.negatives + clamp.non_finite,
                                                    o.rotate_deg, occluder, o.render, o.sensor, stats);
  WriteRenderedFrame(o.output, frame, camera, o.sensor.bits, settings, /*sidecar=*/true);

  // How much of the frame sits at the clip level: a hint to adjust --exposure.
  const float clip = o.sensor.bits > 0 ? 1.0f : static_cast<float>(o.sensor.saturation);
  long clipped = 0;
  for (Eigen::Index i = 0; i < frame.rows(); ++i) clipped += frame.row(i).maxCoeff() >= clip;
  const double clipped_fraction = static_cast<double>(clipped) / frame.rows();
  std::printf("wrote %s (%dx%d, %s%s)%s\n", o.output.c_str(), camera.width, camera.height,
              o.sensor.bits > 0 ? fmt::format("{}-bit ", o.sensor.bits).c_str() : "", encoding.c_str(),
              ext == ".png" ? fmt::format(" and {}.yaml", o.output).c_str() : "");
  std::printf("  rendered in %.2f s: %.3g rays at %.3g rays/s (%d spp, %d bounces)\n", stats.seconds,
              static_cast<double>(stats.rays), stats.RaysPerSecond(), o.render.samples_per_pixel,
              o.render.max_bounces);
  std::printf("  linear mean %.4g, max %.4g; %.2f%% of pixels at the clip level\n",
              linear.mean() * o.sensor.exposure, linear.maxCoeff() * o.sensor.exposure, 100 * clipped_fraction);
  if (clipped_fraction > 0.01)
    Log()->warn("{:.1f}% of the pixels are saturated: lower --exposure (now {})", 100 * clipped_fraction,
                o.sensor.exposure);
  return 0;
}

// ----------------------------------------------------------------- assets
struct AssetsOptions {
  std::string npm_dir, out_dir;
  double bunny_height = 0.2;  // metres
};

int RunAssets(const std::string& npm_dir, const std::string& out_dir, double bunny_height) {
  fs::create_directories(out_dir);
  const fs::path bunny_js = fs::path(npm_dir) / "node_modules" / "bunny" / "index.js";
  const fs::path hdri_dir = fs::path(npm_dir) / "node_modules" / "@pmndrs" / "assets" / "hdri";
  if (!fs::exists(bunny_js))
    throw std::runtime_error("'" + bunny_js.string() + "' is missing: run scripts/setup.sh (npm install bunny)");
  if (!fs::is_directory(hdri_dir))
    throw std::runtime_error("'" + hdri_dir.string() + "' is missing: run scripts/setup.sh (npm install @pmndrs/assets)");
  const fs::path ply = fs::path(out_dir) / "bunny.ply";
  const BunnyConversion b = ConvertBunnyJs(bunny_js.string(), ply.string(), bunny_height);
  std::printf("bunny: %s, %d vertices, %d triangles, %.3f m tall, Z up, resting on z = 0\n", ply.c_str(), b.vertices,
              b.triangles, b.height_m);
  const std::vector<HdriConversion> done = ConvertAllHdris(hdri_dir.string(), (fs::path(out_dir) / "hdri").string());
  for (const HdriConversion& h : done)
    std::printf("hdri: %-10s %dx%d %s%s\n", h.name.c_str(), h.width, h.height,
                h.skipped ? "up to date" : "converted",
                h.skipped ? "" : fmt::format(", {} negative values clamped to 0 (min {:.4g})", h.negatives_clamped,
                                             h.min_value).c_str());
  if (done.size() != 18) Log()->warn("expected 18 HDRIs, found {}", done.size());
  return 0;
}

// ----------------------------------------------------------------- registration

void AddSynthCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<SynthOptions>();
  auto* s = app.add_subcommand("synth", "frame y = A x from an HDRI (uses the model's own A: sanity checks only)");
  s->add_option("model", o->model, "model file")->required();
  s->add_option("--env", o->env, "HDRI (equirect EXR)")->required()->check(CLI::ExistingFile);
  s->add_option("-o,--output", o->output, "frame to write (.png 16-bit in the scene's encoding, or .exr)")
      ->required();
  s->add_option("--rotate", o->rotate_deg, "rotate the HDRI about +Z, degrees");
  s->add_option("--occluder", o->occluder, "AZ,EL,RADIUS,TRANSMISSION: darken a disc of the env (degrees)")
      ->delimiter(',');
  s->add_option("--noise", o->noise, "Gaussian noise sigma relative to the mean pixel value");
  s->add_option("--seed", o->seed, "noise seed");
  s->add_option("--exposure", o->exposure, "scale from env radiance to image value (default: auto)")
      ->check(CLI::PositiveNumber);
  s->add_option("--env-output", o->env_output, "write the env map used (model resolution, exposed) as EXR");
  s->add_option("--diff-output", o->diff_output, "write the true differential map (with minus without --occluder)");
  s->callback([o, &run] { run = [o] { return RunSynth(*o); }; });
}

void AddRenderCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<RenderCliOptions>();
  auto* r = app.add_subcommand("render", "render a frame with the independent path tracer and a sensor model");
  r->add_option("scene", o->scene, "scene YAML file")->required()->check(CLI::ExistingFile);
  r->add_option("--env", o->env, "HDRI (equirect EXR, full resolution)")->required()->check(CLI::ExistingFile);
  r->add_option("-o,--output", o->output, "frame to write: .png (encoded, sidecar FRAME.png.yaml) or .exr; with --sequence the recording directory")
      ->required();
  r->add_option("--spp", o->render.samples_per_pixel, "samples per native pixel");
  r->add_option("--max-bounces", o->render.max_bounces, "interreflections after the first hit (0 = direct only)");
  r->add_option("--rotate", o->rotate_deg, "rotate the HDRI about +Z, degrees");
  r->add_option("--width", o->width,
                "render W pixels across instead of the scene camera's width (same optics: intrinsics and height "
                "rescaled; frames of the camera's aspect ratio are accepted by the model)");
  r->add_option("--occluder", o->occluder, "AZ,EL,RADIUS,TRANSMISSION: darken a disc of the HDRI (degrees)")
      ->delimiter(',');
  r->add_option("--seed", o->render.seed, "seed of the renderer and the sensor noise");
  r->add_option("--exposure", o->sensor.exposure, "scale from radiance to image value (1 = full scale)");
  r->add_option("--photons-per-unit", o->sensor.photons_per_unit,
                "shot noise: mean photon count at image value 1 (0 = none)");
  r->add_option("--read-noise", o->sensor.read_noise, "Gaussian read noise sigma, image units");
  r->add_option("--vignetting", o->sensor.vignetting, "cos^4 vignetting strength, 0..1");
  r->add_option("--prnu", o->sensor.prnu, "fixed per-pixel gain, relative sigma (photo-response non-uniformity)");
  r->add_option("--hot-pixels", o->sensor.hot_pixels, "number of hot pixels (fixed positions)");
  r->add_option("--hot-pixel-level", o->sensor.hot_pixel_level, "extra dark level of a hot pixel, image units");
  r->add_option("--pattern-seed", o->sensor.pattern_seed, "seed of the fixed pattern (PRNU, hot pixel positions)");
  r->add_option("--flicker-depth", o->sensor.flicker_depth,
                "light flicker: the scene times 1 + m sin(2 pi f t), m in [0, 1)");
  r->add_option("--flicker-hz", o->sensor.flicker_hz, "flicker frequency f, Hz (100 for 50 Hz mains)");
  r->add_option("--exposure-time", o->sensor.exposure_time_s,
                "exposure duration, seconds: the flicker is averaged over it (0 = instantaneous)");
  auto* bits = r->add_option("--bits", o->sensor.bits, "PNG bit depth: 8, 12 (stored in 16) or 16")
                   ->check(CLI::IsMember({8, 12, 16}));
  r->add_flag("--linear", o->linear, "write linear float values (needs an .exr output)");
  r->add_flag("-q,--quiet", o->quiet, "no progress bar");
  r->add_option("--sequence", o->sequence, "sequence spec YAML: render a recording into the directory -o")
      ->check(CLI::ExistingFile);
  r->callback([o, bits, &run] {
    o->bits_given = bits->count() > 0;
    run = [o] { return RunRender(*o); };
  });
}

void AddAssetsCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<AssetsOptions>();
  auto* a = app.add_subcommand("assets", "convert the npm bunny and HDRI packages into PLY and EXR files");
  a->add_option("--npm-dir", o->npm_dir, "folder where `npm install` put node_modules/")->required();
  a->add_option("--out", o->out_dir, "output folder")->required();
  a->add_option("--bunny-height", o->bunny_height, "bunny height in metres")->check(CLI::PositiveNumber);
  a->callback([o, &run] { run = [o] { return RunAssets(o->npm_dir, o->out_dir, o->bunny_height); }; });
}

}  // namespace

void AddRenderCommands(CLI::App& app, std::function<int()>& run) {
  AddSynthCommand(app, run);
  AddRenderCommand(app, run);
  AddAssetsCommand(app, run);
}

}  // namespace umbra
