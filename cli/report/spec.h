// The `umbra report` spec: SPEC.yaml read into ReportSpec (the report's
// options). Pure data plus one loader; no measurement happens here.
//
// SPEC.yaml (strictly checked: an unknown key, a wrong type or a missing
// required key is a ConfigError "FILE:LINE: KEY: what is wrong"; paths are
// relative to the spec file):
//   recording: ../../out/report-frames   # required: a recording with truth/diff_%05d.exr
//                                        # (scripts/make_report_frames.sh renders it)
//   scene: ../demo/scene.yaml            # required: the main model's scene
//   model_cache: ../../out/report-models # required: models built from the scenes are kept here
//   hdri: ../../assets/hdri/park.exr     # optional: the recording's HDRI (absolute truth)
//   reference_frame: 0                   # optional: the frame every differential is taken against
//   sensor: {photons_per_unit: 2500, read_noise: 0.004, seed: 1}   # noise applied to the linear frames
//   solvers:                             # required, non-empty; per entry:
//     - {kind: cholesky}                 #   kind: a SolverKindName (estimator/solvers.h)
//     - {kind: lowrank, ranks: [32, 128]}       # lowrank needs ranks
//     - {kind: cg, iterations: [1, 10], warm_start: true}  # cg and gd need iterations
//   timing: {min_samples: 24, seconds_per_solver: 0.5}    # optional
//   batch_sizes: [1, 8, 32, 128, 256]    # optional
//   lambda_sweep: {lambda_s: [...], lambda_r: [...], compare_solvers: true}
//                                        # optional; compare_solvers: run the solver comparison
//                                        # again at the sweep's best pair (by the truth)
//   absolute: {max_iterations: 5000, tolerance: 1.0e-5}  # optional (needs hdri)
//   snr_sweep: [{photons_per_unit: 0, read_noise: 0}, ...]  # optional
//   resolution_sweep: [scene files]      # optional: error and cost vs env / image size
//   samples_sweep: [scene files]         # optional: error vs samples per texel
//   peer: {python: /usr/bin/python3, script: ../../scripts/peer_solve.py, lstsq_frames: 1, repeats: 5,
//          reference_ms: 6.9}            # reference_ms: a quoted peer time (an OpenBLAS figure)
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "estimator/solvers.h"

namespace umbra {

struct NoiseLevel {
  double photons_per_unit = 0;  // shot noise: photons at image value 1 (0 = none)
  double read_noise = 0;        // Gaussian sigma, image units
};

struct ReportSolverEntry {
  SolverKind kind = SolverKind::kCholesky;
  std::vector<int> ranks;       // lowrank
  std::vector<int> iterations;  // cg, gd
  bool warm_start = true;       // cg
};

struct ReportSpec {
  std::string file;  // the spec's path
  std::string recording, scene, model_cache, hdri;  // resolved paths (hdri may be empty)
  int reference_frame = 0;
  NoiseLevel sensor{2500, 0.004};
  std::uint64_t sensor_seed = 1;
  std::vector<ReportSolverEntry> solvers;
  int min_samples = 24;
  double seconds_per_solver = 0.5;
  std::vector<int> batch_sizes{1, 8, 32, 128, 256};
  std::vector<double> lambda_s, lambda_r;  // empty = no sweep
  bool lambda_compare_solvers = false;
  int absolute_max_iterations = 5000;
  double absolute_tolerance = 1e-5;
  std::vector<NoiseLevel> snr_sweep;
  std::vector<std::string> resolution_sweep, samples_sweep;  // resolved scene paths
  std::string python, peer_script;  // empty = no peer
  int peer_lstsq_frames = 1, peer_repeats = 5;
  double peer_reference_ms = 0;  // 0 = none

  // Every solver setting of `solvers`, expanded (one per rank / cap).
  std::vector<SolverOptions> SolverSettings() const;
};

// Reads and checks a spec. Throws ConfigError naming FILE:LINE:KEY.
ReportSpec LoadReportSpec(const std::string& path);

}  // namespace umbra
