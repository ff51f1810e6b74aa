// Recorded sequences with ground truth: `umbra render SCENE --env HDRI
// --sequence SPEC.yaml -o DIR` renders every frame independently (seed =
// base seed + frame index) with the single-frame renderer and sensor
// (cli/render_frame.h) and writes a recording (io/recording.h,
// recordings/README.md) with per-frame ground truth.
//
// SPEC.yaml, strictly checked (unknown keys are errors naming FILE:LINE:KEY):
//   frames: 60                     # required, >= 1
//   fps: 30                        # required, > 0
//   start_time: "2026-06-01T12:00:00Z"   # optional ISO 8601 (this is the default)
//   render_seed: per_frame         # optional: per_frame (seed + i, the default) or common
//                                  # (every frame renders with the base seed: common random
//                                  # numbers, so the renderer's Monte Carlo error is the same in
//                                  # every frame and cancels in differences, as a real scene's
//                                  # static part does; sensor noise stays independent per frame)
//   kind: distant_occluder         # required: distant_occluder | walking_occluder | drift | jump | static |
//                                  #   near_object
//   # distant_occluder and walking_occluder: optional present_frames: [first, last]
//   # (inclusive): the occluder exists on those frames only and moves over them
//   # (default: all frames), so a sequence can start and end empty.
//   # distant_occluder: a dark silhouette composited into the full-res HDRI;
//   # pixels with elevation in [lo, hi] and |azimuth - az(t)| <= width / 2
//   # are multiplied by transmission; az(t) moves linearly from start (frame 0)
//   # to end (last frame). All required except transmission (default 0.05).
//   azimuth_start_deg: 0
//   azimuth_end_deg: 180
//   elevation_deg: [0, 30]
//   width_deg: 15
//   transmission: 0.05
//   # walking_occluder: a capsule mesh standing on z = ground_z, walking
//   # linearly from path_start (frame 0) to path_end (last frame).
//   path_start: [3, -2]            # required, metres (x, y)
//   path_end: [3, 2]               # required
//   height_m: 1.75                 # optional (default)
//   radius_m: 0.225                # optional (default)
//   albedo: 0.1                    # optional (default)
//   ground_z: 0                    # optional (default)
//   # drift: env scaled by 1 + amplitude * sin(2 pi t / period_s), both required
//   amplitude: 0.1
//   period_s: 5
//   # jump: env scaled by 1 before frame_index, by factor from it on; both required
//   frame_index: 30
//   factor: 1.5
//   # near_object: a box standing on z = ground_z (axis-aligned), meant to be near the
//   # object and in the camera's view (something the distant-light model cannot
//   # explain); optional present_frames as above (it does not move).
//   box_center: [0, 0.45]          # required, metres (x, y)
//   box_size_m: [0.15, 0.15, 0.15] # required, metres (x, y, z), each > 0
//   albedo: 0.3                    # optional (default 0.1)
//   ground_z: 0                    # optional (default)
//   # static: no further keys
#pragma once

#include <array>
#include <string>

#include "estimator/path_tracer.h"
#include "estimator/scene.h"
#include "estimator/sensor.h"

namespace umbra {

enum class SequenceKind { kDistantOccluder, kWalkingOccluder, kDrift, kJump, kStatic, kNearObject };

struct SequenceSpec {
  std::string file;  // the spec's path
  int frames = 0;
  double fps = 0;
  std::string start_time = "2026-06-01T12:00:00Z";
  bool common_render_seed = false;  // render_seed: common
  SequenceKind kind = SequenceKind::kStatic;
  // distant_occluder
  double azimuth_start_deg = 0, azimuth_end_deg = 0;
  std::array<double, 2> elevation_deg{0, 0};
  double width_deg = 0, transmission = 0.05;
  // walking_occluder
  std::array<double, 2> path_start{0, 0}, path_end{0, 0};
  double height_m = 1.75, radius_m = 0.225, albedo = 0.1, ground_z = 0;
  // near_object
  std::array<double, 2> box_center{0, 0};
  std::array<double, 3> box_size{0, 0, 0};
  // drift / jump
  double amplitude = 0, period_s = 0;
  int frame_index = 0;
  double factor = 1;
  std::string text;  // the file's contents (recorded in recording.yaml's generator)

  // Occluder kinds: the occluder is present on frames [present_first, present_last] only
  // (all frames by default); -1 = not set.
  int present_first = -1, present_last = -1;
  bool Present(int i) const {
    return i >= (present_first < 0 ? 0 : present_first) && i <= (present_last < 0 ? frames - 1 : present_last);
  }
  // Fraction of the occluder's way (azimuth sweep or walking path) at frame i:
  // (i - first) / (last - first) over the frames it is present, 0 for one frame.
  double Progress(int i) const {
    const int first = present_first < 0 ? 0 : present_first;
    const int last = present_last < 0 ? frames - 1 : present_last;
    return last > first ? static_cast<double>(i - first) / (last - first) : 0.0;
  }
  // Global env scale at frame i (drift, jump; 1 otherwise).
  double GlobalScale(int i) const;
};

// Reads and checks a spec; throws ConfigError.
SequenceSpec LoadSequenceSpec(const std::string& path);


struct SequenceRunSettings {
  std::string scene, env, spec, output_dir;
  double rotate_deg = 0;
  RenderOptions render;  // render.seed is the base seed
  SensorOptions sensor;
  bool linear = false;      // EXR frames
  bool bits_given = false;  // --bits was given
  bool quiet = false;
  int width = 0;  // render this many pixels across (UseScaledCamera); 0 = the scene camera's
};

// Renders the sequence into settings.output_dir; returns the exit code (0).
// Throws on bad settings (std::invalid_argument), a bad spec (ConfigError)
// or I/O failures.
int RunSequence(const SequenceRunSettings& settings);

}  // namespace umbra
