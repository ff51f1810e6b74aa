#include "daemon/pipeline/albedo_refresh.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>
#include <utility>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/outputs.h"
#include "io/model_file.h"
#include "io/model_images.h"

namespace umbra {

namespace fs = std::filesystem;

namespace {
std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }
}  // namespace

// ------------------------------------------------------------------ sampler

bool RefreshSampler::Observe(double timestamp_s, bool busy) {
  quiet_run_ = busy ? 0 : quiet_run_ + 1;
  // A source that starts over (a looped recording) moves time back: measure from there.
  if (have_sample_ && timestamp_s < last_sample_s_) have_sample_ = false;
  if (!quiet()) return false;
  return !have_sample_ || timestamp_s - last_sample_s_ >= every_s_;
}

void RefreshSampler::Sampled(double timestamp_s) {
  have_sample_ = true;
  last_sample_s_ = timestamp_s;
}

// --------------------------------------------------------------------- ring

bool LightingRing::Offer(AlbedoFrame frame, Eigen::VectorXd shading, long index) {
  if (!shading.allFinite() || !(shading.norm() > 0)) return false;
  if (size() < capacity_) {
    frames_.push_back(std::move(frame));
    shadings_.push_back(std::move(shading));
    indices_.push_back(index);
    diversity_ = LightingDiversity(shadings_);
    return true;
  }
  // Full: the swap that raises the diversity most, if one does.
  int best = -1;
  double best_diversity = diversity_;
  for (int k = 0; k < size(); ++k) {
    std::vector<Eigen::VectorXd> trial = shadings_;
    trial[static_cast<size_t>(k)] = shading;
    const double d = LightingDiversity(trial);
    if (d > best_diversity) {
      best_diversity = d;
      best = k;
    }
  }
  if (best < 0) return false;
  frames_[static_cast<size_t>(best)] = std::move(frame);
  shadings_[static_cast<size_t>(best)] = std::move(shading);
  indices_[static_cast<size_t>(best)] = index;
  diversity_ = best_diversity;
  return true;
}

// ------------------------------------------------------------------- report

std::string AlbedoRefreshJson(const AlbedoRefreshReport& r) {
  std::string frames;
  for (long f : r.frames) frames += (frames.empty() ? "" : ",") + std::to_string(f);
  return fmt::format(
      "{{\"wall_time\": {:.3f}, \"frames\": [{}], \"diversity\": {}, \"residual_before\": {}, \"residual_after\": {}, "
      "\"accepted\": {}, \"iterations\": {}, \"mean_albedo\": {}, \"seconds\": {}, \"error\": {}}}",
      r.wall_time, frames, JsonNumber(r.diversity), JsonNumber(r.residual_before), JsonNumber(r.residual_after),
      r.accepted ? "true" : "false", r.iterations, JsonNumber(r.mean_albedo), JsonNumber(r.seconds),
      r.error.empty() ? std::string("null") : JsonString(r.error));
}

namespace {

// The wall_time of refresh.jsonl's last line; 0 if there is none.
double LastRefreshWallTime(const std::string& path) {
  std::ifstream in(path);
  std::string line, last;
  while (std::getline(in, line))
    if (!line.empty()) last = line;
  const std::string key = "\"wall_time\": ";
  const auto at = last.find(key);
  if (at == std::string::npos) return 0;
  try {
    return std::stod(last.substr(at + key.size()));
  } catch (const std::exception&) {
    return 0;
  }
}

}  // namespace

// ---------------------------------------------------------------- refresher

struct AlbedoRefresher::Job {
  std::vector<AlbedoFrame> frames;
  std::vector<long> indices;
  double diversity = 0;
  std::atomic<bool> cancel{false};
  std::atomic<bool> done{false};
  AlbedoRefreshReport report;  // written by the job before `done`
};

std::string AlbedoRefresher::Dir(const std::string& state_dir) { return (fs::path(state_dir) / "albedo").string(); }
std::string AlbedoRefresher::ModelPath(const std::string& state_dir) {
  return (fs::path(Dir(state_dir)) / "albedo.model").string();
}

AlbedoRefresher::AlbedoRefresher(const CameraConfig& camera, std::string white_model, std::string state_dir,
                                 EventSink* inner, std::function<void()> swap)
    : options_(camera.albedo),
      camera_name_(camera.name),
      white_model_(std::move(white_model)),
      dir_(Dir(state_dir)),
      model_path_(ModelPath(state_dir)),
      inner_(inner),
      swap_(std::move(swap)),
      sampler_(camera.albedo.quiet_frames, camera.albedo.sample_every_s),
      ring_(camera.albedo.frames) {
  last_refresh_wall_ = LastRefreshWallTime((fs::path(dir_) / "refresh.jsonl").string());
}

AlbedoRefresher::~AlbedoRefresher() {
  if (job_) job_->cancel = true;
  if (thread_.joinable()) thread_.join();
}

void AlbedoRefresher::OnFrame(const FrameResult& result, const PipelineView& view) {
  inner_->OnFrame(result, view);
  const bool busy = result.kind != FrameResult::Kind::kSolved || view.events_open || view.camera_moved ||
                    !result.events.empty() || result.blobs > 0 || result.unexplained || result.camera_moved ||
                    result.rebaselined;
  const bool take = sampler_.Observe(result.timestamp_s, busy);
  if (job_ && job_->done.load()) Finish();
  if (pending_swap_ && !swapped_ && sampler_.quiet()) {
    swapped_ = true;
    Log()->info("camera '{}': restarting on the refreshed albedo model", camera_name_);
    swap_();
  }
  if (swapped_) return;  // a restart is asked for: nothing more to collect here
  if (take && view.image && view.model) Sample(result, view);
  if (!job_ && ring_.size() >= options_.frames && ring_.diversity() >= options_.min_diversity &&
      (last_refresh_wall_ == 0 || NowUnix() - last_refresh_wall_ >= options_.every_s))
    StartJob();
}

void AlbedoRefresher::Sample(const FrameResult& result, const PipelineView& view) {
  const Model& model = *view.model;
  if (model.transport.channels != 1) return;  // checked at start-up; the ring is grey
  SourceFrame frame;
  frame.image = *view.image;
  frame.is_linear_float = view.image_is_linear_float;
  frame.index = result.index;
  frame.timestamp_s = result.timestamp_s;
  PreparedFrame prepared;
  std::string why;
  if (!preprocessor_.Prepare(frame, model, &prepared, &why, /*check_timestamp=*/false)) return;
  if (prepared.y.cols() != 1) prepared.y = Luminance(prepared.y);
  Eigen::MatrixXd x;
  if (!SolveDifferential(model, prepared.y, prepared.valid, &x).ok()) return;
  const Eigen::VectorXd shading = TransportTimes(model, 0, x.cast<float>()).cast<double>().rowwise().mean();
  sampler_.Sampled(result.timestamp_s);
  AlbedoFrame f{std::move(prepared.y), std::move(prepared.valid)};
  const bool kept = ring_.Offer(std::move(f), shading, result.index);
  Log()->debug("camera '{}': albedo refresh: frame {} {} (ring {} of {}, lighting diversity {:.3g})", camera_name_,
               result.index, kept ? "kept" : "not kept (adds no lighting)", ring_.size(), ring_.capacity(),
               ring_.diversity());
}

void AlbedoRefresher::StartJob() {
  auto job = std::make_shared<Job>();
  job->frames = ring_.frames();
  job->indices = ring_.indices();
  job->diversity = ring_.diversity();
  job_ = job;
  last_refresh_wall_ = NowUnix();  // a failed job is not retried before every_s either
  Log()->info("camera '{}': albedo refresh started on {} frames (lighting diversity {:.3g}), at low priority",
              camera_name_, job->frames.size(), job->diversity);
  const AlbedoRefreshOptions o = options_;
  const std::string white_path = white_model_, dir = dir_, model_path = model_path_;
  thread_ = std::thread([job, o, white_path, dir, model_path] {
    // The lowest CPU priority for this thread alone (Linux: a thread's nice value is its own).
    setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), 19);
    const auto start = std::chrono::steady_clock::now();
    AlbedoRefreshReport& r = job->report;
    r.frames = job->indices;
    r.diversity = job->diversity;
    try {
      const Model white = LoadModel(white_path, /*derive_compact=*/false);
      AlbedoOptions options;
      options.iterations = o.iterations;
      options.scale.albedo = o.mean_albedo;
      options.should_stop = [job] { return job->cancel.load(); };
      // The current model: the last refresh's if it belongs to this white model, else the white one.
      std::vector<Eigen::MatrixXd> env(job->frames.size());
      {
        Model current;
        bool have_current = false;
        if (fs::exists(model_path)) {
          try {
            current = LoadModel(model_path, /*derive_compact=*/false);
            have_current = current.scene_hash == white.scene_hash + "+albedo" &&
                           current.transport.kept_pixels == white.transport.kept_pixels &&
                           current.transport.kept_texels == white.transport.kept_texels;
          } catch (const std::exception&) {
            have_current = false;
          }
        }
        if (have_current) options.initial = RowAlbedoRatio(white, current);
        const Model& m = have_current ? current : white;
        for (size_t k = 0; k < job->frames.size(); ++k) {
          if (job->cancel.load()) throw AlbedoCancelled();
          NonNegativeReport report;
          if (!EstimateNonNegative(m, job->frames[k].y, job->frames[k].valid, options.solver, &env[k], &report).ok())
            throw std::runtime_error(fmt::format("the current model's solve of ring frame {} failed", k));
        }
        r.residual_before = RelativeResidual(m, job->frames, env);
      }
      AlbedoResult result = EstimateAlbedo(white, job->frames, options);
      r.residual_after = RelativeResidual(result.model, job->frames, result.env);
      r.iterations = result.iterations;
      r.mean_albedo = result.mean_albedo;
      r.accepted = r.residual_after <= (1 - o.min_improvement) * r.residual_before;
      if (r.accepted && !job->cancel.load()) {
        fs::create_directories(dir);
        // The picture first, the model last: a failure before the model is
        // written (a full disk) leaves the running model the current one.
        std::map<std::string, std::string> attributes = MapAttributes(white, "albedo");
        attributes["albedo_mean"] = fmt::format("{:.6g}", result.mean_albedo);
        attributes["albedo_convention"] = "mean over fitted pixels";
        attributes["albedo_iterations"] = std::to_string(result.iterations);
        attributes["albedo_frames"] = std::to_string(job->frames.size());
        WriteAlbedoImage((fs::path(dir) / "albedo.exr").string(), white.transport, result.albedo, result.fitted,
                         attributes);
        Model out = std::move(result.model);
        // Never taken for the scene's own model by a build.
        out.scene_hash = white.scene_hash + "+albedo";
        SaveModel(out, model_path);
      }
    } catch (const AlbedoCancelled&) {
      r.error = "cancelled: the camera stopped";
      r.accepted = false;
    } catch (const std::exception& e) {
      r.error = e.what();
      r.accepted = false;
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    r.wall_time = NowUnix();
    try {
      fs::create_directories(dir);
      std::ofstream log((fs::path(dir) / "refresh.jsonl").string(), std::ios::app);
      log << AlbedoRefreshJson(r) << '\n';
      log.flush();
      if (!log) throw std::runtime_error("write failed");
    } catch (const std::exception& e) {
      if (r.error.empty()) r.error = std::string("cannot append to refresh.jsonl: ") + e.what();
    }
    job->done = true;
  });
}

void AlbedoRefresher::Finish() {
  if (thread_.joinable()) thread_.join();
  const AlbedoRefreshReport r = job_->report;
  job_.reset();
  if (!r.error.empty()) {
    Log()->error("camera '{}': albedo refresh failed after {:.1f} s, the model is unchanged: {}", camera_name_,
                 r.seconds, r.error);
    return;
  }
  if (!r.accepted) {
    Log()->info("camera '{}': albedo refresh not kept: the ring's relative residual {:.4g} -> {:.4g} drops by less "
                "than {:g} ({:.1f} s)",
                camera_name_, r.residual_before, r.residual_after, options_.min_improvement, r.seconds);
    return;
  }
  Log()->info("camera '{}': albedo refreshed from {} frames in {:.1f} s ({} updates, mean albedo {:.3g}): the ring's "
              "relative residual {:.4g} -> {:.4g}; '{}' written, restarting the camera on it once no event is open",
              camera_name_, r.frames.size(), r.seconds, r.iterations, r.mean_albedo, r.residual_before,
              r.residual_after, model_path_);
  pending_swap_ = true;
}

}  // namespace umbra
