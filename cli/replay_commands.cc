#include "cli/replay_commands.h"

#include <cstdio>
#include <memory>

#include <CLI/CLI.hpp>

#include "cli/replay.h"

namespace umbra {

void AddReplayCommands(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<ReplayOptions>();
  auto* rp = app.add_subcommand("replay", "run umbrad's pipeline over a recording: events, maps and a summary in --out");
  rp->add_option("model", o->model_or_config, "scene (.yaml), model file, or umbrad configuration (with cameras:)")
      ->required()
      ->check(CLI::ExistingFile);
  rp->add_option("recording", o->recording, "recording directory, recording.yaml, numbered-image folder or video")
      ->required();
  rp->add_option("--out", o->output_dir, "output directory")->required();
  rp->add_option("--camera", o->camera, "with a configuration: the camera to use (default: the first)");
  rp->add_option("--filter", o->filter, "override the temporal filter: none, mean or kalman");
  rp->add_option("--lambdas", o->lambdas,
                 "override the solve's regularization: LAMBDA_S,LAMBDA_R, or 'scene' for the scene's (default: "
                 "the configuration's, else umbrad's 1e-2,1e-4)");
  rp->add_option("--tolerance", o->tolerance_deg, "azimuth tolerance for the ground-truth score, degrees");
  rp->add_flag("--realtime", o->realtime, "pace the frames at the recorded rate");
  rp->add_option("--batch", o->batch_frames,
                 "frames solved together when not --realtime (default 16; 1 = frame by frame, the live path; the "
                 "events are the same)")
      ->check(CLI::Range(1, 4096));
  rp->add_option("--fps", o->fps, "frame rate (needed for a plain folder of images; overrides a recording's)");
  rp->callback([o, &run] {
    run = [o] {
      const ReplaySummary summary = RunReplay(*o);
      std::printf("replayed %ld frames in %.2f s (%.1f frames/s): %ld events; summary in %s/summary.md\n",
                  summary.frames, summary.seconds, summary.fps, summary.events, o->output_dir.c_str());
      if (summary.truth_frames > 0)
        std::printf("  ground truth: tracked %ld of %ld detectable frames within %.1f deg (%.1f%%), median error "
                    "%.2f deg; single frames alone %.1f%%; %ld false-alarm frames of %ld without occluder\n",
                    summary.tracked_frames, summary.detectable_frames, o->tolerance_deg,
                    100 * summary.tracked_fraction, summary.median_error_deg, 100 * summary.single_localised_fraction,
                    summary.false_alarm_frames, summary.absent_frames);
      return 0;
    };
  });
}

}  // namespace umbra
