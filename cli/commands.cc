#include "cli/commands.h"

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

#include "cli/progress_printer.h"
#include "daemon/logging.h"
#include "daemon/outputs.h"
#include "io/model_images.h"
#include "cli/render_frame.h"
#include "cli/replay.h"
#include "cli/report/report.h"
#include "cli/sequence.h"
#include "cli/setup_commands.h"
#include "estimator/conventions.h"
#include "estimator/environment.h"
#include "estimator/metrics.h"
#include "estimator/regularizer.h"
#include "estimator/path_tracer.h"
#include "estimator/sensor.h"
#include "estimator/transport.h"
#include "io/assets.h"
#include "io/atomic_file.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/mesh_io.h"
#include "io/model_file.h"
#include "io/scene_file.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<spdlog::logger> Log() { return spdlog::get("cli"); }

std::string PreviewPathFor(const std::string& exr) {
  fs::path p(exr);
  p.replace_extension(".png");
  return p.string();
}

std::string Bytes(std::size_t n) {
  if (n >= (1u << 20)) return fmt::format("{:.1f} MiB", n / 1048576.0);
  if (n >= 1024) return fmt::format("{:.1f} KiB", n / 1024.0);
  return fmt::format("{} B", n);
}

// Direction (azimuth, elevation in degrees) of a texel's centre.
std::pair<double, double> AzimuthElevation(const EnvGrid& grid, int texel) {
  const Eigen::Vector3d d = grid.CenterDirection(texel / grid.width, texel % grid.width);
  double theta, phi;
  DirectionToAngles(d, &theta, &phi);
  return {phi * 180 / kPi, 90 - theta * 180 / kPi};
}

// Luminance-like scalar per kept texel (mean of channels).
Eigen::VectorXd ChannelMean(const Eigen::MatrixXd& x) { return x.rowwise().mean(); }

// ----------------------------------------------------------------- build
struct BuildOptions {
  std::string scene, output;
  bool force = false, quiet = false;
};

int RunBuild(const BuildOptions& o) {
  const Scene scene = LoadScene(o.scene);
  std::string reason;
  if (!o.force && ModelIsUpToDate(o.output, scene.hash, &reason)) {
    Log()->info("model '{}' is up to date with '{}' (scene hash {}); nothing to do (--force rebuilds)", o.output,
                o.scene, scene.hash);
    return 0;
  }
  if (!o.force) Log()->info("building '{}': {}", o.output, reason);
  const ModelOptions& m = scene.model;
  Log()->info("scene '{}': {} surfaces, model {}x{} px, env {}x{}, {} samples/pixel, {} samples/texel, {} bounces",
              o.scene, scene.surfaces.size(), m.width, m.height, m.env_height, m.env_width, m.samples_per_pixel,
              m.samples_per_texel, m.bounces);
  const auto start = std::chrono::steady_clock::now();
  Transport transport = BuildTransport(scene, MakeProgressPrinter("transport", "px", o.quiet));
  const TransportStats st = transport.stats;
  Model model = BuildModel(std::move(transport), scene);
  SaveModel(model, o.output);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("built %s in %.1f s: %.3g rays at %.3g rays/s\n", o.output.c_str(), seconds,
              static_cast<double>(st.rays), st.RaysPerSecond());
  std::printf("  pixels kept %d of %d (masked %d, see nothing %d, partly unmodelled %d, unobserved %d)\n",
              st.pixels_kept, st.pixels_total, st.pixels_masked, st.pixels_missed, st.pixels_partial,
              st.pixels_unobserved);
  std::printf("  texels kept %d of %d (%d dropped below %.1e x the largest column norm)\n", st.texels_kept,
              st.texels_total, st.texels_dropped, m.texel_threshold);
  std::printf("  transport channels %d, bounce pass %s, factor: %s, condition estimate %.3g\n",
              model.transport.channels, st.bounce_pass ? "on" : "skipped (bounces: 0)", model.factor_note.c_str(),
              model.ConditionEstimate());
  return 0;
}

// ----------------------------------------------------------------- inspect
int RunInspect(const std::string& path, bool json) {
  const Model model = LoadModel(path);
  const Transport& t = model.transport;
  const TransportStats& st = t.stats;
  const ModelMemory mem = MemoryOf(model);
  // Which env rows are fully dropped (e.g. the lower hemisphere).
  std::vector<int> kept_per_row(t.grid.height, 0);
  for (int texel : t.kept_texels) ++kept_per_row[texel / t.grid.width];
  if (json) {
    std::string rows;
    for (int r = 0; r < t.grid.height; ++r) rows += (r ? "," : "") + std::to_string(kept_per_row[r]);
    std::printf(
        "{\"model\": %s, \"scene_source\": %s, \"scene_hash\": %s, \"conventions_version\": %d,\n"
        " \"env\": {\"height\": %d, \"width\": %d}, \"image\": {\"width\": %d, \"height\": %d},\n"
        " \"channels\": %d, \"texels\": {\"total\": %d, \"kept\": %d, \"dropped\": %d, \"kept_per_row\": [%s]},\n"
        " \"pixels\": {\"total\": %d, \"kept\": %d, \"masked\": %d, \"missed\": %d, \"partial\": %d, "
        "\"unobserved\": %d},\n"
        " \"bounce_pass\": %s, \"rays\": %llu, \"build_seconds\": %.3f, \"rays_per_second\": %.4g,\n"
        " \"lambda_s\": %.6g, \"lambda_r\": %.6g, \"smoothness_pairs\": %d, \"factor\": %s, "
        "\"condition_estimate\": %.6g,\n"
        " \"memory_bytes\": {\"transport\": %zu, \"system\": %zu, \"factor\": %zu, \"index\": %zu, \"total\": %zu}}\n",
        JsonString(path).c_str(), JsonString(model.scene_source).c_str(), JsonString(model.scene_hash).c_str(),
        kConventionsVersion, t.grid.height, t.grid.width, t.image_width, t.image_height, t.channels, st.texels_total,
        st.texels_kept, st.texels_dropped, rows.c_str(), st.pixels_total, st.pixels_kept, st.pixels_masked,
        st.pixels_missed, st.pixels_partial, st.pixels_unobserved, st.bounce_pass ? "true" : "false",
        static_cast<unsigned long long>(st.rays), st.seconds, st.RaysPerSecond(), model.regularization.lambda_s,
        model.regularization.lambda_r, SmoothnessEdgeCount(t.grid, t.kept_texels),
        JsonString(model.factor_note).c_str(), model.ConditionEstimate(),
        mem.transport_bytes, mem.system_bytes, mem.factor_bytes, mem.index_bytes, mem.Total());
    return 0;
  }
  std::printf("model        %s\n", path.c_str());
  std::printf("scene        %s (hash %s), conventions v%d\n", model.scene_source.c_str(), model.scene_hash.c_str(),
              kConventionsVersion);
  std::printf("image        %d x %d model pixels (camera %d x %d native)\n", t.image_width, t.image_height,
              model.camera.width, model.camera.height);
  std::printf("env          %d x %d texels\n", t.grid.height, t.grid.width);
  std::printf("texels       kept %d, dropped %d of %d\n", st.texels_kept, st.texels_dropped, st.texels_total);
  std::printf("  kept per row (zenith first): ");
  for (int r = 0; r < t.grid.height; ++r) std::printf("%d%s", kept_per_row[r], r + 1 < t.grid.height ? " " : "\n");
  int dropped_rows_from = t.grid.height;
  while (dropped_rows_from > 0 && kept_per_row[dropped_rows_from - 1] == 0) --dropped_rows_from;
  if (dropped_rows_from < t.grid.height)
    std::printf("  rows %d..%d (elevation %.1f to -90 deg) dropped entirely: no pixel receives light from there\n",
                dropped_rows_from, t.grid.height - 1, 90.0 - 180.0 * dropped_rows_from / t.grid.height);
  std::printf("pixels       kept %d of %d (masked %d, see nothing %d, partly unmodelled %d, unobserved %d)\n",
              st.pixels_kept, st.pixels_total, st.pixels_masked, st.pixels_missed, st.pixels_partial,
              st.pixels_unobserved);
  std::printf("channels     %d transport channel%s%s\n", t.channels, t.channels == 1 ? "" : "s",
              t.channels == 1 ? " (grey albedo or mono camera: frame channels share one factor)" : "");
  std::printf("bounces      %s\n", st.bounce_pass ? "interreflection pass included" : "direct only (pass skipped)");
  std::printf("build        %.3g rays in %.1f s (%.3g rays/s)\n", static_cast<double>(st.rays), st.seconds,
              st.RaysPerSecond());
  std::printf("regulariser  first differences over %d neighbour pairs of kept texels (azimuth wraps)\n",
              SmoothnessEdgeCount(t.grid, t.kept_texels));
  std::printf("lambdas      lambda_s %.4g, lambda_r %.4g (relative to mean diag of A^T A)\n",
              model.regularization.lambda_s, model.regularization.lambda_r);
  std::printf("factor       %s; condition estimate %.3g\n", model.factor_note.c_str(), model.ConditionEstimate());
  std::printf("memory       A %s (float32), B %s, factor %s, index maps %s; total %s\n",
              Bytes(mem.transport_bytes).c_str(), Bytes(mem.system_bytes).c_str(), Bytes(mem.factor_bytes).c_str(),
              Bytes(mem.index_bytes).c_str(), Bytes(mem.Total()).c_str());
  return 0;
}

// ----------------------------------------------------------------- diff
struct DiffOptions {
  std::string model, reference, frame, output;
};

void ReportFrame(const ModelFrame& f) {
  if (f.invalid_model > 0)
    Log()->warn("frame '{}': {} model pixels excluded ({} saturated and {} invalid native pixels)", f.source,
                f.invalid_model, f.saturated_native, f.invalid_native);
}

int RunDiff(const DiffOptions& o) {
  const Model model = LoadModel(o.model);
  const ModelFrame ref = LoadFrameForModel(model, o.reference);
  const ModelFrame frame = LoadFrameForModel(model, o.frame);
  ReportFrame(ref);
  ReportFrame(frame);
  if (ref.channels != frame.channels)
    throw std::runtime_error(fmt::format("reference '{}' has {} channels but frame '{}' has {}", o.reference,
                                         ref.channels, o.frame, frame.channels));
  std::vector<std::uint8_t> valid_ref, valid;
  const Eigen::MatrixXf y_ref = GatherKeptPixels(model.transport, ref, &valid_ref);
  const Eigen::MatrixXf y = GatherKeptPixels(model.transport, frame, &valid);
  for (size_t i = 0; i < valid.size(); ++i) valid[i] = valid[i] && valid_ref[i];
  const Eigen::MatrixXf dy = y - y_ref;
  Eigen::MatrixXd dx;
  const auto start = std::chrono::steady_clock::now();
  const SolveStatus status = SolveDifferential(model, dy, valid, &dx);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (!status.ok()) throw std::runtime_error("differential solve failed: " + status.message);
  const EnvImage map = KeptToEnvImage(model.transport, dx);
  WriteEnvExr(o.output, map, MapAttributes(model, "differential"));
  const std::string preview = PreviewPathFor(o.output);
  WriteEnvPreviewPng(preview, map, PreviewKind::kDifferential);
  const Eigen::VectorXd mean = ChannelMean(dx);
  Eigen::Index lo, hi;
  mean.minCoeff(&lo);
  mean.maxCoeff(&hi);
  const auto [az_lo, el_lo] = AzimuthElevation(model.transport.grid, model.transport.kept_texels[lo]);
  const auto [az_hi, el_hi] = AzimuthElevation(model.transport.grid, model.transport.kept_texels[hi]);
  std::printf("wrote %s and %s (solve %.2f ms, %d pixels excluded%s, backward error %.2g%s)\n", o.output.c_str(),
              preview.c_str(), ms, status.excluded_pixels,
              status.excluded_pixels > 0 ? fmt::format(" by {}", ExclusionName(status.exclusion)).c_str() : "",
              status.backward_error, status.refined ? " after one refinement step" : "");
  std::printf("  most negative (light blocked): %.4g at azimuth %.1f deg, elevation %.1f deg\n", mean[lo], az_lo,
              el_lo);
  std::printf("  most positive (light revealed): %.4g at azimuth %.1f deg, elevation %.1f deg\n", mean[hi], az_hi,
              el_hi);
  return 0;
}

// ----------------------------------------------------------------- estimate
struct EstimateOptions {
  std::string model, frame, output;
  NonNegativeOptions solver;
};

int RunEstimate(const EstimateOptions& o) {
  const Model model = LoadModel(o.model);
  const ModelFrame frame = LoadFrameForModel(model, o.frame);
  ReportFrame(frame);
  std::vector<std::uint8_t> valid;
  const Eigen::MatrixXf y = GatherKeptPixels(model.transport, frame, &valid);
  Eigen::MatrixXd x;
  NonNegativeReport report;
  const auto start = std::chrono::steady_clock::now();
  const SolveStatus status = EstimateNonNegative(model, y, valid, o.solver, &x, &report);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (!status.ok()) throw std::runtime_error("non-negative estimate failed: " + status.message);
  if (!report.converged)
    Log()->warn("ADMM stopped at the iteration cap ({}) before reaching tolerance {:.1e} (primal {:.3g}, dual {:.3g})",
                report.iterations, o.solver.tolerance, report.primal_residual, report.dual_residual);
  const EnvImage map = KeptToEnvImage(model.transport, x);
  WriteEnvExr(o.output, map, MapAttributes(model, "absolute"));
  const std::string preview = PreviewPathFor(o.output);
  WriteEnvPreviewPng(preview, map, PreviewKind::kAbsolute);
  std::printf("wrote %s and %s (ADMM %d iterations, %s, %.1f ms, %d pixels excluded)\n", o.output.c_str(),
              preview.c_str(), report.iterations, report.converged ? "converged" : "NOT converged", ms,
              status.excluded_pixels);
  return 0;
}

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
  std::string sequence;  // --sequence SPEC.yaml: -o is then a recording directory (daemon/sequence.h)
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

// ----------------------------------------------------------------- compare
struct CompareOptions {
  std::string estimate, truth;
  bool fit_scale = false;
  bool json = false;
};

// Errors of an env map against a reference on the estimate's kept texels
// (mean over channels): RMSE, SSIM, and where each map is most negative.
int RunCompare(const CompareOptions& o) {
  const EnvImage est = ReadExr(o.estimate), truth = ReadExr(o.truth);
  if (est.height != truth.height || est.width != truth.width)
    throw std::runtime_error(fmt::format("'{}' is {}x{} but '{}' is {}x{}", o.estimate, est.height, est.width,
                                         o.truth, truth.height, truth.width));
  const EnvGrid grid{est.height, est.width};
  Eigen::VectorXd e(grid.size()), t(grid.size());
  for (int i = 0; i < grid.size(); ++i) {
    double se = 0, st = 0;
    for (int c = 0; c < est.channels; ++c) se += est.data[static_cast<size_t>(i) * est.channels + c];
    for (int c = 0; c < truth.channels; ++c) st += truth.data[static_cast<size_t>(i) * truth.channels + c];
    e[i] = se / est.channels;
    t[i] = st / truth.channels;
  }
  std::vector<std::uint8_t> mask = est.mask;
  double scale = 1;
  if (o.fit_scale) {  // the estimate is known only up to the camera's exposure
    double num = 0, den = 0;
    for (int i = 0; i < grid.size(); ++i)
      if (mask.empty() || mask[i]) {
        num += e[i] * t[i];
        den += e[i] * e[i];
      }
    scale = den > 0 ? num / den : 1;
    e *= scale;
  }
  const double rmse = MaskedRmse(e, t, mask), ssim = MaskedSsim(grid, e, t, mask);
  auto argmin = [&](const Eigen::VectorXd& v) {
    int best = -1;
    for (int i = 0; i < grid.size(); ++i)
      if ((mask.empty() || mask[i]) && (best < 0 || v[i] < v[best])) best = i;
    return best;
  };
  const int me = argmin(e), mt = argmin(t);
  const double angle = AngleBetweenDeg(grid.CenterDirection(me / grid.width, me % grid.width),
                                       grid.CenterDirection(mt / grid.width, mt % grid.width));
  if (o.json) {
    std::printf("{\"rmse\": %.6g, \"ssim\": %.6f, \"scale\": %.6g, \"min_texel_estimate\": %d, "
                "\"min_texel_truth\": %d, \"min_angle_deg\": %.3f}\n",
                rmse, ssim, scale, me, mt, angle);
  } else {
    std::printf("RMSE %.4g, SSIM %.4f on kept texels%s\n", rmse, ssim,
                o.fit_scale ? fmt::format(" (estimate scaled by {:.4g})", scale).c_str() : "");
    std::printf("most negative texel: estimate (%d, %d), truth (%d, %d), %.1f deg apart\n", me / grid.width,
                me % grid.width, mt / grid.width, mt % grid.width, angle);
  }
  return 0;
}

}  // namespace

int RunUmbra(const std::vector<std::string>& args) {
  CLI::App app{"umbra: a known object as a camera of its surroundings"};
  app.require_subcommand(1);
  std::string log_level;
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error (default: SPDLOG_LEVEL or info)");
  std::function<int()> run;

  BuildOptions build;
  auto* b = app.add_subcommand("build", "render the transport matrix of a scene and factor the model");
  b->add_option("scene", build.scene, "scene YAML file")->required()->check(CLI::ExistingFile);
  b->add_option("-o,--output", build.output, "model file to write")->required();
  b->add_flag("--force", build.force, "rebuild even if the model is up to date");
  b->add_flag("-q,--quiet", build.quiet, "no progress bar");
  b->callback([&] { run = [&] { return RunBuild(build); }; });

  std::string inspect_path;
  bool inspect_json = false;
  auto* i = app.add_subcommand("inspect", "print what a model holds and what it left out");
  i->add_option("model", inspect_path, "model file")->required();
  i->add_flag("--json", inspect_json, "emit JSON");
  i->callback([&] { run = [&] { return RunInspect(inspect_path, inspect_json); }; });

  DiffOptions diff;
  auto* d = app.add_subcommand("diff", "differential env map of FRAME against REF: dx = B^-1 A^T (y - y_ref)");
  d->add_option("model", diff.model, "model file")->required();
  d->add_option("reference", diff.reference, "reference frame")->required();
  d->add_option("frame", diff.frame, "current frame")->required();
  d->add_option("-o,--output", diff.output, "output EXR (a PNG preview is written next to it)")->required();
  d->callback([&] { run = [&] { return RunDiff(diff); }; });

  EstimateOptions est;
  auto* e = app.add_subcommand("estimate", "absolute env map with x >= 0 (ADMM reusing one factor)");
  e->add_option("model", est.model, "model file")->required();
  e->add_option("frame", est.frame, "frame")->required();
  e->add_option("-o,--output", est.output, "output EXR (a PNG preview is written next to it)")->required();
  e->add_option("--max-iterations", est.solver.max_iterations, "ADMM iteration cap")->check(CLI::PositiveNumber);
  e->add_option("--tolerance", est.solver.tolerance, "relative primal/dual residual to stop at")
      ->check(CLI::Range(1e-12, 1.0));
  e->callback([&] { run = [&] { return RunEstimate(est); }; });

  SynthOptions synth;
  auto* s = app.add_subcommand("synth", "frame y = A x from an HDRI (uses the model's own A: sanity checks only)");
  s->add_option("model", synth.model, "model file")->required();
  s->add_option("--env", synth.env, "HDRI (equirect EXR)")->required()->check(CLI::ExistingFile);
  s->add_option("-o,--output", synth.output, "frame to write (.png 16-bit in the scene's encoding, or .exr)")
      ->required();
  s->add_option("--rotate", synth.rotate_deg, "rotate the HDRI about +Z, degrees");
  s->add_option("--occluder", synth.occluder, "AZ,EL,RADIUS,TRANSMISSION: darken a disc of the env (degrees)")
      ->delimiter(',');
  s->add_option("--noise", synth.noise, "Gaussian noise sigma relative to the mean pixel value");
  s->add_option("--seed", synth.seed, "noise seed");
  s->add_option("--exposure", synth.exposure, "scale from env radiance to image value (default: auto)")
      ->check(CLI::PositiveNumber);
  s->add_option("--env-output", synth.env_output, "write the env map used (model resolution, exposed) as EXR");
  s->add_option("--diff-output", synth.diff_output, "write the true differential map (with minus without --occluder)");
  s->callback([&] { run = [&] { return RunSynth(synth); }; });

  RenderCliOptions render;
  auto* r = app.add_subcommand("render", "render a frame with the independent path tracer and a sensor model");
  r->add_option("scene", render.scene, "scene YAML file")->required()->check(CLI::ExistingFile);
  r->add_option("--env", render.env, "HDRI (equirect EXR, full resolution)")->required()->check(CLI::ExistingFile);
  r->add_option("-o,--output", render.output, "frame to write: .png (encoded, sidecar FRAME.png.yaml) or .exr; with --sequence the recording directory")
      ->required();
  r->add_option("--spp", render.render.samples_per_pixel, "samples per native pixel");
  r->add_option("--max-bounces", render.render.max_bounces, "interreflections after the first hit (0 = direct only)");
  r->add_option("--rotate", render.rotate_deg, "rotate the HDRI about +Z, degrees");
  r->add_option("--width", render.width,
                "render W pixels across instead of the scene camera's width (same optics: intrinsics and height "
                "rescaled; frames of the camera's aspect ratio are accepted by the model)");
  r->add_option("--occluder", render.occluder, "AZ,EL,RADIUS,TRANSMISSION: darken a disc of the HDRI (degrees)")
      ->delimiter(',');
  r->add_option("--seed", render.render.seed, "seed of the renderer and the sensor noise");
  r->add_option("--exposure", render.sensor.exposure, "scale from radiance to image value (1 = full scale)");
  r->add_option("--photons-per-unit", render.sensor.photons_per_unit,
                "shot noise: mean photon count at image value 1 (0 = none)");
  r->add_option("--read-noise", render.sensor.read_noise, "Gaussian read noise sigma, image units");
  r->add_option("--vignetting", render.sensor.vignetting, "cos^4 vignetting strength, 0..1");
  auto* bits = r->add_option("--bits", render.sensor.bits, "PNG bit depth: 8, 12 (stored in 16) or 16")
                   ->check(CLI::IsMember({8, 12, 16}));
  r->add_flag("--linear", render.linear, "write linear float values (needs an .exr output)");
  r->add_flag("-q,--quiet", render.quiet, "no progress bar");
  r->add_option("--sequence", render.sequence, "sequence spec YAML: render a recording into the directory -o")
      ->check(CLI::ExistingFile);
  r->callback([&, bits] {
    render.bits_given = bits->count() > 0;
    run = [&] { return RunRender(render); };
  });

  std::string npm_dir, assets_dir;
  double bunny_height = 0.2;
  auto* a = app.add_subcommand("assets", "convert the npm bunny and HDRI packages into PLY and EXR files");
  a->add_option("--npm-dir", npm_dir, "folder where `npm install` put node_modules/")->required();
  a->add_option("--out", assets_dir, "output folder")->required();
  a->add_option("--bunny-height", bunny_height, "bunny height in metres")->check(CLI::PositiveNumber);
  a->callback([&] { run = [&] { return RunAssets(npm_dir, assets_dir, bunny_height); }; });

  CompareOptions cmp;
  auto* c = app.add_subcommand("compare", "RMSE and SSIM of an env map against a reference, on kept texels");
  c->add_option("estimate", cmp.estimate, "estimated map (EXR; its mask channel selects the texels)")->required();
  c->add_option("truth", cmp.truth, "reference map (EXR)")->required();
  c->add_flag("--fit-scale", cmp.fit_scale, "scale the estimate by the least-squares factor first (unknown exposure)");
  c->add_flag("--json", cmp.json, "emit JSON");
  c->callback([&] { run = [&] { return RunCompare(cmp); }; });

  ReportOptions report;
  auto* rep = app.add_subcommand("report", "error against run time for every solver, on path-traced frames with truth");
  rep->add_option("spec", report.spec, "report spec YAML (e.g. scenes/report/report.yaml)")
      ->required()
      ->check(CLI::ExistingFile);
  rep->add_option("-o,--output", report.output_dir, "output directory (results.csv, summary.md, plots)")->required();
  rep->add_flag("--skip-peer", report.skip_peer, "do not run the NumPy/SciPy peer");
  rep->add_option("--docs", report.docs_dir, "also write DOCS/BENCHMARKS.md and copy the plots to DOCS/benchmarks/");
  rep->add_flag("-q,--quiet", report.quiet, "no progress bar");
  rep->callback([&] { run = [&] { return RunReport(report); }; });

  // calibrate, align: setting up a real camera (daemon/setup_commands.h, docs/SETUP.md).
  AddCalibrateCommand(app, run);
  AddAlignCommand(app, run);

  ReplayOptions replay;
  auto* rp = app.add_subcommand("replay", "run umbrad's pipeline over a recording: events, maps and a summary in --out");
  rp->add_option("model", replay.model_or_config, "scene (.yaml), model file, or umbrad configuration (with cameras:)")
      ->required()
      ->check(CLI::ExistingFile);
  rp->add_option("recording", replay.recording, "recording directory, recording.yaml, numbered-image folder or video")
      ->required();
  rp->add_option("--out", replay.output_dir, "output directory")->required();
  rp->add_option("--camera", replay.camera, "with a configuration: the camera to use (default: the first)");
  rp->add_option("--filter", replay.filter, "override the temporal filter: none, mean or kalman");
  rp->add_option("--lambdas", replay.lambdas,
                 "override the solve's regularization: LAMBDA_S,LAMBDA_R, or 'scene' for the scene's (default: "
                 "the configuration's, else umbrad's 1e-2,1e-4)");
  rp->add_option("--tolerance", replay.tolerance_deg, "azimuth tolerance for the ground-truth score, degrees");
  rp->add_flag("--realtime", replay.realtime, "pace the frames at the recorded rate");
  rp->add_option("--fps", replay.fps, "frame rate (needed for a plain folder of images; overrides a recording's)");
  rp->callback([&] {
    run = [&] {
      const ReplaySummary summary = RunReplay(replay);
      std::printf("replayed %ld frames in %.2f s (%.1f frames/s): %ld events; summary in %s/summary.md\n",
                  summary.frames, summary.seconds, summary.fps, summary.events, replay.output_dir.c_str());
      if (summary.truth_frames > 0)
        std::printf("  ground truth: tracked %ld of %ld detectable frames within %.1f deg (%.1f%%), median error "
                    "%.2f deg; single frames alone %.1f%%; %ld false-alarm frames of %ld without occluder\n",
                    summary.tracked_frames, summary.detectable_frames, replay.tolerance_deg,
                    100 * summary.tracked_fraction, summary.median_error_deg, 100 * summary.single_localised_fraction,
                    summary.false_alarm_frames, summary.absent_frames);
      return 0;
    };
  });

  std::vector<std::string> reversed(args.rbegin(), args.rend() - 1);
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& err) {
    return app.exit(err);
  }
  SetupLogging(log_level);
  try {
    return run ? run() : 2;
  } catch (const std::exception& err) {
    Log()->error("{}", err.what());
    return 1;
  }
}

}  // namespace umbra
