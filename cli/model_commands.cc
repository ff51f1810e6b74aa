#include "cli/model_commands.h"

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

// A JSON number, or null where printf would write nan / inf (not JSON).
std::string JsonNumber(double v, const char* format) {
  return std::isfinite(v) ? fmt::format(fmt::runtime(format), v) : "null";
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
struct InspectOptions {
  std::string path;
  bool json = false;
};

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
        " \"bounce_pass\": %s, \"rays\": %llu, \"build_seconds\": %s, \"rays_per_second\": %s,\n"
        " \"lambda_s\": %.6g, \"lambda_r\": %.6g, \"smoothness_pairs\": %d, \"factor\": %s, "
        "\"condition_estimate\": %s,\n"
        " \"memory_bytes\": {\"transport\": %zu, \"system\": %zu, \"factor\": %zu, \"index\": %zu, \"total\": %zu}}\n",
        JsonString(path).c_str(), JsonString(model.scene_source).c_str(), JsonString(model.scene_hash).c_str(),
        kConventionsVersion, t.grid.height, t.grid.width, t.image_width, t.image_height, t.channels, st.texels_total,
        st.texels_kept, st.texels_dropped, rows.c_str(), st.pixels_total, st.pixels_kept, st.pixels_masked,
        st.pixels_missed, st.pixels_partial, st.pixels_unobserved, st.bounce_pass ? "true" : "false",
        static_cast<unsigned long long>(st.rays), JsonNumber(st.seconds, "{:.3f}").c_str(),
        JsonNumber(st.RaysPerSecond(), "{:.4g}").c_str(), model.regularization.lambda_s,
        model.regularization.lambda_r, SmoothnessEdgeCount(t.grid, t.kept_texels),
        JsonString(model.factor_note).c_str(), JsonNumber(model.ConditionEstimate(), "{:.6g}").c_str(),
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
  // A NaN texel would make every statistic NaN (and --json invalid JSON).
  for (const auto& [image, path] : {std::pair{&est, &o.estimate}, std::pair{&truth, &o.truth}})
    for (std::size_t i = 0; i < image->data.size(); ++i)
      if (!std::isfinite(image->data[i]))
        throw std::runtime_error(fmt::format("'{}': texel ({}, {}) channel {} is not finite ({}); compare needs finite "
                                             "maps",
                                             *path, i / image->channels / image->width,
                                             i / image->channels % image->width, i % image->channels, image->data[i]));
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
    std::printf("{\"rmse\": %s, \"ssim\": %s, \"scale\": %s, \"min_texel_estimate\": %d, "
                "\"min_texel_truth\": %d, \"min_angle_deg\": %s}\n",
                JsonNumber(rmse, "{:.6g}").c_str(), JsonNumber(ssim, "{:.6f}").c_str(),
                JsonNumber(scale, "{:.6g}").c_str(), me, mt, JsonNumber(angle, "{:.3f}").c_str());
  } else {
    std::printf("RMSE %.4g, SSIM %.4f on kept texels%s\n", rmse, ssim,
                o.fit_scale ? fmt::format(" (estimate scaled by {:.4g})", scale).c_str() : "");
    std::printf("most negative texel: estimate (%d, %d), truth (%d, %d), %.1f deg apart\n", me / grid.width,
                me % grid.width, mt / grid.width, mt % grid.width, angle);
  }
  return 0;
}

// ----------------------------------------------------------------- registration

void AddBuildCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<BuildOptions>();
  auto* b = app.add_subcommand("build", "render the transport matrix of a scene and factor the model");
  b->add_option("scene", o->scene, "scene YAML file")->required()->check(CLI::ExistingFile);
  b->add_option("-o,--output", o->output, "model file to write")->required();
  b->add_flag("--force", o->force, "rebuild even if the model is up to date");
  b->add_flag("-q,--quiet", o->quiet, "no progress bar");
  b->callback([o, &run] { run = [o] { return RunBuild(*o); }; });
}

void AddInspectCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<InspectOptions>();
  auto* i = app.add_subcommand("inspect", "print what a model holds and what it left out");
  i->add_option("model", o->path, "model file")->required();
  i->add_flag("--json", o->json, "emit JSON");
  i->callback([o, &run] { run = [o] { return RunInspect(o->path, o->json); }; });
}

void AddDiffCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<DiffOptions>();
  auto* d = app.add_subcommand("diff", "differential env map of FRAME against REF: dx = B^-1 A^T (y - y_ref)");
  d->add_option("model", o->model, "model file")->required();
  d->add_option("reference", o->reference, "reference frame")->required();
  d->add_option("frame", o->frame, "current frame")->required();
  d->add_option("-o,--output", o->output, "output EXR (a PNG preview is written next to it)")->required();
  d->callback([o, &run] { run = [o] { return RunDiff(*o); }; });
}

void AddEstimateCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<EstimateOptions>();
  auto* e = app.add_subcommand("estimate", "absolute env map with x >= 0 (ADMM reusing one factor)");
  e->add_option("model", o->model, "model file")->required();
  e->add_option("frame", o->frame, "frame")->required();
  e->add_option("-o,--output", o->output, "output EXR (a PNG preview is written next to it)")->required();
  e->add_option("--max-iterations", o->solver.max_iterations, "ADMM iteration cap")->check(CLI::PositiveNumber);
  e->add_option("--tolerance", o->solver.tolerance, "relative primal/dual residual to stop at")
      ->check(CLI::Range(1e-12, 1.0));
  e->callback([o, &run] { run = [o] { return RunEstimate(*o); }; });
}

}  // namespace

void AddModelCommands(CLI::App& app, std::function<int()>& run) {
  AddBuildCommand(app, run);
  AddInspectCommand(app, run);
  AddDiffCommand(app, run);
  AddEstimateCommand(app, run);
}

void AddCompareCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<CompareOptions>();
  auto* c = app.add_subcommand("compare", "RMSE and SSIM of an env map against a reference, on kept texels");
  c->add_option("estimate", o->estimate, "estimated map (EXR; its mask channel selects the texels)")->required();
  c->add_option("truth", o->truth, "reference map (EXR)")->required();
  c->add_flag("--fit-scale", o->fit_scale, "scale the estimate by the least-squares factor first (unknown exposure)");
  c->add_flag("--json", o->json, "emit JSON");
  c->callback([o, &run] { run = [o] { return RunCompare(*o); }; });
}

}  // namespace umbra
