// What `umbra report` measured, as plain data: the solver runs, batched
// replay, lambda sweep, absolute maps, the peer's results, the model sweeps
// and the noise sweep. Not thread-safe (one RunReport fills one Report).
#pragma once

#include <cmath>
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <yaml-cpp/yaml.h>

#include "cli/report/runs.h"
#include "cli/report/spec.h"
#include "estimator/scene.h"
#include "estimator/solvers.h"
#include "io/atomic_file.h"

namespace umbra::report {

// The main model as summary.md describes it.
struct ModelFacts {
  std::string scene_path;
  int env_height = 0, env_width = 0, image_width = 0, image_height = 0;
  int kept_texels = 0, kept_pixels = 0;
  int samples_per_texel = 0;
  Regularization regularization;  // the shipped lambdas
  double condition_estimate = NAN;
};

ModelFacts FactsOf(const LoadedModel& model);

// Everything RunReport measured, for the CSV, the plots and summary.md.
// Filled step by step by the run functions (sections.h, peer.h); the text
// and plots read only the plain data (never `main`), so tests can fill one
// by hand.
struct Report {
  ReportSpec spec;
  std::string out_dir;
  MachineLimits machine;
  const LoadedModel* main = nullptr;  // the measuring steps' model; null in a hand-made Report
  ModelFacts main_facts;              // what summary.md says about that model
  TestSet set;
  Recording recording;
  std::vector<SolverRun> runs;
  Eigen::MatrixXd dx_exact;
  MapErrors zero;  // the all-zero map (no estimate): the baseline every error is read against
  // The same solvers at the lambda sweep's best pair (by the truth), if asked.
  std::vector<SolverRun> runs_best;
  double best_lambda_s = NAN, best_lambda_r = NAN;
  std::unique_ptr<Model> best_model;
  // batched replay
  struct Batch {
    std::string solver;
    int k = 0;
    double ms_per_batch = 0, ms_per_frame = 0, fps = 0, gflops = 0, gemm_fraction = 0;
  };
  std::vector<Batch> batches;
  double batch_vs_frame_rel = NAN;
  // lambda sweep
  struct Lambda {
    LambdaPoint point;
    MapErrors errors;
  };
  std::vector<Lambda> lambdas;
  // absolute
  struct Absolute {
    std::string method;
    double ms = 0, rmse = NAN, rel_rmse = NAN, ssim = NAN, correlation = NAN;
    int iterations = 0;
    bool converged = true;
  };
  std::vector<Absolute> absolute;
  std::string absolute_note;
  // peer
  bool peer_ran = false;
  std::string peer_note;
  YAML::Node peer;
  // sweeps
  struct Sweep {
    std::string scene;
    int env_h = 0, env_w = 0, image_w = 0, image_h = 0, spt = 0, kept_texels = 0, kept_pixels = 0;
    MapErrors cholesky, dense;
    double t_cholesky_ms = 0, t_dense_ms = 0, t_cholesky_p99 = 0, t_dense_p99 = 0;
    double a_bytes = 0, p_bytes = 0, model_bytes = 0, build_seconds = 0;
    bool in_resolution = false, in_samples = false;
  };
  std::vector<Sweep> sweeps;
  // noise
  struct Snr {
    NoiseLevel level;
    double snr_image_db = 0, snr_diff_db = 0, ssim = 0, rmse = 0, rel_rmse = 0, loc_median = 0, scale = 0,
           rel_rmse_scaled = 0;
  };
  std::vector<Snr> snr;
  double total_seconds = 0;
};


// Atomic file writes (io/atomic_file.h); throw with the path on failure.
void WriteText(const std::string& path, const std::string& text);
template <typename T>
void WriteRaw(const std::string& path, const T* data, std::size_t count) {
  WriteFileAtomically(path, reinterpret_cast<const char*>(data), count * sizeof(T));
}

// The run labelled `label` in r.runs, or null.
const SolverRun* FindRun(const Report& r, const std::string& label);

}  // namespace umbra::report
