// The daemon's albedo refresh (`albedo: {refresh: true}`, docs/ALBEDO.md):
// the per-pixel albedo of `umbra albedo`, re-estimated now and then from
// the camera's own event-free frames, and the camera restarted on it.
//
// - RefreshSampler decides which frames are sampled: solved frames with no
//   event open and no blob, no unexplained change and no camera move in the
//   last quiet_frames frames (an occluder's shadow must never be painted into
//   the albedo), at most one per sample_every_s of the source's time.
// - LightingRing keeps up to `frames` sampled frames whose lightings differ
//   as much as it can: a frame is added while the ring has room, and when
//   it is full it replaces the member whose swap raises the ring's
//   LightingDiversity (estimator/albedo.h) the most, if any does.
// - AlbedoRefresher (an EventSink in front of the camera's sinks) feeds
//   them, and once the ring is diverse enough and every_s has passed since
//   the last refresh (wall clock, remembered in NAME/albedo/refresh.jsonl)
//   runs the alternation on a copy of the ring in a thread at the lowest
//   CPU priority, starting from the current albedo. The result is kept only
//   if it lowers the ring's relative residual by min_improvement against the
//   current model: then NAME/albedo/albedo.model (written atomically),
//   albedo.exr and its preview, and a line in refresh.jsonl; a kept or
//   refused result is logged either way. The camera is asked to restart on
//   the new model (`swap`) from the pipeline's thread at the first quiet
//   frame after the job.
//
// The job holds the white model, the current and the new one while it runs
// (three models' memory; seconds to minutes of one core at low priority).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>

#include "daemon/config.h"
#include "daemon/pipeline/preprocess.h"
#include "daemon/pipeline/sink.h"
#include "estimator/albedo.h"

namespace umbra {

// Which frames may be sampled. Not thread-safe.
class RefreshSampler {
 public:
  RefreshSampler(int quiet_frames, double sample_every_s) : quiet_frames_(quiet_frames), every_s_(sample_every_s) {}
  // One frame in stream order. `busy`: not a clean solved frame (an event open
  // or starting or ending, a blob, an unexplained change, a camera move, a
  // reference or failed frame). True when this frame is to be sampled; the
  // caller then calls Sampled() if it took it.
  bool Observe(double timestamp_s, bool busy);
  void Sampled(double timestamp_s);
  // The last quiet_frames frames (this one included) were all quiet.
  bool quiet() const { return quiet_run_ >= quiet_frames_; }

 private:
  int quiet_frames_;
  double every_s_;
  long quiet_run_ = 0;
  bool have_sample_ = false;
  double last_sample_s_ = 0;
};

// The ring of sampled frames. Not thread-safe.
class LightingRing {
 public:
  explicit LightingRing(int capacity) : capacity_(capacity) {}
  // `shading`: the frame's model shading (A x of its regularised solve, one
  // value per kept pixel) on which the diversity is measured. True if kept.
  bool Offer(AlbedoFrame frame, Eigen::VectorXd shading, long index);
  double diversity() const { return diversity_; }
  int size() const { return static_cast<int>(frames_.size()); }
  int capacity() const { return capacity_; }
  const std::vector<AlbedoFrame>& frames() const { return frames_; }
  const std::vector<long>& indices() const { return indices_; }  // the frames' stream indices

 private:
  int capacity_;
  std::vector<AlbedoFrame> frames_;
  std::vector<Eigen::VectorXd> shadings_;
  std::vector<long> indices_;
  double diversity_ = 0;
};

// What one refresh found (also a line of refresh.jsonl).
struct AlbedoRefreshReport {
  double wall_time = 0;          // when it ended, seconds since the Unix epoch
  std::vector<long> frames;      // the ring's stream indices
  double diversity = 0;
  double residual_before = 0, residual_after = 0;  // RelativeResidual, current model / refreshed
  bool accepted = false;
  int iterations = 0;
  double mean_albedo = 0;
  double seconds = 0;
  std::string error;             // non-empty: the job failed (what), nothing was changed
};
// The report as one JSON object (no newline).
std::string AlbedoRefreshJson(const AlbedoRefreshReport& r);

class AlbedoRefresher : public EventSink {
 public:
  // `inner` gets every call first. `white_model`: the camera's uniform-albedo
  // model file; `state_dir` the camera's (albedo/ goes under it); `swap` is
  // called from the pipeline's thread, once, when a refreshed model is saved
  // and the camera is quiet: the camera should restart on it.
  AlbedoRefresher(const CameraConfig& camera, std::string white_model, std::string state_dir, EventSink* inner,
                  std::function<void()> swap);
  ~AlbedoRefresher() override;  // cancels a running job and waits for it (at most one refactor)
  AlbedoRefresher(const AlbedoRefresher&) = delete;
  AlbedoRefresher& operator=(const AlbedoRefresher&) = delete;

  void OnEvent(const DaemonEvent& event) override { inner_->OnEvent(event); }
  void OnFrame(const FrameResult& result, const PipelineView& view) override;
  void OnState(CameraState state, const PipelineView& view) override { inner_->OnState(state, view); }

  // NAME/albedo/ and the files in it.
  static std::string Dir(const std::string& state_dir);
  static std::string ModelPath(const std::string& state_dir);

 private:
  struct Job;
  void Sample(const FrameResult& result, const PipelineView& view);
  void StartJob();
  void Finish();

  AlbedoRefreshOptions options_;
  std::string camera_name_, white_model_, dir_, model_path_;
  EventSink* inner_;
  std::function<void()> swap_;
  RefreshSampler sampler_;
  LightingRing ring_;
  Preprocessor preprocessor_;
  double last_refresh_wall_ = 0;  // 0 = never (from refresh.jsonl)
  bool pending_swap_ = false;  // a refreshed model is saved: swap at the next quiet frame
  bool swapped_ = false;
  std::shared_ptr<Job> job_;
  std::thread thread_;
};

}  // namespace umbra
