#include "daemon/pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <type_traits>
#include <variant>

#include "daemon/outputs.h"
#include "daemon/pipeline/albedo_refresh.h"
#include "daemon/pipeline/capture.h"
#include "estimator/conventions.h"
#include "io/model_file.h"
#include "io/model_images.h"
#include "io/scene_file.h"

namespace umbra {
namespace fs = std::filesystem;
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

namespace {

// Cameras of one model file in one process hold one A (71 MB for the demo):
// a model loaded again finds the first one's matrices by the file's
// checksum and takes them instead of its own copy (Transport's matrices are
// shared copy-on-write, and no stage writes them). The registry does not
// keep them alive: when the last camera of a model goes, so does its A.
Model LoadSharedModel(const std::string& path) {
  Model model = LoadModel(path, /*derive_compact=*/false);
  if (model.content_hash == 0 || model.transport.A.empty()) return model;
  static std::mutex mutex;
  static std::map<std::uint64_t, std::weak_ptr<std::vector<Eigen::MatrixXf>>> loaded;
  const std::lock_guard<std::mutex> lock(mutex);
  std::weak_ptr<std::vector<Eigen::MatrixXf>>& entry = loaded[model.content_hash];
  if (TransportMatrices::Storage held = entry.lock(); held && held->size() == model.transport.A.size()) {
    bool same_shape = true;
    for (size_t c = 0; c < held->size(); ++c)
      same_shape = same_shape && (*held)[c].rows() == model.transport.A[c].rows() &&
                   (*held)[c].cols() == model.transport.A[c].cols();
    if (same_shape) {
      model.transport.A = TransportMatrices::FromStorage(std::move(held));
      Log()->info("model '{}': transport shared with another camera of this model file", path);
      return model;
    }
  }
  entry = model.transport.A.WeakHandle();
  return model;
}

// The 16-bit copy of A only where the solve will use it (ResolvePrecision:
// rcond >= kFixed16Rcond): elsewhere it would cost a tenth of a second at
// every start and half of A's memory for nothing.
Model WithCompactTransportIfUsed(Model model) {
  bool used = false;
  for (const ChannelSystem& s : model.systems) used = used || s.factor.rcond >= kFixed16Rcond;
  if (used && model.compact_a.empty()) model.DeriveCompactTransport();
  if (!used) model.compact_a.clear();
  return model;
}

// The camera's lambdas (config.h `regularization`) where they differ from
// the model's: B re-formed and factored at them (the model file stays as built).
Model WithCameraRegularization(Model model, const CameraConfig& camera,
                               const std::function<void(const std::string&)>& say) {
  Regularization reg = model.regularization;
  if (camera.lambda_s >= 0) reg.lambda_s = camera.lambda_s;  // < 0: the model's (`umbra replay --lambdas scene`)
  if (camera.lambda_r >= 0) reg.lambda_r = camera.lambda_r;
  if (reg.lambda_s == model.regularization.lambda_s && reg.lambda_r == model.regularization.lambda_r)
    return WithCompactTransportIfUsed(std::move(model));
  const auto start = std::chrono::steady_clock::now();
  const Regularization scene = model.regularization;
  model = WithRegularization(std::move(model), reg);  // the config check keeps the lambdas valid
  say(fmt::format("solving at lambda_s {:g}, lambda_r {:g} (the config's regularization; the scene's are {:g}, {:g}): "
                  "refactored in {:.2f} s, {}",
                  reg.lambda_s, reg.lambda_r, scene.lambda_s, scene.lambda_r,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), model.factor_note));
  return WithCompactTransportIfUsed(std::move(model));
}

}  // namespace

std::string SceneModelPath(const CameraConfig& camera, const std::string& state_dir) {
  return camera.model.empty() ? (fs::path(state_dir) / "model.umbramdl").string() : camera.model;
}

Model LoadOrBuildModel(const CameraConfig& camera, const std::string& state_dir,
                       const std::function<void(const std::string&)>& progress) {
  auto say = [&](const std::string& s) {
    Log()->info("camera '{}': {}", camera.name, s);
    if (progress) progress(s);
  };
  const std::string path = SceneModelPath(camera, state_dir);
  if (camera.scene.empty()) {
    say("loading model '" + path + "'");
    return WithCameraRegularization(LoadSharedModel(path), camera, say);
  }
  const Scene scene = LoadScene(camera.scene);
  if (camera.albedo.refresh) {
    const std::vector<std::string> bad = NonUniformAlbedoSurfaces(scene);
    if (!bad.empty()) {
      const std::string names = fmt::format("{}", fmt::join(bad, ", "));
      throw std::runtime_error(fmt::format(
          "albedo.refresh needs a scene with one uniform albedo on every surface (1, or one grey value with "
          "bounces; the refresh estimates the rest), but surfaces {} of '{}' break it: set `albedo: 1` on every "
          "surface or turn the refresh off",
          names, camera.scene));
    }
    const std::string refreshed = AlbedoRefresher::ModelPath(state_dir);
    if (fs::exists(refreshed)) {
      try {
        Model model = LoadSharedModel(refreshed);
        if (model.scene_hash == scene.hash + "+albedo") {
          say("loading the refreshed albedo model '" + refreshed + "' (of '" + camera.scene + "')");
          return WithCameraRegularization(std::move(model), camera, say);
        }
        say("not using '" + refreshed + "': it was made from another version of '" + camera.scene +
            "' (the next refresh replaces it)");
      } catch (const ModelFileError& e) {
        say(std::string("not using the refreshed albedo model: ") + e.what());
      }
    }
  }
  std::string reason = "no model file yet";
  if (fs::exists(path)) {
    // Loaded once: the check of the scene hash is on the model in hand.
    say("loading model '" + path + "'");
    try {
      Model model = LoadSharedModel(path);
      if (ModelMatchesScene(model, scene.hash, &reason)) {
        say("model '" + path + "' is up to date with '" + camera.scene + "'");
        return WithCameraRegularization(std::move(model), camera, say);
      }
    } catch (const ModelFileError& e) {
      reason = e.what();
    }
  }
  say("building the model of '" + camera.scene + "' into '" + path + "': " + reason);
  int last_decile = -1;
  Transport transport = BuildTransport(scene, [&](std::uint64_t done, std::uint64_t total, double) {
    const int decile = total ? static_cast<int>(10 * done / total) : 10;
    if (decile != last_decile) {
      last_decile = decile;
      say(fmt::format("building transport: {}%", decile * 10));
    }
  });
  Model model = BuildModel(std::move(transport), scene);
  // Only the state directory is ours to create (it exists by now); a
  // configured model's directory must exist, else SaveModel names it.
  model.content_hash = SaveModel(model, path);
  say("model built: " + model.factor_note);
  return WithCameraRegularization(std::move(model), camera, say);
}

// ------------------------------------------------------------------ pipeline
namespace {

// Policy file: the reference frame's kept pixels (luminance for a one-channel model).
ReferenceStage MakeReferenceStage(const CameraConfig& camera, const Model& model) {
  if (camera.reference != ReferencePolicy::kFile)
    return ReferenceStage(ReferenceOptionsOf(camera), model.kept_pixels());
  const ModelFrame ref = LoadFrameForModel(model, camera.reference_file);
  std::vector<std::uint8_t> valid;
  Eigen::MatrixXf y = GatherKeptPixels(model.transport, ref, &valid);
  if (model.transport.channels == 1 && y.cols() == 3) y = Luminance(y);
  return ReferenceStage(ReferenceOptionsOf(camera), model.kept_pixels(), std::move(y), std::move(valid));
}

// The scales' share of the configured rate: with a coarse scale each gets
// half, so that the union of the two keeps the configured rate.
NullCalibrationOptions CalibrationOptionsOf(const CameraConfig& camera) {
  NullCalibrationOptions o = camera.calibration;
  o.false_alarm = camera.detection.false_alarm;  // one configured rate, whoever set it
  if (camera.coarse_smoothing_deg > 0) o.false_alarm /= 2;
  return o;
}

// The blobs of one scale's map, marked with its matched filter's sigma.
std::vector<Blob> AtScale(std::vector<Blob> blobs, double scale_deg) {
  for (Blob& b : blobs) b.scale_deg = scale_deg;
  return blobs;
}

}  // namespace

std::string DefaultCacheDirectory() {
  if (const char* d = std::getenv("UMBRA_CACHE_DIR")) return d;
  if (const char* d = std::getenv("CACHE_DIRECTORY"); d && *d) {
    const std::string all = d;  // systemd may list several, colon-separated: the first
    return all.substr(0, all.find(':'));
  }
  if (const char* d = std::getenv("XDG_CACHE_HOME"); d && *d) return (fs::path(d) / "umbra").string();
  if (const char* d = std::getenv("HOME"); d && *d) return (fs::path(d) / ".cache" / "umbra").string();
  return {};
}

CameraPipeline::CameraPipeline(const CameraConfig& camera, Model model, const std::string& noise_cache_dir)
    : camera_(camera),
      model_(std::move(model)),
      reference_(MakeReferenceStage(camera_, model_)),
      moved_(CameraMovedOptions{camera_.moved_check_every, camera_.moved_threshold_px, camera_.moved_compensate}),
      gain_(GainOptions{camera_.gain_compensate, camera_.rebaseline_fraction}),
      solve_(&model_, camera_.name, camera_.robust, camera_.robust_sigma),
      residual_(model_, camera_.unexplained),
      filter_(model_, camera_.smoothing_deg, camera_.filter, noise_cache_dir),
      calibration_(model_.kept_texels(), CalibrationOptionsOf(camera_), camera_.calibrate, camera_.null_guard_frames,
                   camera_.empirical_null),
      detect_(model_, camera_.detection),
      track_(camera_.events) {
  if (camera_.fps > 0) fps_ = camera_.fps;
  Log()->info("camera '{}': noise propagation ready in {:.0f} ms ({:.1f} MB, {}), condition estimate {:.3g}{}",
              camera_.name, 1000 * filter_.noise().build_seconds(), filter_.noise().bytes() / 1e6, filter_.noise_note(),
              model_.ConditionEstimate(),
              model_.ConditionEstimate() > 1e10 ? " (HIGH: raise regularization.lambda_r)" : "");
  if (model_.ConditionEstimate() > 1e10)
    Log()->warn("camera '{}': model condition estimate {:.3g} exceeds 1e10; maps will be noisy - raise "
                "regularization.lambda_r in the scene",
                camera_.name, model_.ConditionEstimate());
  if (camera_.coarse_smoothing_deg > 0) {
    // (cut at 2 sigma, not 3: a 60 deg support made S dx cost a third of the solve)
    coarse_filter_ = std::make_unique<FilterStage>(model_, camera_.coarse_smoothing_deg, camera_.filter,
                                                   noise_cache_dir, kCoarseCutSigmas);
    coarse_calibration_ = std::make_unique<CalibrationStage>(model_.kept_texels(), CalibrationOptionsOf(camera_),
                                                             camera_.calibrate, camera_.null_guard_frames,
                                                             camera_.empirical_null);
    Log()->info("camera '{}': coarse scale ({:g} deg) noise propagation ready in {:.0f} ms ({:.1f} MB, {})",
                camera_.name, camera_.coarse_smoothing_deg, 1000 * coarse_filter_->noise().build_seconds(),
                coarse_filter_->noise().bytes() / 1e6, coarse_filter_->noise_note());
  }
  SetUpNearField();
  // Everything that needs A's float entries is set up (B, the propagations,
  // the near-field model, which keeps reading them): the per-frame products
  // can use the 16-bit copy the solve already uses.
  if (near_) return;
  double megabytes = 0;
  for (const Eigen::MatrixXf& a : model_.transport.A) megabytes += static_cast<double>(a.size()) * sizeof(float) / 1e6;
  if (const std::string why = ReleaseFloatTransport(&model_); why.empty())
    Log()->info("camera '{}': float transport released ({:.1f} MB): per-frame products use its 16-bit copy",
                camera_.name, megabytes);
  else
    Log()->info("camera '{}': keeping the float transport ({:.1f} MB): {}", camera_.name, megabytes, why);
}

void CameraPipeline::SetUpNearField() {
  if (!camera_.near_field.enabled) return;
  auto off = [&](const std::string& why) {
    Log()->warn("camera '{}': near_field is enabled but off: {}", camera_.name, why);
  };
  if (camera_.scene.empty()) return off("no scene is configured (its geometry is needed)");
  if (model_.transport.channels != 1) return off("the model has colour channels (one-channel models only)");
  const auto start = std::chrono::steady_clock::now();
  try {
    const Scene scene = LoadScene(camera_.scene);
    std::string reason;
    if (!ModelMatchesScene(model_, scene.hash, &reason)) return off("the model is not the scene's: " + reason);
    near_ = std::make_unique<NearFieldModel>(model_, scene, camera_.near_field.model);
    if (!camera_.near_field.environment.empty()) {
      const EnvImage image = ReadExr(camera_.near_field.environment);
      if (image.height != model_.transport.grid.height || image.width != model_.transport.grid.width)
        throw std::runtime_error("near_field.environment '" + camera_.near_field.environment + "' is " +
                                 std::to_string(image.width) + " x " + std::to_string(image.height) +
                                 ", the model's env is " + std::to_string(model_.transport.grid.width) + " x " +
                                 std::to_string(model_.transport.grid.height));
      Eigen::MatrixXd x = EnvImageToKept(model_.transport, image);
      if (x.cols() == 3) x = (kLuminanceR * x.col(0) + kLuminanceG * x.col(1) + kLuminanceB * x.col(2)).eval();
      if (!x.allFinite() || x.minCoeff() < 0)
        throw std::runtime_error("near_field.environment '" + camera_.near_field.environment +
                                 "' has negative or non-finite texels");
      near_->SetEnvironment(x.leftCols(1) * camera_.near_field.environment_scale);
      near_environment_fixed_ = true;
    }
  } catch (const std::exception& e) {
    near_.reset();
    return off(std::string("it could not be set up: ") + e.what());
  }
  Log()->info("camera '{}': near field: capsule {:g} m x {:g} m, {:g}-{:g} m from the origin, {} footprint points "
              "per pixel traced in {:.0f} ms",
              camera_.name, camera_.near_field.model.height_m, 2 * camera_.near_field.model.radius_m,
              camera_.near_field.model.min_distance_m, camera_.near_field.model.max_distance_m,
              near_->points_per_pixel(), Ms(start));
}

void CameraPipeline::NearFieldOfReference() {
  if (!near_ || near_environment_fixed_) return;
  // The environment behind the reference: its absolute estimate (x >= 0), as `umbra estimate` makes it.
  const auto start = std::chrono::steady_clock::now();
  NonNegativeOptions options;
  options.max_iterations = 500;
  NonNegativeReport report;
  Eigen::MatrixXd x;
  const SolveStatus status =
      EstimateNonNegative(model_, reference_.reference(), reference_.reference_valid(), options, &x, &report);
  if (!status.ok() || !x.allFinite()) {
    Log()->warn("camera '{}': near field: the reference's environment could not be estimated ({}): no near fits "
                "until the next reference",
                camera_.name, status.message);
    near_->SetEnvironment(Eigen::MatrixXd::Zero(model_.kept_texels(), 1));
    return;
  }
  near_->SetEnvironment(x);
  Log()->info("camera '{}': near field: environment behind the reference estimated in {:.0f} ms ({} iterations{})",
              camera_.name, Ms(start), report.iterations, report.converged ? "" : ", not converged");
}

bool CameraPipeline::ApplyNearField(const SourceFrame& frame, const SolveOutcome& solved,
                                    const std::vector<std::uint8_t>& valid, const std::vector<Blob>& seed_blobs,
                                    double threshold_z, FrameResult& r, NearChange* accepted) {
  if (!near_ || near_weight_.size() != model_.kept_pixels() || solved.dy.cols() != 1) return false;
  // Seeds: the strongest blocked blob, and where a near occluder was last seen.
  std::vector<double> seeds;
  const Blob* strongest = nullptr;
  for (const Blob& b : seed_blobs)
    if (b.sign < 0 && (!strongest || b.score > strongest->score)) strongest = &b;
  if (frame.index - last_near_frame_ <= camera_.events.event_gap) seeds.push_back(last_near_azimuth_deg_);
  if (strongest && (seeds.empty() || AngularDistanceDeg(seeds[0], 0, strongest->azimuth_deg, 0) > 20))
    seeds.push_back(strongest->azimuth_deg);
  if (seeds.empty()) return false;
  const auto start = std::chrono::steady_clock::now();
  Eigen::VectorXd w = near_weight_;
  for (size_t i = 0; i < valid.size(); ++i)
    if (!valid[i]) w[static_cast<Eigen::Index>(i)] = 0;
  NearFieldFit fit;
  for (double seed : seeds) {
    // With gain compensation, g y_ref absorbed part of the change: the fit leaves a multiple of y_ref free.
    NearFieldFit f = near_->Fit(solved.dy, w, seed, camera_.gain_compensate ? &reference_.reference() : nullptr);
    if (f.ok && (!fit.ok || f.z_near > fit.z_near)) fit = std::move(f);
  }
  r.near_fitted = true;
  r.near_x_m = fit.x_m;
  r.near_y_m = fit.y_m;
  r.near_distance_m = fit.distance_m;
  r.near_azimuth_deg = fit.azimuth_deg;
  r.near_z = fit.z_near;
  r.near_z_distant = fit.z_distant;
  r.near_log_lr = fit.log_likelihood_ratio;
  r.near_amplitude = fit.amplitude;
  r.near_ms = Ms(start);
  if (!(fit.ok && fit.z_near >= threshold_z && fit.log_likelihood_ratio >= camera_.near_field.min_log_lr)) return false;
  // The change's own distant map: the filter integrates only what it leaves.
  Eigen::MatrixXf change = fit.change;
  const std::vector<std::uint8_t>& folded = solve_.folded();
  for (size_t i = 0; i < folded.size(); ++i)
    if (folded[i]) change.row(static_cast<Eigen::Index>(i)).setZero();
  Eigen::MatrixXd dx;
  if (!SolveDifferential(model_, change, valid, &dx).ok() || !dx.allFinite()) return false;
  r.near = true;
  last_near_frame_ = frame.index;
  last_near_azimuth_deg_ = fit.azimuth_deg;
  accepted->dy = std::move(change);
  accepted->dx = std::move(dx);
  {
    Blob& nb = accepted->blob;
    nb.near = true;
    nb.sign = -1;
    nb.azimuth_deg = fit.azimuth_deg;
    nb.elevation_deg = fit.elevation_deg;
    nb.extent_deg = fit.width_deg;
    nb.score = fit.z_near;
    nb.sum_z = -fit.z_near;
    nb.x_m = fit.x_m;
    nb.y_m = fit.y_m;
    nb.distance_m = fit.distance_m;
    nb.near_log_lr = fit.log_likelihood_ratio;
  }
  r.near_ms = Ms(start);
  return true;
}

std::vector<TrackEvent> CameraPipeline::EndAll(long frame, double time_s) { return track_.EndAll(frame, time_s); }

void CameraPipeline::ResetReference() {
  ++reference_generation_;
  reference_.Reset();
  filter_.Reset();
  moved_.Reset();
  solve_.Restore();
  calibration_.Reset();  // a new reference, new null maps (the light or the view changed)
  filter_.SetReferenceMap({});  // (MapOfReference sets the new one)
  if (coarse_filter_) {
    coarse_filter_->SetReferenceMap({});
    coarse_filter_->Reset();
    coarse_calibration_->Reset();
  }
  unexplained_open_ = false;
  explained_run_ = 0;
  unexplained_run_ = 0;
}

PipelineView CameraPipeline::View() const {
  PipelineView v;
  v.model = &model_;
  v.counters = &counters_;
  v.events_open = events_open();
  v.camera_moved = camera_moved();
  v.filter_latency_s = filter_latency_s();
  v.noise_sigma = noise_sigma();
  v.calibration = calibration();
  return v;
}

FrameResult& CameraPipeline::Invalid(FrameResult& r, std::string why) {
  r.kind = FrameResult::Kind::kInvalid;
  r.invalid_reason = std::move(why);
  ++counters_.frames_invalid;
  return r;
}

void CameraPipeline::CollectReference(const SourceFrame& frame, const PreparedFrame& p, FrameResult& r) {
  moved_.Collect(frame.image);
  ++counters_.frames_reference;
  r.kind = FrameResult::Kind::kReference;
  if (reference_.Collect(p.y, p.valid, fps_)) FinishReference();
}

void CameraPipeline::RefreshVariances() {
  Eigen::VectorXd pixel_var = reference_.PixelVariance();
  const std::vector<std::uint8_t>& folded = solve_.folded();
  for (size_t i = 0; i < folded.size(); ++i)
    if (folded[i]) pixel_var[static_cast<Eigen::Index>(i)] = 0;  // zeroed in every dy
  Eigen::VectorXd var_frame, var_common;
  // The map's variance from what reaches the solve: the robust per-pixel
  // variance times its tail factor (measured on the reference's cleaned
  // differences). The clip and the residual test keep the robust scale.
  const bool tails = tail_factor_.size() == pixel_var.size();
  const Eigen::VectorXd map_pixel_var = tails ? Eigen::VectorXd(pixel_var.cwiseProduct(tail_factor_)) : pixel_var;
  reference_.TexelVariances(filter_.noise(), map_pixel_var, &var_frame, &var_common);
  filter_.SetVariances(std::move(var_frame), std::move(var_common));
  if (coarse_filter_) {
    reference_.TexelVariances(coarse_filter_->noise(), map_pixel_var, &var_frame, &var_common);
    coarse_filter_->SetVariances(std::move(var_frame), std::move(var_common));
  }
  solve_.SetPixelVariance(pixel_var * reference_.DifferenceVarianceFactor());  // Var(dy_i), for the robust step
  residual_.SetPixelVariance(pixel_var * reference_.DifferenceVarianceFactor());
  if (near_) {
    near_weight_ = Eigen::VectorXd::Zero(pixel_var.size());
    for (Eigen::Index i = 0; i < pixel_var.size(); ++i) {
      const double v = pixel_var[i] * reference_.DifferenceVarianceFactor() * (tails ? tail_factor_[i] : 1.0);
      if (v > 0 && std::isfinite(v)) near_weight_[i] = 1 / v;
    }
  }
  std::vector<double> sig(pixel_var.size());
  for (Eigen::Index i = 0; i < pixel_var.size(); ++i) sig[i] = std::sqrt(std::max(0.0, pixel_var[i]));
  std::nth_element(sig.begin(), sig.begin() + sig.size() / 2, sig.end());
  sigma_median_ = sig.empty() ? 0 : sig[sig.size() / 2];
}

void CameraPipeline::FinishReference() {
  ++reference_generation_;
  moved_.Finish();
  if (const ShiftNull& null = moved_.null(); null.frames > 0)
    Log()->info("camera '{}': camera-moved check: the reference frames' own shifts are {:.3g} px RMS (peak response "
                "{:.3g}; registered {:.3g} px RMS): a move is a sharp shift beyond {:.3g} px",
                camera_.name, null.rms_shift_px, null.median_response, null.register_rms_px, null.threshold_px);
  // (lag compares with ever-changing frames: its exclusions stay per frame)
  if (camera_.reference != ReferencePolicy::kLag) solve_.Fold(reference_.base_valid());
  tail_factor_.resize(0);
  solve_.SetClipBias({});
  RefreshVariances();
  if (camera_.tail_factors) MeasureTailFactorsOfReference();
  MapOfReference();
  const int seeded = calibration_.Seed(reference_, solve_, filter_);
  if (coarse_filter_) coarse_calibration_->Seed(reference_, solve_, *coarse_filter_);
  NearFieldOfReference();
  if (residual_.MeasureNoise(reference_) > 0)
    Log()->info("camera '{}': residual test: noise kurtosis {:.2f} (3 = Gaussian); an image region where the map "
                "explains less than {:.0f}% of the change is an unexplained_change",
                camera_.name, residual_.kurtosis(), 100 * camera_.unexplained.max_explained);
  const CalibrationStatus cal = calibration();
  last_threshold_method_ = cal.method;
  Log()->info("camera '{}': reference ready after {} frames (policy {}); per-pixel noise shrunk to var = {:.3g} y + "
              "{:.3g} (median sigma {:.3g}); filter latency {:.2f} s; threshold |z| >= {:.2f} ({}, {} null maps of "
              "which {} leave-one-out; false alarms per map configured {:g}, measured {:.3g}; Bonferroni {:.2f}){}",
              camera_.name, reference_.collected(), ReferencePolicyName(camera_.reference),
              reference_.pixel_noise().slope(), reference_.pixel_noise().offset(), sigma_median_, filter_latency_s(),
              cal.threshold_z, cal.method, cal.maps, seeded, cal.configured_false_alarm, cal.measured_false_alarm,
              cal.bonferroni_z, CoarseNote(cal));
}

std::string CameraPipeline::CoarseNote(const CalibrationStatus& cal) const {
  if (!coarse_calibration_) return {};
  return fmt::format("; coarse scale ({:g} deg) |z| >= {:.2f} ({}), each scale at half the rate",
                     camera_.coarse_smoothing_deg, cal.coarse_threshold_z, cal.coarse_method);
}

CalibrationStatus CameraPipeline::calibration() const {
  CalibrationStatus s = calibration_.Status();
  if (!coarse_calibration_) return s;
  const CalibrationStatus c = coarse_calibration_->Status();
  s.configured_false_alarm = camera_.detection.false_alarm;
  s.measured_false_alarm += c.measured_false_alarm;
  s.coarse_threshold_z = c.threshold_z;
  s.coarse_null_sd = c.null_sd;
  s.coarse_method = c.method;
  return s;
}

void CameraPipeline::MapOfReference() {
  Eigen::VectorXd luminance;  // (empty: no uncompensated maps)
  if (camera_.gain_compensate &&
      (camera_.reference == ReferencePolicy::kFixed || camera_.reference == ReferencePolicy::kFile)) {
    Eigen::MatrixXd map;
    if (solve_.SolveLinear(reference_.reference(), reference_.reference_valid(), &map)) {
      luminance = map.cols() == 3 ? Eigen::VectorXd(map * Rec709Weights().cast<double>()) : Eigen::VectorXd(map.col(0));
    } else {
      Log()->warn("camera '{}': the reference frame's own map could not be solved: blobs are not tested against "
                  "the map without the gain compensation", camera_.name);
    }
  }
  filter_.SetReferenceMap(luminance);
  if (coarse_filter_) coarse_filter_->SetReferenceMap(luminance);
}

void CameraPipeline::MeasureTailFactorsOfReference() {
  Eigen::VectorXd dy_var = reference_.PixelVariance() * reference_.DifferenceVarianceFactor();
  const std::vector<std::uint8_t>& folded = solve_.folded();
  for (size_t i = 0; i < folded.size(); ++i)
    if (folded[i]) dy_var[static_cast<Eigen::Index>(i)] = 0;
  // The differences as the solve sees them (after its robust clip: an
  // isolated firefly is clipped, the rest of heavy-tailed noise is not).
  const std::vector<Eigen::MatrixXf> cleaned = solve_.CalibrateClip(reference_.LeaveOneOutFrames(), reference_.base_valid());
  const Transport& t = model_.transport;
  TailFactors tails = MeasureTailFactors(cleaned, t.kept_pixels, t.image_width, t.image_height, dy_var, kTailSignificance);
  if (tails.differences == 0) return;
  std::vector<double> f(tails.factor.data(), tails.factor.data() + tails.factor.size());
  std::sort(f.begin(), f.end());
  tail_factor_ = std::move(tails.factor);
  RefreshVariances();
  Log()->info("camera '{}': the reference's leave-one-out differences have {:.2f}x (median; 90% {:.2f}x, max {:.3g}x) "
              "the robust per-pixel variance (kurtosis {:.2f}): the map's variance uses them",
              camera_.name, f[f.size() / 2], f[f.size() * 9 / 10], f.back(), tails.kurtosis);
}

void CameraPipeline::LogCalibration(long frame) {
  const CalibrationStatus cal = calibration();
  if (cal.standardised != last_standardised_) {
    last_standardised_ = cal.standardised;
    if (cal.standardised)
      Log()->info("camera '{}': frame {}: empirical null from {:.0f} event-free maps: their z has sd {:.3g} about "
                  "each texel's mean (1 = the propagated variance is right) and texel offsets up to {:.3g}{}; maps are "
                  "standardised by it from now on and the threshold is refitted on standardised maps",
                  camera_.name, frame, cal.null_weight, cal.null_sd, cal.null_mean_max,
                  coarse_calibration_ ? fmt::format(" (coarse scale: sd {:.3g})", cal.coarse_null_sd) : std::string());
  }
  // On every change of method (the fit taking over) and every 1000 solved frames.
  if (cal.method == last_threshold_method_ && counters_.frames_solved % 1000 != 0) return;
  last_threshold_method_ = cal.method;
  Log()->info("camera '{}': frame {}: threshold |z| >= {:.2f} ({} over {} null maps); false alarms per map "
              "configured {:g}, measured {:.3g}{}",
              camera_.name, frame, cal.threshold_z, cal.method, cal.maps, cal.configured_false_alarm,
              cal.measured_false_alarm, CoarseNote(cal));
}

void CameraPipeline::NoteResidual(const ResidualCheck& check, const SourceFrame& frame, FrameResult& r) {
  r.residual_tested = check.tested;
  r.residual_q_dy = check.q_dy;
  r.residual_q_r = check.q_r;
  r.residual_region_ratio = check.region_ratio;
  r.residual_explained = check.explained;
  r.residual_score = check.score;
  r.unexplained = check.unexplained;
  if (check.unexplained) {
    explained_run_ = 0;
    ++unexplained_run_;
    r.residual_regions = check.regions;
    // A change in the scene lasts; a cluster of noise does not come back in
    // the next frame: the event waits for min_frames in a row.
    if (!unexplained_open_ && unexplained_run_ >= camera_.unexplained.min_frames) {
      unexplained_open_ = true;
      r.unexplained_started = true;
      Log()->info("camera '{}': frame {}: a change the environment does not explain ({} image region(s), the "
                  "strongest at {:.3g} times the noise, {:.0f}% explained): occluder blobs withheld",
                  camera_.name, frame.index, check.regions.size(), check.region_ratio, 100 * check.explained);
    }
  } else {
    unexplained_run_ = 0;
    if (unexplained_open_ && ++explained_run_ >= camera_.events.event_gap) {
      unexplained_open_ = false;
      Log()->info("camera '{}': frame {}: the unexplained change is over ({} frames explained again)", camera_.name,
                  frame.index, explained_run_);
    }
  }
}

FrameResult CameraPipeline::Process(const SourceFrame& frame) {
  const auto start = std::chrono::steady_clock::now();
  FrameResult r;
  r.index = frame.index;
  r.timestamp_s = frame.timestamp_s;
  r.wall_time = frame.wall_time;
  ++counters_.frames_in;
  auto done = [&]() -> FrameResult& {
    r.total_ms = Ms(start);
    return r;
  };

  // preprocess (done already if the frame was prefetched)
  PreparedFrame p;
  std::string why;
  Prefetched ahead;
  if (!prefetched_.empty() && prefetched_.front().index == frame.index &&
      prefetched_.front().timestamp_s == frame.timestamp_s) {
    ahead = std::move(prefetched_.front());
    prefetched_.pop_front();
    p = std::move(ahead.prepared);
    why = std::move(ahead.why_invalid);
    const cv::Point2d undo = reference_.ready() ? moved_.compensation() : cv::Point2d(0, 0);
    if (ahead.usable && (undo.x != ahead.undo_x_px || undo.y != ahead.undo_y_px)) {
      // Prefetched before a check changed the compensation: prepared again
      // as the frame-by-frame path prepares it (its batch map then no longer applies).
      ahead.gain_known = false;
      ahead.usable = PrepareFrame(frame, &p, &why, /*check_timestamp=*/false);
    }
  } else {
    prefetched_.clear();  // not the frames Prefetch was given: its preprocessing order no longer holds
    ahead.usable = PrepareFrame(frame, &p, &why);
  }
  if (!ahead.usable) return Invalid(done(), std::move(why));
  // reference (and the noise model)
  if (!reference_.ready()) {
    CollectReference(frame, p, r);
    return done();
  }
  // has the camera moved?
  const ShiftCheck shift = moved_.Check(frame.image, camera_.name.c_str(), frame.index);
  r.shift_checked = shift.checked;
  r.shift_x = shift.shift_x_px;
  r.shift_y = shift.shift_y_px;
  if (shift.moved_now) {
    r.camera_moved = true;
    r.events = track_.EndAll(frame.index, frame.timestamp_s);
    offset_x_px_ += shift.shift_x_px;
    offset_y_px_ += shift.shift_y_px;
    last_offset_reminder_s_ = frame.timestamp_s;
    if (camera_.moved_resume) {  // a new reference on the new view: detect again rather than go blind
      r.moved_resumed = true;
      ResetReference();
      CollectReference(frame, p, r);
      return done();
    }
  }
  // While the view is off the model's, say so every 10 minutes (the maps are
  // made with a model that no longer fits it exactly).
  if (std::hypot(offset_x_px_, offset_y_px_) >= moved_threshold_px() && frame.timestamp_s - last_offset_reminder_s_ >= 600) {
    last_offset_reminder_s_ = frame.timestamp_s;
    Log()->warn("camera '{}': frame {}: the view is still ({:.2f}, {:.2f}) px off the model's since it moved: "
                "re-align the camera or re-fit the pose (umbra align) and restart",
                camera_.name, frame.index, offset_x_px_, offset_y_px_);
  }
  const Eigen::MatrixXf& ref = reference_.reference();
  const std::vector<std::uint8_t>& ref_valid = reference_.reference_valid();
  for (size_t i = 0; i < p.valid.size(); ++i) p.valid[i] = p.valid[i] && ref_valid[i];
  // gain
  // (measured already if the frame was solved ahead against this reference: the same inputs)
  const GainResult gain = ahead.gain_known && ahead.gain_generation == reference_generation_
                              ? ahead.gain
                              : MeasureGain(p.y, ref, p.valid, gain_);
  r.gain = gain.gain;
  if (gain.rebaseline) {  // a global light jump, not an occluder: re-baseline
    r.events = track_.EndAll(frame.index, frame.timestamp_s);
    r.rebaselined = true;
    ++counters_.rebaselines;
    Log()->info("camera '{}': frame {}: global brightness changed by a factor {:.3f} (more than {:.0f}%): "
                "re-baselining the reference",
                camera_.name, frame.index, r.gain, 100 * camera_.rebaseline_fraction);
    ResetReference();
    r.kind = FrameResult::Kind::kReference;
    return done();
  }
  // solve
  // A prefetched frame whose right-hand side is no longer the one it was
  // solved for (a noise refresh moved the clip) is solved again in one batch
  // with the other prefetched frames it affected, not each on its own.
  if (ahead.usable && !prefetched_.empty() && CanSolveAhead() && p.y.cols() == 1) {
    std::vector<std::uint8_t> valid = p.valid;
    int clipped = 0;
    const Eigen::MatrixXf dy = solve_.RightHandSide(p.y, ref, gain.applied, &valid, &clipped);
    const bool applies = ahead.solved && ahead.solve.version == solve_.version() &&
                         std::memcmp(ahead.solve.dy.data(), dy.data(), sizeof(float) * static_cast<size_t>(dy.rows())) == 0;
    if (!applies && dy.allFinite() && std::all_of(valid.begin(), valid.end(), [](std::uint8_t v) { return v != 0; })) {
      const Eigen::VectorXf first = dy.col(0);
      ahead.solved = SolveAhead(&first, &ahead.solve);
    }
  }
  const SolveOutcome solved = solve_.Solve(p.y, ref, gain.applied, &p.valid, ahead.solved ? &ahead.solve : nullptr);
  r.solve_ms = solved.solve_ms;
  r.batched = solved.batched;
  if (solved.batched) ++counters_.frames_batched;
  r.excluded_pixels = solved.excluded_pixels;
  if (!solved.ok) {
    r.kind = FrameResult::Kind::kFailed;
    r.invalid_reason = solved.failure;
    ++counters_.frames_failed;
    return done();
  }
  // residual: does the map explain the change?
  ResidualCheck residual = residual_.Test(solved.dy, solved.dx, p.valid);
  // near field, filter, detect, track
  const double threshold_z = calibration_.Threshold();
  r.threshold_z = threshold_z;
  const Eigen::VectorXd single_map = filter_.Smooth(solved.luminance);  // what filter_.Update returns
  std::vector<Blob> single =
      AtScale(detect_.Detect(single_map, filter_.single_frame_variance(), threshold_z), camera_.smoothing_deg);
  // A near occluder (near_field), fitted before the temporal filter, seeded
  // by this frame's single map and the filtered map as of the last frame:
  // if accepted, the filter integrates only what the near change leaves,
  // the frame's occluder blob is the near one, and its shadow crossing the
  // view (a change the distant map cannot explain) does not make the frame
  // unexplained if the near change explains it.
  const long last_near_before = last_near_frame_;
  const double last_near_azimuth_before = last_near_azimuth_deg_;
  NearChange near_change;
  bool near_accepted = false;
  if (near_) {
    Eigen::VectorXd seed_map = filter_.mean(), seed_variance = filter_.variance();
    calibration_.Standardise(&seed_map, &seed_variance);
    std::vector<Blob> seeds = detect_.Detect(seed_map, seed_variance, threshold_z);
    seeds.insert(seeds.end(), single.begin(), single.end());
    near_accepted = ApplyNearField(frame, solved, p.valid, seeds, threshold_z, r, &near_change);
  }
  if (near_accepted && residual.unexplained) {
    const ResidualCheck rest =
        residual_.Test(Eigen::MatrixXf(solved.dy - near_change.dy), Eigen::MatrixXd(solved.dx - near_change.dx), p.valid);
    if (!rest.unexplained) residual = rest;
  }
  NoteResidual(residual, frame, r);
  if (r.unexplained && near_accepted) {  // nor a near occluder: the fit is kept in r for the record only
    near_accepted = false;
    r.near = false;
    last_near_frame_ = last_near_before;
    last_near_azimuth_deg_ = last_near_azimuth_before;
  }
  Eigen::VectorXd near_map;  // S dx of the near change
  const double gain_offset = gain.applied - 1.0;  // the uncompensated maps are these maps + gain_offset S m_ref
  if (near_accepted) {
    near_map = filter_.Smooth(near_change.dx.col(0));
    const Eigen::VectorXd rest = solved.luminance - near_change.dx.col(0);
    filter_.Update(rest, gain_offset);
    if (coarse_filter_) coarse_filter_->Update(rest, gain_offset);
  } else if (!r.unexplained || !near_) {
    filter_.Update(solved.luminance, gain_offset);
    if (coarse_filter_) coarse_filter_->Update(solved.luminance, gain_offset);
  }  // (near_field: an unexplained frame is not the environment; the temporal filter holds)
  // The maps as thresholded: standardised by their texels' null
  // (calibrate.h) once enough event-free maps are in; r.map stays the map
  // itself. Each scale's distant blobs must be confirmed by the map without
  // the gain compensation (DetectStage::Confirmed: a texel of the same sign
  // at the threshold within two of the scale's sigmas, at least 10 deg): a
  // change that only one of the two gain hypotheses shows is the gain's
  // ambiguity, not the scene's.
  const Eigen::VectorXd map_variance = filter_.variance();
  const Eigen::VectorXd coarse_map_variance = coarse_filter_ ? coarse_filter_->variance() : Eigen::VectorXd();
  std::vector<Blob> blobs;
  if (r.unexplained) {  // not the environment: no occluder blobs from this frame
    single.clear();
  } else {
    // What is left of an accepted near change is tested against the noise
    // plus the near model's own error: kNearModelError of its map per texel
    // and of its RMS everywhere (the prediction was 6-18 % off path-traced
    // capsules: near_field_test), so a strong near change leaves no spray of blobs.
    Eigen::VectorXd model_error;
    if (near_accepted) {
      const double e2 = kNearModelError * kNearModelError;
      const double floor = e2 * near_map.squaredNorm() / std::max<Eigen::Index>(1, near_map.size());
      model_error = e2 * near_map.cwiseAbs2() + Eigen::VectorXd::Constant(near_map.size(), floor);
    }
    auto detect = [&](const FilterStage& filter, const Eigen::VectorXd& filter_variance,
                      const CalibrationStage& calibration, double threshold, double scale_deg) {
      Eigen::VectorXd map = filter.mean(), variance = filter_variance;
      calibration.Standardise(&map, &variance);
      if (model_error.size() == variance.size()) variance += model_error;
      std::vector<Blob> found = AtScale(detect_.Detect(map, variance, threshold), scale_deg);
      if (found.empty() || !filter.has_uncompensated()) return found;
      Eigen::VectorXd other = filter.uncompensated_mean(), other_variance = filter_variance;
      calibration.Standardise(&other, &other_variance);
      if (model_error.size() == other_variance.size()) other_variance += model_error;
      const size_t before = found.size();
      found = detect_.Confirmed(std::move(found), other, other_variance, threshold, std::max(10.0, 2 * scale_deg));
      r.gain_ambiguous_blobs += static_cast<int>(before - found.size());
      return found;
    };
    blobs = detect(filter_, map_variance, calibration_, threshold_z, camera_.smoothing_deg);
    if (near_accepted) blobs.insert(blobs.begin(), near_change.blob);
    // The coarse scale: a change too faint per texel for the fine map but
    // spread over many (a large occluder). Its blobs follow the fine ones and
    // are dropped where a fine blob of the same sign already is (within two
    // coarse sigmas): one occluder, one blob. Not beside an accepted near
    // change (the near blob explains the frame; its model error is the fine map's).
    if (coarse_filter_ && !near_accepted) {
      std::vector<Blob> coarse = detect(*coarse_filter_, coarse_map_variance, *coarse_calibration_,
                                        coarse_calibration_->Threshold(), camera_.coarse_smoothing_deg);
      // Blocked light only, unless asked (detection.coarse_revealed): every
      // revealed coarse blob measured was the solve's response to a strong
      // blocked change elsewhere (the sun's antipode when the sun was
      // covered) or the near walker's structure, never light that came.
      if (!camera_.coarse_revealed)
        coarse.erase(std::remove_if(coarse.begin(), coarse.end(), [](const Blob& b) { return b.sign > 0; }),
                     coarse.end());
      // Where the fine map puts each (within one coarse sigma, if its peak there is at least 3 sd).
      if (!coarse.empty()) {
        Eigen::VectorXd fine_map = filter_.mean(), fine_variance = map_variance;
        calibration_.Standardise(&fine_map, &fine_variance);
        for (Blob& c : coarse) detect_.Localise(&c, fine_map, fine_variance, camera_.coarse_smoothing_deg, 3.0);
      }
      const size_t fine = blobs.size();
      blobs = MergeScales(std::move(blobs), coarse, 2 * camera_.coarse_smoothing_deg);
      r.coarse_blobs = static_cast<int>(blobs.size() - fine);
    }
  }
  const bool open_before = track_.active();
  r.blobs = static_cast<int>(blobs.size());
  if (!blobs.empty()) r.filtered_peak = blobs.front();
  if (!single.empty()) r.single_peak = single.front();
  const std::vector<TrackEvent> tracked = track_.Update(frame.index, frame.timestamp_s, blobs, !moved_.moved());
  r.events.insert(r.events.end(), tracked.begin(), tracked.end());
  bool started = false;
  for (const TrackEvent& e : r.events)
    if (e.type == TrackEvent::Type::kStart) {
      ++counters_.events_started;
      started = true;
    }
  // A null map for the threshold unless an event is near (calibrate.h); while
  // the camera is moved the tracker is off, so nothing is known to be event-free.
  const bool event_near = open_before || started || track_.active() || moved_.moved() || unexplained_open_;
  calibration_.AddFrame(filter_.mean(), map_variance, event_near);
  if (coarse_filter_) coarse_calibration_->AddFrame(coarse_filter_->mean(), coarse_map_variance, event_near);
  LogCalibration(frame.index);
  r.map = filter_.mean();
  r.kind = FrameResult::Kind::kSolved;
  ++counters_.frames_solved;
  // the reference's own update (ema, lag) and the per-pixel noise's (event-free
  // frames); the map's variances follow every refresh_every noise updates,
  // not every frame: each propagation costs about a third of a solve.
  if (reference_.Update(p.y, p.valid, track_.active() || !blobs.empty() || unexplained_open_) &&
      reference_.noise_updates() % std::max(1, camera_.noise_refresh_every) == 0)
    RefreshVariances();
  return done();
}

bool CameraPipeline::PrepareFrame(const SourceFrame& frame, PreparedFrame* out, std::string* why, bool check_timestamp) {
  // (the reference is collected from frames as they are: the compensation is relative to it)
  if (!reference_.ready() || moved_.compensation() == cv::Point2d(0, 0))
    return preprocess_.Prepare(frame, model_, out, why, check_timestamp);
  SourceFrame undone = frame;  // (the image header is shared; Undo makes a new one)
  undone.image = moved_.Undo(frame.image);
  return preprocess_.Prepare(undone, model_, out, why, check_timestamp);
}

void CameraPipeline::Prefetch(const std::vector<SourceFrame>& frames) {
  // Process takes prefetched frames from the front: these follow any still queued.
  for (const SourceFrame& f : frames) {
    Prefetched e;
    e.index = f.index;
    e.timestamp_s = f.timestamp_s;
    e.usable = PrepareFrame(f, &e.prepared, &e.why_invalid);
    if (reference_.ready()) {
      e.undo_x_px = moved_.compensation().x;
      e.undo_y_px = moved_.compensation().y;
    }
    prefetched_.push_back(std::move(e));
  }
  SolveAhead();
}

bool CameraPipeline::CanSolveAhead() const {
  // Only a reference that stays put between frames gives right-hand sides
  // that can be formed ahead; irls reweights per frame from the residual.
  return reference_.ready() && model_.transport.channels == 1 && camera_.robust != RobustMode::kIrls &&
         (camera_.reference == ReferencePolicy::kFixed || camera_.reference == ReferencePolicy::kFile) &&
         !moved_.moved();
}

bool CameraPipeline::SolveAhead(const Eigen::VectorXf* first, BatchedSolve* first_out) {
  if (!CanSolveAhead()) return false;
  const Eigen::MatrixXf& ref = reference_.reference();
  const std::vector<std::uint8_t>& ref_valid = reference_.reference_valid();
  std::vector<Prefetched*> batch;
  std::vector<Eigen::VectorXf> rhs;
  if (first) rhs.push_back(*first);
  for (Prefetched& e : prefetched_) {
    if (!e.usable || e.prepared.y.cols() != 1) continue;
    std::vector<std::uint8_t> valid = e.prepared.valid;
    for (size_t i = 0; i < valid.size(); ++i) valid[i] = valid[i] && ref_valid[i];
    if (!e.gain_known || e.gain_generation != reference_generation_) {
      e.gain = MeasureGain(e.prepared.y, ref, valid, gain_);
      e.gain_known = true;
      e.gain_generation = reference_generation_;
    }
    const GainResult gain = e.gain;
    if (gain.rebaseline) break;  // the reference restarts there: later frames are not against this one
    int clipped = 0;
    Eigen::MatrixXf dy = solve_.RightHandSide(e.prepared.y, ref, gain.applied, &valid, &clipped);
    // Frames with unusable pixels go through their own solve (the exact removal).
    if (!std::all_of(valid.begin(), valid.end(), [](std::uint8_t v) { return v != 0; }) || !dy.allFinite()) continue;
    if (e.solved && e.solve.version == solve_.version() &&
        std::memcmp(e.solve.dy.data(), dy.data(), sizeof(float) * static_cast<size_t>(dy.rows())) == 0)
      continue;  // its map still applies
    batch.push_back(&e);
    rhs.push_back(dy.col(0));
  }
  if (rhs.size() < 2) return false;  // one frame gains nothing from a batch
  Eigen::MatrixXf dy(model_.kept_pixels(), static_cast<Eigen::Index>(rhs.size()));
  for (size_t k = 0; k < rhs.size(); ++k) dy.col(static_cast<Eigen::Index>(k)) = rhs[k];
  Eigen::MatrixXd dx;
  if (!SolveDifferentialBatch(model_, dy, &dx).ok()) return false;  // each frame then solves (and reports) on its own
  const size_t offset = first ? 1 : 0;
  if (first) {
    first_out->version = solve_.version();
    first_out->dy = std::move(rhs[0]);
    first_out->dx = dx.col(0);
  }
  for (size_t k = 0; k < batch.size(); ++k) {
    Prefetched& e = *batch[k];
    e.solved = true;
    e.solve.version = solve_.version();
    e.solve.dy = std::move(rhs[k + offset]);
    e.solve.dx = dx.col(static_cast<Eigen::Index>(k + offset));
  }
  return true;
}

// ------------------------------------------------------------------ run
namespace {

// The pipeline's side of RunCamera: what each SourceMessage does.
class CameraRunner {
 public:
  CameraRunner(const CameraConfig& camera, CameraPipeline* pipeline, FrameSource* source, EventSink* sink,
               const CaptureCounters* capture, const RunOptions& options)
      : camera_(camera), pipeline_(pipeline), source_(source), sink_(sink), capture_(capture), options_(options) {}

  // false once the capture side has ended.
  bool Handle(const SourceMessage& message) {
    return std::visit(
        [&](const auto& m) {
          using T = std::decay_t<decltype(m)>;
          if constexpr (std::is_same_v<T, SourceFrame>) {
            OnFrame(m);
          } else if constexpr (std::is_same_v<T, CameraLost>) {
            OnLost(m);
          } else if constexpr (std::is_same_v<T, CameraFound>) {
            OnFound(m);
          } else {
            static_assert(std::is_same_v<T, SourceEnded>);
            return false;
          }
          return true;
        },
        message);
  }

  // Every started event gets its end; the final status.
  void Finish() {
    EmitAll(pipeline_->EndAll(last_frame_, last_time_), last_wall_);
    sink_->OnState(CameraState::kStopped, View());
  }

 private:
  PipelineView View() const {
    PipelineView v = pipeline_->View();
    v.frames_skipped = capture_->frames_skipped.load();
    v.frames_dropped = capture_->frames_dropped.load();
    v.reconnects = capture_->reconnects.load();
    return v;
  }

  void EmitAll(const std::vector<TrackEvent>& events, double wall) {
    for (const TrackEvent& e : events) sink_->OnEvent(ToDaemonEvent(e, camera_.name, wall));
  }

  void StateEvent(const char* type, double wall_time, std::string message) {
    DaemonEvent e;
    e.type = type;
    e.camera = camera_.name;
    e.frame = last_frame_;
    e.wall_time = wall_time;
    e.monotonic_s = last_time_;
    e.message = std::move(message);
    sink_->OnEvent(e);
  }

  void OnLost(const CameraLost& lost) {
    EmitAll(pipeline_->EndAll(last_frame_, last_time_), lost.wall_time);
    StateEvent("camera_lost", lost.wall_time, "no frames from " + source_->Describe() + "; reopening with back-off");
    sink_->OnState(CameraState::kCameraLost, View());
    if (options_.on_status) options_.on_status("camera lost, reopening");
  }

  void OnFound(const CameraFound& found) {
    StateEvent("camera_found", found.wall_time, "reopened " + source_->Describe() + "; rebuilding the reference");
    pipeline_->ResetReference();
    sink_->OnState(CameraState::kReferencing, View());
    if (options_.on_status) options_.on_status("camera found");
  }

  void OnFrame(const SourceFrame& f) {
    const FrameResult r = pipeline_->Process(f);
    last_frame_ = r.index;
    last_time_ = r.timestamp_s;
    last_wall_ = r.wall_time;
    if (r.kind == FrameResult::Kind::kInvalid || r.kind == FrameResult::Kind::kFailed) {
      long suppressed = 0;
      if (limiter_.ShouldLog(r.kind == FrameResult::Kind::kInvalid ? "invalid" : "failed", &suppressed))
        Log()->warn("camera '{}': frame {} ('{}') dropped: {}{}", camera_.name, r.index, f.name, r.invalid_reason,
                    suppressed ? fmt::format(" ({} more since the last message)", suppressed) : "");
    } else {
      if (options_.on_frame) options_.on_frame();
      if (!ready_sent_) {
        ready_sent_ = true;
        if (options_.on_ready) options_.on_ready();
      }
    }
    // A non-occluder event about this frame.
    auto frame_event = [&](const char* type, std::string message) {
      DaemonEvent e;
      e.type = type;
      e.camera = camera_.name;
      e.frame = r.index;
      e.wall_time = r.wall_time;
      e.monotonic_s = r.timestamp_s;
      e.message = std::move(message);
      sink_->OnEvent(e);
    };
    EmitAll(r.events, r.wall_time);
    if (r.unexplained_started) UnexplainedEvent(r);
    if (r.rebaselined)
      frame_event("rebaseline",
                  fmt::format("global brightness changed by a factor {:.3f}; the reference is rebuilt", r.gain));
    if (r.camera_moved && r.moved_resumed) {
      frame_event("camera_moved",
                  fmt::format("the image moved by ({:.2f}, {:.2f}) px against the reference (threshold {} px); the "
                              "reference is rebuilt on the new view and detection resumes, with the model off by "
                              "({:.2f}, {:.2f}) px in all: re-align the camera or re-fit the pose (umbra align)",
                              r.shift_x, r.shift_y, pipeline_->moved_threshold_px(), pipeline_->offset_x_px(),
                              pipeline_->offset_y_px()));
      sink_->OnState(CameraState::kReferencing, View());
      if (options_.on_status) options_.on_status("camera moved: reference rebuilt on the new view");
    } else if (r.camera_moved) {
      frame_event("camera_moved",
                  fmt::format("the image moved by ({:.2f}, {:.2f}) px against the reference (threshold {} px); "
                              "occluder events stop until the camera is re-aligned and umbrad restarted "
                              "(camera_moved.resume: false)",
                              r.shift_x, r.shift_y, pipeline_->moved_threshold_px()));
      sink_->OnState(CameraState::kCameraMoved, View());
      if (options_.on_status) options_.on_status("camera moved: re-align and restart");
    }
    PipelineView view = View();
    view.image = &f.image;
    view.image_is_linear_float = f.is_linear_float;
    sink_->OnFrame(r, view);
  }

  // One unexplained_change event: the residual and its strongest region in native pixels.
  void UnexplainedEvent(const FrameResult& r) {
    DaemonEvent e;
    e.type = "unexplained_change";
    e.camera = camera_.name;
    e.frame = r.index;
    e.wall_time = r.wall_time;
    e.monotonic_s = r.timestamp_s;
    e.score = r.residual_score;
    e.residual_ratio = r.residual_region_ratio;
    e.explained_fraction = r.residual_explained;
    const Model& model = pipeline_->model();
    const double sx = static_cast<double>(model.camera.width) / std::max(1, model.transport.image_width);
    const double sy = static_cast<double>(model.camera.height) / std::max(1, model.transport.image_height);
    std::string where = "no compact region";
    if (!r.residual_regions.empty()) {
      const ResidualRegion& g = r.residual_regions.front();
      // A model pixel covers [u sx, (u + 1) sx) native pixels; centres at (u + 0.5) sx - 0.5.
      e.has_region = true;
      e.region_u_min = g.u_min * sx;
      e.region_v_min = g.v_min * sy;
      e.region_u_max = (g.u_max + 1) * sx - 1;
      e.region_v_max = (g.v_max + 1) * sy - 1;
      e.region_u = (g.centroid_u + 0.5) * sx - 0.5;
      e.region_v = (g.centroid_v + 0.5) * sy - 0.5;
      where = fmt::format("strongest region [{:.0f}, {:.0f}] - [{:.0f}, {:.0f}] px", e.region_u_min, e.region_v_min,
                          e.region_u_max, e.region_v_max);
    }
    e.message = fmt::format(
        "a change the environment map does not explain: {}, its residual {:.3g} times the noise, {:.0f}% "
        "explained; occluder blobs are withheld while it lasts (something near the scene or in the view, or on "
        "the lens)",
        where, r.residual_region_ratio, 100 * r.residual_explained);
    sink_->OnEvent(e);
  }

  const CameraConfig& camera_;
  CameraPipeline* pipeline_;
  FrameSource* source_;
  EventSink* sink_;
  const CaptureCounters* capture_;
  const RunOptions& options_;
  bool ready_sent_ = false;
  long last_frame_ = -1;
  double last_time_ = 0, last_wall_ = NowUnix();
  RateLimitedLog limiter_{10};
};

}  // namespace

int RunCamera(const CameraConfig& camera, Model model, FrameSource* source, EventSink* sink,
              const std::atomic<bool>& stop, const RunOptions& options) {
  CameraPipeline pipeline(camera, std::move(model), options.noise_cache_dir);
  pipeline.set_fps(source->fps());
  FrameQueue queue(static_cast<size_t>(std::max(1, camera.queue_max_frames)));
  CaptureCounters counters;
  std::thread capture([&] { RunCapture(source, &queue, &counters, stop, camera.name); });
  CameraRunner runner(camera, &pipeline, source, sink, &counters, options);
  // A recording as fast as possible: frames in batches (RunOptions::batch_frames).
  const size_t batch = !source->live() && !camera.realtime ? static_cast<size_t>(std::max(1, options.batch_frames)) : 1;
  std::vector<SourceFrame> pending;
  auto flush = [&] {
    if (pending.empty()) return;
    if (pending.size() > 1) pipeline.Prefetch(pending);
    for (const SourceFrame& f : pending) runner.Handle(f);
    pending.clear();
  };
  while (true) {
    SourceMessage message;
    if (!queue.Pop(&message, 200)) {
      flush();  // the source is slow: do not hold frames back
      if (stop.load()) break;
      continue;
    }
    if (batch > 1) {
      if (auto* frame = std::get_if<SourceFrame>(&message)) {
        pending.push_back(std::move(*frame));
        if (pending.size() >= batch) flush();
        continue;
      }
    }
    flush();  // a loss, a return or the end comes after the frames before it
    if (!runner.Handle(message)) break;
  }
  flush();
  queue.Abandon();
  capture.join();
  runner.Finish();
  return 0;
}

}  // namespace umbra
