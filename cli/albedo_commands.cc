#include "cli/albedo_commands.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "cli/command_support.h"
#include "cli/progress_printer.h"
#include "estimator/albedo.h"
#include "estimator/conventions.h"
#include "estimator/transport.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/model_file.h"
#include "io/model_images.h"
#include "io/scene_file.h"

namespace umbra {
namespace {

using cli_internal::Log;
using cli_internal::PreviewPathFor;
namespace fs = std::filesystem;

struct AlbedoCommandOptions {
  std::string model;
  std::vector<std::string> frames;
  std::string output, model_out, env_out, truth_model, truth_out;
  std::string truth_white;  // evaluation: the direct white model the true factor is formed with (default: `model`)
  std::string truth_env_model;  // evaluation: the true-albedo model the sky comparison is against (default: truth_model)
  std::vector<std::string> truth_env;  // evaluation: each frame's HDRI (radiance), resampled to the model's env
  std::string reference_patch;  // "U0,V0,U1,V1,ALBEDO"
  std::string initial;          // an albedo EXR as -o writes it: where the alternation starts
  bool allow_non_white = false;
  int rebuilds = 0;         // transport rebuilds with the estimated albedo on the bounce points
  int rebuild_bounces = 2;  // bounces of those rebuilds when the model's scene has none
  int rebuild_indirect_samples = 16;  // continuation paths per sub-pixel point in those rebuilds
  bool quiet = false;
  AlbedoOptions albedo;
};

// The model must have been built with one grey albedo on every surface:
// white (1), or a grey m with bounces, whose rows then carry bounce light
// from surroundings of albedo m (docs/ALBEDO.md). The alternation scales
// those rows. The scene the model names is loaded to check; a scene that is
// gone or changed since the build can only be warned about.
void CheckUniformScene(const Model& model, bool allow_non_white) {
  Scene scene;
  try {
    scene = LoadScene(model.scene_source);
  } catch (const std::exception& e) {
    Log()->warn("cannot check that the model was built with one uniform albedo: its scene '{}' does not load ({})",
                model.scene_source, e.what());
    return;
  }
  if (scene.hash != model.scene_hash)
    Log()->warn("scene '{}' changed since the model was built (hash {} -> {}): its albedo is checked as it is now",
                model.scene_source, model.scene_hash, scene.hash);
  float value = 1;
  const std::vector<std::string> bad = NonUniformAlbedoSurfaces(scene, &value);
  if (bad.empty()) {
    if (value != 1.0f)
      Log()->info("model built with a uniform albedo {:g}: its bounce light comes from surroundings of that albedo; "
                  "the estimate is the factor on each row, scaled by the convention",
                  value);
    return;
  }
  const std::string names = fmt::format("{}", fmt::join(bad, ", "));
  const std::string message = fmt::format(
      "model '{}' was not built with one uniform albedo: surfaces {} of '{}' break it, so the estimate would be "
      "relative to those values (set `albedo: 1` on every surface, or one grey value with bounces, and rebuild{})",
      model.scene_source, names, model.scene_source, allow_non_white ? "" : ", or pass --allow-non-white");
  if (!allow_non_white) throw std::runtime_error(message);
  Log()->warn("{}", message);
}

// "U0,V0,U1,V1,ALBEDO": model pixels u in [U0, U1), v in [V0, V1) of known
// albedo -> kept-pixel indices.
void ParseReferencePatch(const std::string& spec, const Transport& t, AlbedoScale* scale) {
  std::vector<double> v;
  std::stringstream ss(spec);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      v.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw std::runtime_error(fmt::format("--reference-patch '{}': '{}' is not a number", spec, item));
    }
  }
  if (v.size() != 5)
    throw std::runtime_error(fmt::format("--reference-patch '{}': expected U0,V0,U1,V1,ALBEDO (model pixels)", spec));
  const int u0 = static_cast<int>(v[0]), v0 = static_cast<int>(v[1]), u1 = static_cast<int>(v[2]),
            v1 = static_cast<int>(v[3]);
  if (!(u0 >= 0 && v0 >= 0 && u1 > u0 && v1 > v0 && u1 <= t.image_width && v1 <= t.image_height))
    throw std::runtime_error(fmt::format("--reference-patch '{}': the rectangle must lie within the {}x{} model image",
                                         spec, t.image_width, t.image_height));
  scale->albedo = v[4];
  scale->patch.clear();
  for (int row = v0; row < v1; ++row)
    for (int col = u0; col < u1; ++col) {
      const auto it = std::lower_bound(t.kept_pixels.begin(), t.kept_pixels.end(), row * t.image_width + col);
      if (it != t.kept_pixels.end() && *it == row * t.image_width + col)
        scale->patch.push_back(static_cast<int>(it - t.kept_pixels.begin()));
    }
  if (scale->patch.empty())
    throw std::runtime_error(fmt::format("--reference-patch '{}': no kept model pixel lies in it", spec));
}

// An albedo in model-image space (as -o writes it) at the kept pixels.
Eigen::VectorXd ReadInitialAlbedo(const std::string& path, const Transport& t) {
  const EnvImage image = ReadExr(path);
  if (image.width != t.image_width || image.height != t.image_height || image.channels != 1)
    throw std::runtime_error(fmt::format("--initial '{}': {}x{} with {} channels, the model image is {}x{} with 1",
                                         path, image.width, image.height, image.channels, t.image_width,
                                         t.image_height));
  Eigen::VectorXd albedo(static_cast<Eigen::Index>(t.kept_pixels.size()));
  for (size_t i = 0; i < t.kept_pixels.size(); ++i) {
    const int p = t.kept_pixels[i];
    const float a = image.data[static_cast<size_t>(p)];
    if (!(std::isfinite(a) && a >= 0))
      throw std::runtime_error(fmt::format("--initial '{}': pixel ({}, {}) holds {}, not a finite albedo >= 0", path,
                                           p % t.image_width, p / t.image_width, a));
    albedo[static_cast<Eigen::Index>(i)] = a;
  }
  return albedo;
}

void WriteAlbedo(const std::string& path, const Model& white, const AlbedoResult& r,
                 const std::map<std::string, std::string>& attributes) {
  WriteAlbedoImage(path, white.transport, r.albedo, r.fitted, attributes);
}

// Channel mean of a [texels x C] env estimate.
Eigen::VectorXd Grey(const Eigen::MatrixXd& x) { return x.rowwise().mean(); }

// The HDRI at `path` at the model's env resolution, luminance at the kept texels.
Eigen::VectorXd TrueEnvAtKeptTexels(const Transport& t, const std::string& path) {
  const Eigen::MatrixXd rgb = EnvImageToKept(t, LoadHdriAsEnv(path, t.grid.height, t.grid.width));
  if (rgb.cols() != 3) return rgb.rowwise().mean();
  return kLuminanceR * rgb.col(0) + kLuminanceG * rgb.col(1) + kLuminanceB * rgb.col(2);
}

// The evaluation against a model of the true scene (same geometry and seed):
// albedo error after the scale fit, and env maps against the true model's
// and (with --truth-env) against the true skies. The true factor is
// RowAlbedoRatio(truth_white, truth): the input model's own rows unless
// --truth-white names the direct white model (for an input model whose rows
// are not white and direct, e.g. grey with a bounce pass). Comparisons that
// need the same kept texels are left out when the two models' differ.
void CompareWithTruth(const AlbedoCommandOptions& o, const Model& white, const Model& base,
                      const std::vector<AlbedoFrame>& frames, const AlbedoResult& r,
                      const NonNegativeOptions& solver) {
  const Model truth = LoadModel(o.truth_model);
  const Eigen::VectorXd true_albedo =
      o.truth_white.empty() ? RowAlbedoRatio(white, truth) : RowAlbedoRatio(LoadModel(o.truth_white), truth);
  if (true_albedo.size() != r.albedo.size())
    throw std::runtime_error(fmt::format("--truth-model keeps {} pixels, the model {}", true_albedo.size(),
                                         r.albedo.size()));
  // r.env is on base's texels (the input model's, or a rebuild's).
  const bool same_texels = truth.transport.kept_texels == white.transport.kept_texels &&
                           base.transport.kept_texels == white.transport.kept_texels;
  std::optional<Model> env_truth_model;
  if (!o.truth_env_model.empty()) env_truth_model = LoadModel(o.truth_env_model);
  const Model* env_truth = env_truth_model ? &*env_truth_model : &truth;
  const double albedo_error = RelativeRmsAfterScale(r.albedo, true_albedo, r.fitted);
  const Eigen::VectorXd uniform = Eigen::VectorXd::Ones(true_albedo.size());
  const double uniform_error = RelativeRmsAfterScale(uniform, true_albedo, r.fitted);
  std::printf("truth %s: albedo relative RMS after the scale fit %.4f (a uniform albedo: %.4f) over %d fitted pixels\n",
              o.truth_model.c_str(), albedo_error, uniform_error,
              static_cast<int>(std::count(r.fitted.begin(), r.fitted.end(), 1)));
  if (!same_texels)
    std::printf("  (the true model keeps %zu texels, the model %zu: no oracle and no map-to-map comparison)\n",
                truth.transport.kept_texels.size(), white.transport.kept_texels.size());
  double worst = 0, worst_white = 0, worst_ratio = 0, worst_white_ratio = 0, worst_env_model = -1;
  // The oracle: step (b) once with the true model's env maps, the best the
  // per-pixel fit can do when the lightings are right (what is left is model
  // error: interreflections, the env map's resolution, noise).
  Eigen::VectorXd num = Eigen::VectorXd::Zero(true_albedo.size()), den = num;
  for (size_t k = 0; k < frames.size(); ++k) {
    Eigen::MatrixXd x_true, x_white;
    NonNegativeReport report;
    if (!EstimateNonNegative(truth, frames[k].y, frames[k].valid, solver, &x_true, &report).ok() ||
        !EstimateNonNegative(white, frames[k].y, frames[k].valid, solver, &x_white, &report).ok())
      throw std::runtime_error(fmt::format("frame {}: the comparison solve failed", k));
    if (same_texels) {
      const Eigen::MatrixXd shading = (white.transport.A[0] * x_true.cast<float>()).cast<double>();
      for (Eigen::Index i = 0; i < num.size(); ++i)
        if (frames[k].valid.empty() || frames[k].valid[static_cast<size_t>(i)]) {
          num[i] += frames[k].y.row(i).cast<double>().dot(shading.row(i));
          den[i] += shading.row(i).squaredNorm();
        }
      const double e = RelativeRmsAfterScale(Grey(r.env[k]), Grey(x_true), {});
      const double e_white = RelativeRmsAfterScale(Grey(x_white), Grey(x_true), {});
      worst = std::max(worst, e);
      worst_white = std::max(worst_white, e_white);
      std::printf("  frame %zu: env relative RMSE after the scale fit against the true-albedo model %.4f "
                  "(white model: %.4f)\n",
                  k, e, e_white);
    }
    if (!o.truth_env.empty()) {
      // Against the sky itself: the estimate's error over the true-albedo model's.
      Eigen::MatrixXd x_sky_model = x_true;
      if (env_truth != &truth &&
          !EstimateNonNegative(*env_truth, frames[k].y, frames[k].valid, solver, &x_sky_model, &report).ok())
        throw std::runtime_error(fmt::format("frame {}: the --truth-env-model solve failed", k));
      const double s_est = RelativeRmsAfterScale(Grey(r.env[k]), TrueEnvAtKeptTexels(base.transport, o.truth_env[k]), {});
      const double s_true =
          RelativeRmsAfterScale(Grey(x_sky_model), TrueEnvAtKeptTexels(env_truth->transport, o.truth_env[k]), {});
      const double s_white = RelativeRmsAfterScale(Grey(x_white), TrueEnvAtKeptTexels(white.transport, o.truth_env[k]), {});
      worst_ratio = std::max(worst_ratio, s_est / s_true);
      worst_white_ratio = std::max(worst_white_ratio, s_white / s_true);
      std::printf("  frame %zu: env relative RMSE against the true sky '%s' %.4f (true-albedo model %.4f, input model "
                  "with its own albedo %.4f): %.3f x the true-albedo model's\n",
                  k, o.truth_env[k].c_str(), s_est, s_true, s_white, s_est / s_true);
      // Map to map against the --truth-env-model's own estimate, when the
      // texels agree (the rebuild against a true model with bounces).
      if (env_truth != &truth && env_truth->transport.kept_texels == base.transport.kept_texels) {
        const double e = RelativeRmsAfterScale(Grey(r.env[k]), Grey(x_sky_model), {});
        worst_env_model = std::max(worst_env_model, e);
        std::printf("  frame %zu: env relative RMSE after the scale fit against the --truth-env-model's map %.4f\n", k,
                    e);
      }
    }
  }
  const double oracle_error =
      same_texels ? RelativeRmsAfterScale(num.cwiseQuotient(den.cwiseMax(1e-300)), true_albedo, r.fitted) : -1;
  std::printf("truth summary: albedo_rel_rms %.4f uniform_rel_rms %.4f oracle_rel_rms %.4f env_rel_rmse_max %.4f "
              "white_env_rel_rmse_max %.4f\n",
              albedo_error, uniform_error, oracle_error, worst, worst_white);
  if (!o.truth_env.empty())
    std::printf("truth sky summary: env_vs_sky_ratio_max %.4f white_env_vs_sky_ratio_max %.4f "
                "env_vs_env_model_rel_rmse_max %.4f\n",
                worst_ratio, worst_white_ratio, worst_env_model);
  if (!o.truth_out.empty()) {
    AlbedoResult t = r;
    t.albedo = true_albedo;
    WriteAlbedo(o.truth_out, white, t, {{"kind", "true albedo factor (row sums of the true model / the white model)"}});
    std::printf("wrote %s: the true albedo factor\n", o.truth_out.c_str());
  }
}

// One step of the outer loop (docs/ALBEDO.md, "Rebuilding the transport"):
// the model's own scene, with the albedo estimate on every point a bounce
// reaches (Scene::bounce_albedo) and at least one bounce, built anew. The
// first hits keep the scene's uniform albedo, so the alternation goes on
// scaling rows, which now carry the bounce light of the estimated
// surroundings instead of uniform ones.
Model RebuildWithAlbedo(const Model& input, const AlbedoResult& r, const AlbedoCommandOptions& o, int round,
                        int* bounces) {
  Scene scene = LoadScene(input.scene_source);
  if (scene.hash != input.scene_hash)
    throw std::runtime_error(fmt::format(
        "--rebuilds: scene '{}' changed since model '{}' was built (hash {} -> {}): rebuild the model first",
        input.scene_source, o.model, input.scene_hash, scene.hash));
  if (scene.model.bounces == 0) scene.model.bounces = o.rebuild_bounces;
  // The bounce term's own noise is a model error in every row that the
  // per-pixel factor absorbs (4 paths: 5.3%, 16: 4.3%, docs/ALBEDO.md).
  scene.model.indirect_samples = std::max(scene.model.indirect_samples, o.rebuild_indirect_samples);
  *bounces = scene.model.bounces;
  auto map = std::make_shared<PixelAlbedoMap>();
  map->width = input.transport.image_width;
  map->height = input.transport.image_height;
  map->albedo.assign(static_cast<size_t>(map->width) * map->height, std::numeric_limits<float>::quiet_NaN());
  for (size_t i = 0; i < input.transport.kept_pixels.size(); ++i)
    if (r.fitted[i]) map->albedo[static_cast<size_t>(input.transport.kept_pixels[i])] = static_cast<float>(r.albedo[static_cast<Eigen::Index>(i)]);
  scene.bounce_albedo = map;
  Transport transport =
      BuildTransport(scene, MakeProgressPrinter(fmt::format("rebuild {}/{}", round, o.rebuilds), "px", o.quiet));
  if (transport.kept_pixels != input.transport.kept_pixels)
    throw std::runtime_error(fmt::format("--rebuilds: the rebuilt transport of '{}' keeps {} pixels, the model {}",
                                         input.scene_source, transport.kept_pixels.size(), input.kept_pixels()));
  Model model = BuildModel(std::move(transport), scene);
  model.scene_hash = input.scene_hash;
  return model;
}

int RunAlbedo(const AlbedoCommandOptions& o) {
  const Model white = LoadModel(o.model);
  CheckUniformScene(white, o.allow_non_white);
  AlbedoOptions options = o.albedo;
  if (!o.reference_patch.empty()) ParseReferencePatch(o.reference_patch, white.transport, &options.scale);
  if (!o.initial.empty()) options.initial = ReadInitialAlbedo(o.initial, white.transport);
  std::vector<AlbedoFrame> frames;
  for (const std::string& path : o.frames) {
    const ModelFrame frame = LoadFrameForModel(white, path);
    if (frame.invalid_model > 0)
      Log()->warn("frame '{}': {} model pixels excluded ({} saturated and {} invalid native pixels)", path,
                  frame.invalid_model, frame.saturated_native, frame.invalid_native);
    AlbedoFrame f;
    f.y = GatherKeptPixels(white.transport, frame, &f.valid);
    // Linear EXR frames get no saturation test, and a clipped pixel reads
    // the same whatever its albedo: flattened patches in the estimate.
    const float peak = f.y.maxCoeff();
    const Eigen::Index at_peak = (f.y.array() >= 0.999f * peak).rowwise().any().count();
    if (peak > 0 && at_peak > f.y.rows() / 100)
      Log()->warn("frame '{}': {} of {} kept pixels sit at its largest value {:.4g}: clipped? Clipped pixels bias "
                  "the albedo; expose the frames lower",
                  path, at_peak, f.y.rows(), peak);
    frames.push_back(std::move(f));
  }
  const auto start = std::chrono::steady_clock::now();
  AlbedoResult r = EstimateAlbedo(white, frames, options);
  // `base`: the model whose rows the final albedo scales (the input, or the
  // last rebuild).
  std::optional<Model> rebuilt;
  for (int round = 1; round <= o.rebuilds; ++round) {
    const int updates = r.iterations;
    const double mean = r.mean_albedo;
    int bounces = 0;
    rebuilt = RebuildWithAlbedo(white, r, o, round, &bounces);
    options.initial = r.albedo;
    const Eigen::VectorXd previous = r.albedo;
    r = EstimateAlbedo(*rebuilt, frames, options);
    std::printf("  rebuild %d/%d (%d bounces): after %d updates (mean %.4f), %d more; relative change of the "
                "albedo %.3g\n",
                round, o.rebuilds, bounces, updates, mean, r.iterations,
                (r.albedo - previous).norm() / std::max(previous.norm(), 1e-300));
  }
  const Model& base = rebuilt ? *rebuilt : white;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (r.similar_lightings)
    Log()->warn("the {} lightings are too similar to tell albedo from shading: lighting diversity {:.3g} "
                "(sqrt(lambda2 / lambda1) of the Gram matrix of the frames' model shadings A x_k; 0 = proportional lightings) is below {:.3g}; "
                "use frames under clearly different skies",
                frames.size(), r.lighting_diversity, options.min_lighting_diversity);
  for (size_t k = 0; k < r.env_reports.size(); ++k)
    if (!r.env_reports[k].converged)
      Log()->warn("frame {}: the final env solve stopped at the ADMM iteration cap ({})", k,
                  r.env_reports[k].iterations);
  const int fitted = static_cast<int>(std::count(r.fitted.begin(), r.fitted.end(), 1));
  std::map<std::string, std::string> attributes = MapAttributes(white, "albedo");
  attributes["albedo_mean"] = fmt::format("{:.6g}", r.mean_albedo);
  attributes["albedo_convention"] =
      options.scale.patch.empty() ? "mean over fitted pixels" : "mean over the reference patch " + o.reference_patch;
  attributes["albedo_iterations"] = std::to_string(r.iterations);
  attributes["albedo_frames"] = std::to_string(frames.size());
  attributes["albedo_rebuilds"] = std::to_string(o.rebuilds);
  WriteAlbedo(o.output, base, r, attributes);
  std::string changes;
  for (double c : r.changes) changes += fmt::format("{}{:.2g}", changes.empty() ? "" : ", ", c);
  std::printf("wrote %s and %s (%zu frames, %.1f s)\n", o.output.c_str(), PreviewPathFor(o.output).c_str(),
              frames.size(), seconds);
  std::printf("  %d albedo updates (%s), relative changes %s\n", r.iterations,
              r.converged ? fmt::format("stopped: change below {:.1e}", options.tolerance).c_str()
                          : "stopped at the iteration count",
              changes.c_str());
  std::printf("  fitted %d of %d kept pixels (%d clamped at %.2f, %d at %.2f); the others set to the mean\n", fitted,
              white.kept_pixels(), r.clamped_low, options.min_albedo, r.clamped_high, options.max_albedo);
  std::printf("  scale: %s = %.4g (last update scaled by %.4g); env maps are %.4g x the white model's\n",
              options.scale.patch.empty() ? "mean albedo of the fitted pixels" : "mean albedo of the reference patch",
              options.scale.albedo, r.scale, r.env_gain);
  std::printf("  lighting diversity %.3g%s\n", r.lighting_diversity, r.similar_lightings ? " (too similar)" : "");
  if (!o.model_out.empty()) {
    Model out = r.model;
    // Not the scene's own model: `umbra build` must never take it as up to date.
    out.scene_hash = white.scene_hash + "+albedo";
    SaveModel(out, o.model_out);
    std::printf("wrote %s: the model with A's rows scaled by the albedo (%s)\n", o.model_out.c_str(),
                out.factor_note.c_str());
  }
  if (!o.env_out.empty()) {
    fs::create_directories(o.env_out);
    for (size_t k = 0; k < r.env.size(); ++k) {
      const std::string path = (fs::path(o.env_out) / fmt::format("env_{}.exr", k)).string();
      const EnvImage map = KeptToEnvImage(base.transport, r.env[k]);
      WriteEnvExr(path, map, MapAttributes(r.model, "absolute"));
      WriteEnvPreviewPng(PreviewPathFor(path), map, PreviewKind::kAbsolute);
    }
    std::printf("wrote %zu env maps to %s\n", r.env.size(), o.env_out.c_str());
  }
  if (!o.truth_env.empty() && o.truth_env.size() != frames.size())
    throw std::runtime_error(fmt::format("--truth-env: {} HDRIs for {} frames (one per frame, in order)",
                                         o.truth_env.size(), frames.size()));
  if (!o.truth_model.empty())
    CompareWithTruth(o, white, base, frames, r, options.solver);
  return 0;
}

}  // namespace

void AddAlbedoCommands(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<AlbedoCommandOptions>();
  auto* a = app.add_subcommand("albedo",
                               "per-pixel albedo of a white-albedo model from K >= 2 frames under different lightings");
  a->add_option("model", o->model, "model built with albedo 1 on every surface")->required();
  a->add_option("frames", o->frames, "frames under different lightings (at least 2)")->required();
  a->add_option("-o,--output", o->output, "albedo EXR in model-image space (a PNG preview is written next to it)")
      ->required();
  a->add_option("--model-out", o->model_out, "also write the model with A's rows scaled by the albedo");
  a->add_option("--env-out", o->env_out, "also write each frame's env map (DIR/env_K.exr)");
  a->add_option("--iterations", o->albedo.iterations, "at most this many albedo updates (default 30; --tolerance stops earlier)")->check(CLI::PositiveNumber);
  a->add_option("--tolerance", o->albedo.tolerance, "stop earlier when the relative change of the albedo is below this")
      ->check(CLI::Range(0.0, 1.0));
  a->add_option("--mean-albedo", o->albedo.scale.albedo, "scale convention: mean albedo of the fitted pixels")
      ->check(CLI::Range(1e-6, 1.0));
  a->add_option("--reference-patch", o->reference_patch,
                "scale convention instead: U0,V0,U1,V1,ALBEDO, model pixels [U0,U1) x [V0,V1) of known albedo")
      ->excludes("--mean-albedo");
  a->add_option("--prior-weight", o->albedo.prior_weight, "ridge towards the mean, relative to the mean shading")
      ->check(CLI::NonNegativeNumber);
  a->add_option("--relaxation", o->albedo.relaxation, "over-relaxation of the albedo updates after the first (1 = none)")
      ->check(CLI::Range(1.0, 3.0));
  a->add_option("--truth-model", o->truth_model,
                "evaluate against a model built from the true scene (same geometry and seed)");
  a->add_option("--truth-out", o->truth_out, "with --truth-model: also write the true albedo factor as an EXR");
  a->add_option("--truth-white", o->truth_white,
                "with --truth-model: the direct white model to form the true factor with (default: the model)")
      ->needs("--truth-model")
      ->check(CLI::ExistingFile);
  a->add_option("--truth-env-model", o->truth_env_model,
                "with --truth-env: the true-albedo model the sky comparison is against (default: --truth-model)")
      ->needs("--truth-model")
      ->check(CLI::ExistingFile);
  a->add_option("--truth-env", o->truth_env,
                "with --truth-model: each frame's HDRI, in order: env maps compared with the true sky too")
      ->needs("--truth-model")
      ->check(CLI::ExistingFile);
  a->add_option("--initial", o->initial,
                "start from this albedo (an EXR as -o writes it, e.g. an earlier estimate) instead of a uniform one")
      ->check(CLI::ExistingFile);
  a->add_option("--rebuilds", o->rebuilds,
                "rebuild the transport this many times with the estimate as the albedo the bounces reach, "
                "estimating again after each (default 0)")
      ->check(CLI::Range(0, 5));
  a->add_option("--rebuild-bounces", o->rebuild_bounces,
                "bounces of the rebuilds when the model's scene has none (default 2)")
      ->check(CLI::Range(1, 3));
  a->add_option("--rebuild-indirect-samples", o->rebuild_indirect_samples,
                "continuation paths per sub-pixel point in the rebuilds, at least (default 16)")
      ->check(CLI::Range(1, 256));
  a->add_flag("-q,--quiet", o->quiet, "no progress bar for the rebuilds");
  a->add_flag("--allow-non-white", o->allow_non_white, "warn instead of refusing a model not built with albedo 1");
  a->callback([o, &run] { run = [o] { return RunAlbedo(*o); }; });
}

}  // namespace umbra
