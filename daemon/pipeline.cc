#include "daemon/pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <limits>
#include <mutex>
#include <thread>

#include "io/model_images.h"
#include "estimator/conventions.h"
#include "io/exr_io.h"
#include "io/image_io.h"
#include "io/model_file.h"
#include "io/scene_file.h"

#include <opencv2/imgproc.hpp>

namespace umbra {
namespace fs = std::filesystem;
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

double NowUnix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

const Eigen::Vector3f kRec709 = Eigen::Vector3d(kLuminanceR, kLuminanceG, kLuminanceB).cast<float>();

// [rows x C] -> [rows] luminance (C = 1: the channel itself).
Eigen::VectorXf Luminance(const Eigen::MatrixXf& m) {
  if (m.cols() == 3) return m * kRec709;
  return m.col(0);
}

}  // namespace

namespace {

// The camera's lambdas (config.h `regularization`) where they differ from
// the model's: B re-formed and factored at them (the model file stays as built).
Model WithCameraRegularization(Model model, const CameraConfig& camera,
                               const std::function<void(const std::string&)>& say) {
  Regularization reg = model.regularization;
  if (camera.lambda_s >= 0) reg.lambda_s = camera.lambda_s;  // < 0: the model's (`umbra replay --lambdas scene`)
  if (camera.lambda_r >= 0) reg.lambda_r = camera.lambda_r;
  if (reg.lambda_s == model.regularization.lambda_s && reg.lambda_r == model.regularization.lambda_r) return model;
  const auto start = std::chrono::steady_clock::now();
  const Regularization scene = model.regularization;
  model = WithRegularization(std::move(model), reg);  // the config check keeps the lambdas valid
  say(fmt::format("solving at lambda_s {:g}, lambda_r {:g} (the config's regularization; the scene's are {:g}, {:g}): "
                  "refactored in {:.2f} s, {}",
                  reg.lambda_s, reg.lambda_r, scene.lambda_s, scene.lambda_r,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), model.factor_note));
  return model;
}

}  // namespace

Model LoadOrBuildModel(const CameraConfig& camera, const std::string& state_dir,
                       const std::function<void(const std::string&)>& progress) {
  auto say = [&](const std::string& s) {
    Log()->info("camera '{}': {}", camera.name, s);
    if (progress) progress(s);
  };
  std::string path = camera.model;
  if (path.empty()) path = (fs::path(state_dir) / "model.umbramdl").string();
  if (camera.scene.empty()) {
    say("loading model '" + path + "'");
    return WithCameraRegularization(LoadModel(path), camera, say);
  }
  const Scene scene = LoadScene(camera.scene);
  std::string reason;
  if (ModelIsUpToDate(path, scene.hash, &reason)) {
    say("loading model '" + path + "' (up to date with '" + camera.scene + "')");
    return WithCameraRegularization(LoadModel(path), camera, say);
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
  if (!fs::path(path).parent_path().empty()) fs::create_directories(fs::path(path).parent_path());
  SaveModel(model, path);
  say("model built: " + model.factor_note);
  return WithCameraRegularization(std::move(model), camera, say);
}

// ------------------------------------------------------------------ state
struct CameraPipeline::State {
  explicit State(const CameraConfig& c, const Model& m)
      : smoothing(SphereSmoothing(m.transport.grid, m.transport.kept_texels, c.smoothing_deg)),
        noise(m, smoothing),
        pixel_noise(m.kept_pixels()),
        filter(c.filter),
        tracker(c.events),
        detection(c.detection) {}

  Eigen::SparseMatrix<double> smoothing;  // the matched filter S (identity at smoothing_deg 0)
  TexelNoise noise;                       // of S dx
  PixelNoiseModel pixel_noise;
  TemporalFilter filter;
  EventTracker tracker;
  DetectionOptions detection;

  // Reference: collected over the first K frames (all policies; for `file`
  // only the noise model), then y_ref.
  bool have_reference = false;
  int collected = 0;
  Eigen::MatrixXd sum;  // [kept_pixels x C]
  std::vector<std::uint8_t> collect_valid;
  Eigen::MatrixXf y_ref;
  std::vector<std::uint8_t> ref_valid;
  Eigen::MatrixXf file_ref;  // policy file
  std::vector<std::uint8_t> file_valid;
  std::deque<Eigen::MatrixXf> lag;  // policy lag: the last k frames
  std::deque<std::vector<std::uint8_t>> lag_valid;
  double ema_alpha = 0;

  Eigen::VectorXd var_frame, var_common;  // per kept texel
  double sigma_median = 0;
  double last_timestamp = std::numeric_limits<double>::quiet_NaN();
  int channels = 0;  // of the solve (1 or 3), fixed by the first frame

  // Camera-moved check: the reference's native grey image (mean of the
  // collected frames), a Hanning window, and whether a move was seen.
  cv::Mat native_sum, native_ref, window;

  // Pixels the reference cannot use (saturated or invalid in any reference
  // frame) are removed from the model once, by refactoring B - A_bad^T A_bad
  // (about 0.1 s), instead of by a Woodbury update in every frame (which
  // costs about 2 N^2 k per frame). original_systems holds the unmodified
  // systems while a reduced one is in use.
  std::vector<std::uint8_t> folded;  // per kept pixel: 1 = removed from the model
  std::vector<ChannelSystem> original_systems;
  bool moved = false;
  long solved_since_reference = 0;
};

namespace {
// The native frame as one float channel in [0, 1] (no linearisation: the
// shift, not the radiometry, is wanted).
cv::Mat NativeGrey(const cv::Mat& image) {
  cv::Mat grey;
  if (image.channels() == 3)
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else if (image.channels() == 4)
    cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  else
    grey = image;
  const double scale = grey.depth() == CV_8U ? 1.0 / 255 : grey.depth() == CV_16U ? 1.0 / 65535 : 1.0;
  cv::Mat f;
  grey.convertTo(f, CV_32F, scale);
  cv::patchNaNs(f, 0);
  return f;
}
}  // namespace

CameraPipeline::CameraPipeline(const CameraConfig& camera, Model model)
    : camera_(camera), model_(std::move(model)) {
  if (camera_.fps > 0) fps_ = camera_.fps;
  const auto start = std::chrono::steady_clock::now();
  s_ = std::make_unique<State>(camera_, model_);
  Log()->info("camera '{}': noise propagation ready in {:.0f} ms ({:.1f} MB), condition estimate {:.3g}{}",
              camera_.name, Ms(start), s_->noise.bytes() / 1e6, model_.ConditionEstimate(),
              model_.ConditionEstimate() > 1e10 ? " (HIGH: raise regularization.lambda_r)" : "");
  if (model_.ConditionEstimate() > 1e10)
    Log()->warn("camera '{}': model condition estimate {:.3g} exceeds 1e10; maps will be noisy - raise "
                "regularization.lambda_r in the scene",
                camera_.name, model_.ConditionEstimate());
  if (camera_.reference == ReferencePolicy::kFile) {
    const ModelFrame ref = LoadFrameForModel(model_, camera_.reference_file);
    s_->file_ref = GatherKeptPixels(model_.transport, ref, &s_->file_valid);
    if (model_.transport.channels == 1 && s_->file_ref.cols() == 3) s_->file_ref = Luminance(s_->file_ref);
  }
}

CameraPipeline::~CameraPipeline() = default;

bool CameraPipeline::events_open() const { return s_->tracker.active(); }
bool CameraPipeline::camera_moved() const { return s_->moved; }

double CameraPipeline::filter_latency_s() const { return s_->filter.latency_frames() / fps_; }

double CameraPipeline::noise_sigma() const { return s_->sigma_median; }

std::vector<TrackEvent> CameraPipeline::EndAll(long frame, double time_s) { return s_->tracker.EndAll(frame, time_s); }

void CameraPipeline::ResetReference() {
  s_->have_reference = false;
  s_->collected = 0;
  s_->lag.clear();
  s_->lag_valid.clear();
  s_->pixel_noise.Reset();
  s_->filter.Reset();
  s_->native_sum.release();
  s_->native_ref.release();
  s_->moved = false;
  s_->solved_since_reference = 0;
  RestoreSystems();
}

void CameraPipeline::RestoreSystems() {
  if (!s_->original_systems.empty()) model_.systems = std::move(s_->original_systems);
  s_->original_systems.clear();
  s_->folded.clear();
}

void CameraPipeline::FoldReferenceExclusions(const std::vector<std::uint8_t>& ref_valid) {
  RestoreSystems();
  std::vector<int> bad;
  for (size_t i = 0; i < ref_valid.size(); ++i)
    if (!ref_valid[i]) bad.push_back(static_cast<int>(i));
  if (bad.empty()) return;
  const auto start = std::chrono::steady_clock::now();
  std::vector<ChannelSystem> reduced = model_.systems;
  try {
    for (size_t c = 0; c < reduced.size(); ++c) {
      const Eigen::MatrixXf& A = model_.transport.A[c];
      Eigen::MatrixXd rows(static_cast<Eigen::Index>(bad.size()), A.cols());
      for (size_t k = 0; k < bad.size(); ++k) rows.row(static_cast<Eigen::Index>(k)) = A.row(bad[k]).cast<double>();
      reduced[c].B.noalias() -= rows.transpose() * rows;
      reduced[c].b_norm = reduced[c].B.norm();
      reduced[c].factor = FactorSpd(reduced[c].B, fmt::format("camera '{}' without {} reference-excluded pixels",
                                                              camera_.name, bad.size()));
    }
  } catch (const std::exception& e) {
    // Keep the full model: those pixels then go through the per-frame update.
    Log()->warn("camera '{}': cannot remove the reference's {} unusable pixels from the model ({}); they are "
                "excluded frame by frame instead",
                camera_.name, bad.size(), e.what());
    return;
  }
  s_->original_systems = std::move(model_.systems);
  model_.systems = std::move(reduced);
  s_->folded.assign(ref_valid.size(), 0);
  for (int i : bad) s_->folded[i] = 1;
  Log()->info("camera '{}': {} model pixels unusable in the reference (saturated or invalid) removed from the model "
              "in {:.0f} ms",
              camera_.name, bad.size(), Ms(start));
}

EnvImage CameraPipeline::MapImage(const Eigen::VectorXd& kept) const {
  Eigen::MatrixXd x = kept;
  return KeptToEnvImage(model_.transport, x);
}

FrameResult CameraPipeline::Process(const SourceFrame& frame) {
  const auto start = std::chrono::steady_clock::now();
  State& s = *s_;
  FrameResult r;
  r.index = frame.index;
  r.timestamp_s = frame.timestamp_s;
  r.wall_time = frame.wall_time;
  ++counters_.frames_in;
  auto invalid = [&](const std::string& why) {
    r.kind = FrameResult::Kind::kInvalid;
    r.invalid_reason = why;
    ++counters_.frames_invalid;
    r.total_ms = Ms(start);
    return r;
  };

  // ---- preprocess
  if (frame.image.empty()) return invalid("empty image");
  if (frame.timestamp_s == s.last_timestamp) return invalid(fmt::format("repeated timestamp {:.6f} s", frame.timestamp_s));
  ModelFrame mf;
  try {
    mf = PrepareModelFrame(frame.image, frame.is_linear_float, model_.camera, model_.input,
                           model_.transport.image_width, model_.transport.image_height, frame.name);
  } catch (const std::exception& e) {
    return invalid(e.what());
  }
  std::vector<std::uint8_t> valid;
  Eigen::MatrixXf y = GatherKeptPixels(model_.transport, mf, &valid);
  if (model_.transport.channels == 1 && y.cols() == 3) y = Luminance(y);
  if (s.channels == 0) s.channels = static_cast<int>(y.cols());
  if (y.cols() != s.channels)
    return invalid(fmt::format("{} channels, but the stream started with {}", y.cols(), s.channels));
  long usable = 0;
  float peak = 0;
  for (Eigen::Index i = 0; i < y.rows(); ++i) {
    if (!valid[i]) continue;
    if (!y.row(i).allFinite()) {
      valid[i] = 0;
      continue;
    }
    ++usable;
    peak = std::max(peak, y.row(i).maxCoeff());
  }
  if (usable * 2 < y.rows())
    return invalid(fmt::format("only {:.0f}% of the model pixels are usable (saturated, non-finite or masked)",
                               100.0 * usable / std::max<Eigen::Index>(1, y.rows())));
  if (!(peak > 1e-6)) return invalid("all black");
  s.last_timestamp = frame.timestamp_s;

  // ---- reference (and the noise model)
  const int k_frames = std::max(2, camera_.reference_frames);
  if (!s.have_reference) {
    if (s.collected == 0) {
      s.sum = Eigen::MatrixXd::Zero(y.rows(), y.cols());
      s.collect_valid.assign(valid.size(), 1);
    }
    s.sum += y.cast<double>();
    for (size_t i = 0; i < valid.size(); ++i) s.collect_valid[i] = s.collect_valid[i] && valid[i];
    s.pixel_noise.Add(Luminance(y), valid);
    if (camera_.moved_check_every > 0) {
      const cv::Mat grey = NativeGrey(frame.image);
      if (s.native_sum.empty() || s.native_sum.size() != grey.size())
        s.native_sum = grey.clone();
      else
        s.native_sum += grey;
    }
    ++s.collected;
    ++counters_.frames_reference;
    r.kind = FrameResult::Kind::kReference;
    if (s.collected >= k_frames) {
      s.have_reference = true;
      if (!s.native_sum.empty()) {
        s.native_ref = s.native_sum / s.collected;
        cv::createHanningWindow(s.window, s.native_ref.size(), CV_32F);
      }
      if (camera_.reference == ReferencePolicy::kFile) {
        s.y_ref = s.file_ref;
        s.ref_valid = s.file_valid;
      } else {
        s.y_ref = (s.sum / s.collected).cast<float>();
        s.ref_valid = s.collect_valid;
      }
      // (lag compares with ever-changing frames: its exclusions stay per frame)
      if (camera_.reference != ReferencePolicy::kLag) FoldReferenceExclusions(s.ref_valid);
      Eigen::VectorXd pixel_var = s.pixel_noise.Variance();
      for (size_t i = 0; i < s.folded.size(); ++i)
        if (s.folded[i]) pixel_var[static_cast<Eigen::Index>(i)] = 0;  // zeroed in every dy
      s.var_frame = s.noise.Variance(pixel_var);
      const double fps = fps_;
      switch (camera_.reference) {
        case ReferencePolicy::kFixed:
          s.var_common = s.noise.Variance(pixel_var / s.collected);
          break;
        case ReferencePolicy::kFile:  // a reference from another time: its noise is unknown, assume one frame's
          s.var_common = s.var_frame;
          break;
        case ReferencePolicy::kEma:
          s.ema_alpha = 1 - std::exp(-1.0 / (fps * std::max(1e-3, camera_.reference_time_constant_s)));
          s.var_common = s.noise.Variance(pixel_var * (s.ema_alpha / (2 - s.ema_alpha)));
          break;
        case ReferencePolicy::kLag:  // the reference is one other frame, independent of this one
          s.var_frame = 2 * s.var_frame;
          s.var_common = Eigen::VectorXd::Zero(s.var_frame.size());
          break;
      }
      std::vector<double> sig(pixel_var.size());
      for (Eigen::Index i = 0; i < pixel_var.size(); ++i) sig[i] = std::sqrt(std::max(0.0, pixel_var[i]));
      std::nth_element(sig.begin(), sig.begin() + sig.size() / 2, sig.end());
      s.sigma_median = sig.empty() ? 0 : sig[sig.size() / 2];
      Log()->info("camera '{}': reference ready after {} frames (policy {}); pixel noise var = {:.3g} y + {:.3g} "
                  "(median sigma {:.3g}); filter latency {:.2f} s",
                  camera_.name, s.collected,
                  camera_.reference == ReferencePolicy::kFixed ? "fixed"
                  : camera_.reference == ReferencePolicy::kFile ? "file"
                  : camera_.reference == ReferencePolicy::kEma  ? "ema"
                                                                : "lag",
                  s.pixel_noise.slope(), s.pixel_noise.offset(), s.sigma_median, filter_latency_s());
    }
    r.total_ms = Ms(start);
    return r;
  }

  // ---- has the camera moved?
  if (!s.native_ref.empty() && camera_.moved_check_every > 0 &&
      s.solved_since_reference++ % camera_.moved_check_every == 0) {
    const cv::Mat grey = NativeGrey(frame.image);
    if (grey.size() == s.native_ref.size()) {
      double response = 0;
      const cv::Point2d shift = cv::phaseCorrelate(s.native_ref, grey, s.window, &response);
      r.shift_checked = true;
      r.shift_x = shift.x;
      r.shift_y = shift.y;
      const double magnitude = std::hypot(shift.x, shift.y);
      if (magnitude > camera_.moved_threshold_px && !s.moved) {
        s.moved = true;
        r.camera_moved = true;
        r.events = s.tracker.EndAll(frame.index, frame.timestamp_s);
        Log()->error("camera '{}': frame {}: the image moved by ({:.2f}, {:.2f}) px against the reference (threshold "
                     "{} px): occluder events stop, since their directions would be wrong. Re-align the camera "
                     "(umbra calibrate / umbra align) and rebuild the model (umbra build), then restart umbrad",
                     camera_.name, frame.index, shift.x, shift.y, camera_.moved_threshold_px);
      } else if (magnitude > 0.3 * camera_.moved_threshold_px && !s.moved) {
        Log()->info("camera '{}': frame {}: small image shift ({:.2f}, {:.2f}) px against the reference (below the "
                    "{} px threshold)",
                    camera_.name, frame.index, shift.x, shift.y, camera_.moved_threshold_px);
      }
    }
  }

  // The reference of this frame.
  const Eigen::MatrixXf* ref = &s.y_ref;
  const std::vector<std::uint8_t>* rv = &s.ref_valid;
  if (camera_.reference == ReferencePolicy::kLag && !s.lag.empty()) {
    ref = &s.lag.front();
    rv = &s.lag_valid.front();
  }
  for (size_t i = 0; i < valid.size(); ++i) valid[i] = valid[i] && (*rv)[i];

  // ---- gain: g = median(y / y_ref) over well-exposed pixels
  {
    const Eigen::VectorXf ly = Luminance(y), lr = Luminance(*ref);
    const float floor = 0.02f * lr.maxCoeff();
    std::vector<float> ratios;
    ratios.reserve(ly.size());
    for (Eigen::Index i = 0; i < ly.size(); ++i)
      if (valid[i] && lr[i] > floor) ratios.push_back(ly[i] / lr[i]);
    if (ratios.size() > 10) {
      std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
      r.gain = ratios[ratios.size() / 2];
    }
  }
  if (!std::isfinite(r.gain) || std::fabs(r.gain - 1) > camera_.rebaseline_fraction) {
    // A global light jump: not an occluder. Re-baseline.
    r.events = s.tracker.EndAll(frame.index, frame.timestamp_s);
    r.rebaselined = true;
    ++counters_.rebaselines;
    Log()->info("camera '{}': frame {}: global brightness changed by a factor {:.3f} (more than {:.0f}%): "
                "re-baselining the reference",
                camera_.name, frame.index, r.gain, 100 * camera_.rebaseline_fraction);
    ResetReference();
    r.kind = FrameResult::Kind::kReference;
    r.total_ms = Ms(start);
    return r;
  }
  const float g = camera_.gain_compensate ? static_cast<float>(r.gain) : 1.0f;

  // ---- solve
  Eigen::MatrixXf dy = y - g * (*ref);
  if (!s.folded.empty())
    for (size_t i = 0; i < s.folded.size(); ++i)
      if (s.folded[i]) {  // out of the model: contributes nothing, needs no per-frame exclusion
        dy.row(static_cast<Eigen::Index>(i)).setZero();
        valid[i] = 1;
      }
  Eigen::MatrixXd dx;
  const auto solve_start = std::chrono::steady_clock::now();
  const SolveStatus status = SolveDifferential(model_, dy, valid, &dx);
  r.solve_ms = Ms(solve_start);
  r.excluded_pixels = status.excluded_pixels;
  if (!status.ok() || !dx.allFinite()) {
    r.kind = FrameResult::Kind::kFailed;
    r.invalid_reason = status.ok() ? "non-finite map" : status.message;
    ++counters_.frames_failed;
    r.total_ms = Ms(start);
    return r;
  }
  const Eigen::VectorXd raw =
      dx.cols() == 3 ? Eigen::VectorXd(dx * kRec709.cast<double>()) : Eigen::VectorXd(dx.col(0));
  // The matched filter: detection (and the noise it is normalised by) works
  // on S dx. S is linear and the temporal filter's gain is the same for every
  // texel, so smoothing before or after the filter is the same.
  const Eigen::VectorXd d = s.smoothing * raw;

  // ---- integrate and detect
  s.filter.Update(d, s.var_frame, s.var_common);
  const Eigen::VectorXd var = s.filter.variance();
  const std::vector<Blob> blobs =
      DetectBlobs(model_.transport.grid, model_.transport.kept_texels, s.filter.mean(), var, s.detection);
  const std::vector<Blob> single = DetectBlobs(model_.transport.grid, model_.transport.kept_texels, d,
                                               s.var_frame + s.var_common, s.detection);
  r.blobs = static_cast<int>(blobs.size());
  if (!blobs.empty()) r.filtered_peak = blobs.front();
  if (!single.empty()) r.single_peak = single.front();
  // After a camera move the map's directions are wrong: no occluder events.
  if (!s.moved) {
    std::vector<TrackEvent> tracked = s.tracker.Update(frame.index, frame.timestamp_s, blobs);
    r.events.insert(r.events.end(), tracked.begin(), tracked.end());
  }
  for (const TrackEvent& e : r.events)
    if (e.type == TrackEvent::Type::kStart) ++counters_.events_started;
  r.map = s.filter.mean();
  r.kind = FrameResult::Kind::kSolved;
  ++counters_.frames_solved;

  // ---- reference updates
  if (camera_.reference == ReferencePolicy::kEma && !s.tracker.active() && blobs.empty()) {
    const float a = static_cast<float>(s.ema_alpha);
    for (Eigen::Index i = 0; i < y.rows(); ++i)
      if (valid[i]) s.y_ref.row(i) = (1 - a) * s.y_ref.row(i) + a * y.row(i);
  } else if (camera_.reference == ReferencePolicy::kLag) {
    s.lag.push_back(y);
    s.lag_valid.push_back(valid);
    while (static_cast<int>(s.lag.size()) > std::max(1, camera_.reference_lag_frames)) {
      s.lag.pop_front();
      s.lag_valid.pop_front();
    }
  }
  r.total_ms = Ms(start);
  return r;
}

// ------------------------------------------------------------------ events
DaemonEvent ToDaemonEvent(const TrackEvent& e, const std::string& camera, double wall_time_of_frame) {
  DaemonEvent d;
  d.type = e.type == TrackEvent::Type::kStart ? "start" : e.type == TrackEvent::Type::kUpdate ? "update" : "end";
  d.id = e.id;
  d.camera = camera;
  d.frame = e.frame;
  d.wall_time = wall_time_of_frame;
  d.monotonic_s = e.time_s;
  d.azimuth_deg = e.blob.azimuth_deg;
  d.elevation_deg = e.blob.elevation_deg;
  d.extent_deg = e.blob.extent_deg;
  d.sign = e.blob.sign;
  d.score = e.blob.score;
  if (e.type == TrackEvent::Type::kEnd) {
    d.duration_s = e.duration_s;
    d.peak_score = e.peak_score;
    d.peak_azimuth_deg = e.peak_blob.azimuth_deg;
    d.peak_elevation_deg = e.peak_blob.elevation_deg;
  }
  return d;
}

// ------------------------------------------------------------------ sink
StandardSink::StandardSink(const CameraConfig& camera, const std::string& dir, bool keep_results)
    : camera_(camera), dir_(dir), keep_results_(keep_results) {
  fs::create_directories(dir_);
  log_ = std::make_unique<EventLog>((fs::path(dir_) / "events.jsonl").string());
  if (camera_.maps_write != MapsWrite::kNone) {
    RetentionOptions r;
    r.max_files = camera_.maps_max_files;
    r.max_bytes = camera_.maps_max_bytes;
    fs::create_directories(fs::path(dir_) / "maps");
    maps_ = std::make_unique<MapStore>((fs::path(dir_) / "maps").string(), r);
  }
  HookOptions h;
  h.timeout_s = camera_.hook_timeout_s;
  hooks_ = std::make_unique<HookRunner>(h);
}

StandardSink::~StandardSink() {
  if (hooks_) hooks_->WaitIdle(camera_.hook_timeout_s);
}

void StandardSink::OnEvent(const DaemonEvent& e) {
  log_->Append(e);
  ++events_written_;
  last_event_ = EventToJson(e);
  if (e.type == "start") ++open_events_;
  if (e.type == "end") open_events_ = std::max(0L, open_events_ - 1);
  if (keep_results_) events_.push_back(e);
  const std::vector<std::string>* hook = nullptr;
  if (e.type == "start") hook = &camera_.hook_on_start;
  if (e.type == "end") hook = &camera_.hook_on_end;
  if (e.type == "camera_lost") hook = &camera_.hook_on_camera_lost;
  if (e.type == "camera_found") hook = &camera_.hook_on_camera_found;
  if (hook && !hook->empty()) hooks_->Run(*hook, e);
  if (e.type == "start" || e.type == "end")
    Log()->info("camera '{}': event {} #{} {} at azimuth {:.1f} deg, elevation {:.1f} deg, extent {:.1f} deg, score "
                "{:.1f}{} (frame {})",
                camera_.name, e.type, e.id, e.sign < 0 ? "blocked" : "revealed", e.azimuth_deg, e.elevation_deg,
                e.extent_deg, e.score,
                e.type == "end" ? fmt::format(", lasted {:.2f} s, peak score {:.1f}", e.duration_s, e.peak_score) : "",
                e.frame);
  else if (e.type != "update")
    Log()->warn("camera '{}': event {} (frame {}): {}", camera_.name, e.type, e.frame, e.message);
}

void StandardSink::OnFrame(const FrameResult& r, const CameraPipeline& pipeline) {
  ++fps_frames_in_;
  filter_latency_s = pipeline.filter_latency_s();
  if (r.kind == FrameResult::Kind::kSolved) {
    ++fps_frames_solved_;
    solve_ms_.Add(r.solve_ms);
    frame_ms_.Add(r.total_ms);
    bool write = false;
    if (camera_.maps_write == MapsWrite::kAll) write = true;
    if (camera_.maps_write == MapsWrite::kEvery) write = camera_.maps_every > 0 && r.index % camera_.maps_every == 0;
    if (camera_.maps_write == MapsWrite::kEvents) write = pipeline.events_open() || !r.events.empty();
    if (write && maps_) {
      const EnvImage image = pipeline.MapImage(r.map);
      const std::string base = (fs::path(maps_->dir()) / fmt::format("diff_{:07d}", r.index)).string();
      try {
        std::map<std::string, std::string> attributes = MapAttributes(pipeline.model(), "differential (filtered)");
        attributes["frame"] = std::to_string(r.index);
        attributes["camera"] = camera_.name;
        WriteEnvExr(base + ".exr", image, attributes);
        maps_->Add(base + ".exr");
        WriteEnvPreviewPng(base + ".png", image, PreviewKind::kDifferential);
        maps_->Add(base + ".png");
      } catch (const std::exception& e) {  // a full disk must not stop the daemon
        static RateLimitedLog limiter(30);
        long suppressed = 0;
        if (limiter.ShouldLog("maps", &suppressed))
          Log()->error("camera '{}': cannot write map '{}': {} ({} similar suppressed)", camera_.name, base, e.what(),
                       suppressed);
      }
    }
  }
  if (keep_results_) {
    results_.push_back(r);
    results_.back().map.resize(0);  // maps are not kept in memory
  }
  const double now = NowUnix();
  if (fps_window_start_ == 0) fps_window_start_ = now;
  if (now - fps_window_start_ >= 2.0) {
    fps_in_ = fps_frames_in_ / (now - fps_window_start_);
    fps_solved_ = fps_frames_solved_ / (now - fps_window_start_);
    fps_window_start_ = now;
    fps_frames_in_ = fps_frames_solved_ = 0;
  }
  WriteStatus(&pipeline,
              pipeline.camera_moved() ? "camera_moved" : pipeline.counters().frames_solved > 0 ? "running" : "referencing",
              false);
}

void StandardSink::WriteStatus(const CameraPipeline* pipeline, const std::string& state, bool force) {
  const double now = NowUnix();
  if (!force && now - last_status_ < camera_.status_interval_s) return;
  last_status_ = now;
  StatusSnapshot s;
  s.camera = camera_.name;
  s.state = state;
  s.fps_in = fps_in_;
  s.fps_solved = fps_solved_;
  if (pipeline) {
    const PipelineCounters& c = pipeline->counters();
    s.frames_in = c.frames_in;
    s.frames_solved = c.frames_solved;
    s.frames_invalid = c.frames_invalid + c.frames_failed;
    s.noise_sigma = pipeline->noise_sigma();
    s.condition_estimate = pipeline->model().ConditionEstimate();
    s.filter_latency_s = pipeline->filter_latency_s();
  }
  s.frames_skipped = frames_skipped.load();
  s.frames_dropped = frames_dropped.load();
  s.reconnects = reconnects.load();
  s.events = events_written_;
  s.open_events = open_events_;
  s.solve_ms_p50 = solve_ms_.Percentile(50);
  s.solve_ms_p99 = solve_ms_.Percentile(99);
  s.frame_ms_p50 = frame_ms_.Percentile(50);
  s.frame_ms_p99 = frame_ms_.Percentile(99);
  s.last_event = last_event_;
  s.updated_wall_time = now;
  try {
    WriteStatusJson((fs::path(dir_) / "status.json").string(), s);
  } catch (const std::exception& e) {
    Log()->warn("camera '{}': cannot write the status file: {}", camera_.name, e.what());
  }
}

// ------------------------------------------------------------------ run
namespace {

// Bounded queue between capture and solve.
class FrameQueue {
 public:
  explicit FrameQueue(size_t capacity) : capacity_(std::max<size_t>(1, capacity)) {}
  // Live: drop the frame when full (returns false). Replay: wait for room.
  bool Push(SourceFrame&& f, bool drop_when_full, const std::atomic<bool>& stop) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (drop_when_full) {
      if (q_.size() >= capacity_) return false;
    } else {
      while (q_.size() >= capacity_ && !stop.load() && !abandoned_) room_.wait_for(lock, std::chrono::milliseconds(50));
      if (abandoned_) return false;
    }
    q_.push_back(std::move(f));
    ready_.notify_one();
    return true;
  }
  // Control items (camera lost/found, end) travel in order with the frames.
  void PushControl(SourceFrame&& f) {
    std::lock_guard<std::mutex> lock(mutex_);
    q_.push_back(std::move(f));
    ready_.notify_one();
  }
  bool Pop(SourceFrame* f, int timeout_ms) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!ready_.wait_for(lock, std::chrono::milliseconds(timeout_ms), [&] { return !q_.empty(); })) return false;
    *f = std::move(q_.front());
    q_.pop_front();
    room_.notify_one();
    return true;
  }
  void Abandon() {
    std::lock_guard<std::mutex> lock(mutex_);
    abandoned_ = true;
    room_.notify_all();
  }

 private:
  size_t capacity_;
  std::mutex mutex_;
  std::condition_variable ready_, room_;
  std::deque<SourceFrame> q_;
  bool abandoned_ = false;
};

// Control markers carried through the queue in SourceFrame::name.
constexpr const char* kMarkLost = "\x01lost";
constexpr const char* kMarkFound = "\x01found";
constexpr const char* kMarkEnd = "\x01end";

}  // namespace

int RunCamera(const CameraConfig& camera, Model model, FrameSource* source, EventSink* sink,
              const std::atomic<bool>& stop, const RunOptions& options) {
  CameraPipeline pipeline(camera, std::move(model));
  pipeline.set_fps(source->fps());
  FrameQueue queue(static_cast<size_t>(std::max(1, camera.queue_max_frames)));
  StandardSink* standard = dynamic_cast<StandardSink*>(sink);
  const bool live = source->live();

  std::thread capture([&] {
    long skipped_logged = 0;
    while (!stop.load()) {
      SourceFrame f;
      const SourceStatus st = source->Next(&f, stop);
      if (st == SourceStatus::kFrame) {
        if (standard && f.dropped_before) standard->frames_dropped += f.dropped_before;
        if (!queue.Push(std::move(f), live, stop)) {
          if (standard) {
            const long n = ++standard->frames_skipped;
            if (n - skipped_logged >= 100 || skipped_logged == 0) {
              Log()->warn("camera '{}': the solve is behind the camera: {} frames skipped so far", camera.name, n);
              skipped_logged = n;
            }
          }
        }
      } else if (st == SourceStatus::kRetry) {
        continue;
      } else if (st == SourceStatus::kLost) {
        SourceFrame mark;
        mark.name = kMarkLost;
        mark.wall_time = NowUnix();
        queue.PushControl(std::move(mark));
        if (!source->Reconnect(stop)) break;
        if (standard) ++standard->reconnects;
        SourceFrame found;
        found.name = kMarkFound;
        found.wall_time = NowUnix();
        queue.PushControl(std::move(found));
      } else {  // kEnd or kStopped
        break;
      }
    }
    SourceFrame end;
    end.name = kMarkEnd;
    queue.PushControl(std::move(end));
  });

  bool ready_sent = false;
  long last_frame = -1;
  double last_time = 0, last_wall = NowUnix();
  auto emit_all = [&](const std::vector<TrackEvent>& events, double wall) {
    for (const TrackEvent& e : events) sink->OnEvent(ToDaemonEvent(e, camera.name, wall));
  };
  RateLimitedLog limiter(10);
  while (true) {
    SourceFrame f;
    if (!queue.Pop(&f, 200)) {
      if (stop.load()) break;
      continue;
    }
    if (f.name == kMarkEnd) break;
    if (f.name == kMarkLost || f.name == kMarkFound) {
      const bool lost = f.name == kMarkLost;
      if (lost) emit_all(pipeline.EndAll(last_frame, last_time), f.wall_time);
      DaemonEvent e;
      e.type = lost ? "camera_lost" : "camera_found";
      e.camera = camera.name;
      e.frame = last_frame;
      e.wall_time = f.wall_time;
      e.monotonic_s = last_time;
      e.message = lost ? "no frames from " + source->Describe() + "; reopening with back-off"
                       : "reopened " + source->Describe() + "; rebuilding the reference";
      sink->OnEvent(e);
      if (!lost) pipeline.ResetReference();
      if (standard) standard->WriteStatus(&pipeline, lost ? "camera_lost" : "referencing", true);
      if (options.on_status) options.on_status(lost ? "camera lost, reopening" : "camera found");
      continue;
    }
    const FrameResult r = pipeline.Process(f);
    last_frame = r.index;
    last_time = r.timestamp_s;
    last_wall = r.wall_time;
    if (r.kind == FrameResult::Kind::kInvalid || r.kind == FrameResult::Kind::kFailed) {
      long suppressed = 0;
      if (limiter.ShouldLog(r.kind == FrameResult::Kind::kInvalid ? "invalid" : "failed", &suppressed))
        Log()->warn("camera '{}': frame {} ('{}') dropped: {}{}", camera.name, r.index, f.name, r.invalid_reason,
                    suppressed ? fmt::format(" ({} more since the last message)", suppressed) : "");
    } else {
      if (options.on_frame) options.on_frame();
      if (!ready_sent) {
        ready_sent = true;
        if (options.on_ready) options.on_ready();
      }
    }
    // A non-occluder event about this frame.
    auto frame_event = [&](const char* type, std::string message) {
      DaemonEvent e;
      e.type = type;
      e.camera = camera.name;
      e.frame = r.index;
      e.wall_time = r.wall_time;
      e.monotonic_s = r.timestamp_s;
      e.message = std::move(message);
      sink->OnEvent(e);
    };
    emit_all(r.events, r.wall_time);
    if (r.rebaselined)
      frame_event("rebaseline",
                  fmt::format("global brightness changed by a factor {:.3f}; the reference is rebuilt", r.gain));
    if (r.camera_moved) {
      frame_event("camera_moved",
                  fmt::format("the image moved by ({:.2f}, {:.2f}) px against the reference (threshold {} px); "
                              "occluder events stop until the camera is re-aligned and umbrad restarted",
                              r.shift_x, r.shift_y, camera.moved_threshold_px));
      if (standard) standard->WriteStatus(&pipeline, "camera_moved", true);
      if (options.on_status) options.on_status("camera moved: re-align and restart");
    }
    sink->OnFrame(r, pipeline);
  }
  queue.Abandon();
  capture.join();
  emit_all(pipeline.EndAll(last_frame, last_time), last_wall);
  if (standard) standard->WriteStatus(&pipeline, "stopped", true);
  return 0;
}

}  // namespace umbra
