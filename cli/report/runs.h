// The report's measurements on one model: the recording and its truth, the
// test set (frames prepared for a model at a noise level), error metrics
// against the truth, timed solver runs and the Pareto front, the machine's
// limits and the models (built or loaded from the cache). Everything runs in
// the calling thread; RunReport caps TBB at one thread before timing.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <spdlog/spdlog.h>

#include "cli/report/spec.h"
#include "estimator/model.h"
#include "estimator/solvers.h"
#include "io/exr_io.h"
#include "io/scene_file.h"

namespace umbra::report {

using Clock = std::chrono::steady_clock;

// The "cli" logger if registered, else spdlog's default.
std::shared_ptr<spdlog::logger> Log();

double Seconds(Clock::time_point a, Clock::time_point b);
// NAN for an empty sample; q in [0, 1], nearest-rank.
double Percentile(std::vector<double> v, double q);
double Median(std::vector<double> v);  // NAN for an empty sample
double Mean(const std::vector<double>& v);  // NAN for an empty sample
// ||a - b|| / ||b|| (b's norm floored at 1e-300).
double RelDiff(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b);

// The recording as loaded once: native frames and their ground truth.
struct Recording {
  std::string path;
  std::vector<cv::Mat> frames;      // as decoded (linear float for EXR recordings)
  bool linear = false;              // frames are linear float (noise is applied by the report)
  std::vector<EnvImage> truth;      // true differential maps (HDRI radiance)
  std::vector<bool> has_occluder;
  std::vector<Eigen::Vector3d> occluder_direction;  // world, unit
  double exposure = 1;              // radiance -> image value
  double rotation_deg = 0;
  std::string env;                  // generator.env as recorded
  std::string generator_command;
};

// Throws std::runtime_error naming the spec or recording.yaml if the
// recording is missing (run scripts/make_report_frames.sh), has no truth, has
// fewer than 2 frames or fewer than reference_frame + 1.
Recording LoadRecording(const ReportSpec& spec);

// Frames prepared for one model at one noise level.
struct TestSet {
  Eigen::MatrixXf y;      // [M x frames] all frames (kept pixels)
  Eigen::MatrixXf dy;     // [M x F] every frame but the reference, minus the reference
  Eigen::MatrixXd truth;  // [N x F] true differential, image units (exposure applied)
  std::vector<int> frame_index;
  std::vector<bool> has_occluder;
  std::vector<Eigen::Vector3d> direction;
  std::vector<std::uint8_t> mask;  // full grid, 1 = kept
  int invalid_pixels = 0;         // kept pixels invalid in some frame (their dy is zeroed)
};

// Applies the sensor noise (seeded per frame: seed + frame) to linear frames
// and gathers the model's kept pixels. Throws for a colour model or a truth
// whose env the model's env does not divide.
TestSet MakeTestSet(const Model& model, const Recording& rec, const ReportSpec& spec, const NoiseLevel& noise,
                    std::uint64_t seed, const std::string& scene_path);

// A kept-texel vector on the full grid (0 elsewhere).
Eigen::VectorXd Full(const Transport& t, const Eigen::Ref<const Eigen::VectorXd>& kept);

struct MapErrors {
  double rmse = 0, rel_rmse = 0, ssim = 0, loc_median_deg = NAN, loc_max_deg = NAN;
  // The least-squares scale of dx onto the truth (pooled over frames) and
  // the relative RMSE after it: how much of the error is amplitude alone.
  double scale = NAN, rel_rmse_scaled = NAN;
};

// Errors of dx [N x F] against the test set's truth, averaged over frames.
MapErrors Errors(const Model& model, const TestSet& set, const Eigen::MatrixXd& dx);

struct SolverRun {
  SolverOptions options;
  std::string label;
  MapErrors errors;
  double dev_exact = NAN;  // ||dx - dx_exact|| / ||dx_exact||, pooled over frames
  double t_median_ms = NAN, t_p99_ms = NAN;
  int samples = 0;
  SolverCost cost;
  double floor_ms = NAN;   // bytes_per_frame / bandwidth
  double bandwidth_fraction = NAN, gemm_fraction = NAN;
  bool pareto = false;
  std::string dominated_by;  // a faster run with any lower RMSE (empty = none)
  Eigen::MatrixXd dx;
};

// One setting over every differential frame, then timed: at least
// min_samples solves, at most about seconds_budget. Throws if a solve fails.
SolverRun RunSolver(SolverFactory* factory, const SolverOptions& options, const Model& model, const TestSet& set,
                    int min_samples, double seconds_budget);

// Non-dominated runs: nothing is both faster and more accurate, where
// "more accurate" means an RMSE lower by more than kParetoTolerance
// (relative). 1%: eight frames cannot resolve smaller differences (and the
// report's own yardstick for "as accurate" is 1%). `dominated_by` names the
// fastest run that dominates at any margin (the strict reading).
constexpr double kParetoTolerance = 0.01;
void MarkPareto(std::vector<SolverRun>* runs);

struct MachineLimits {
  double read_bandwidth = 0;  // bytes/s, a streaming read (sum) over 256 MiB
  double gemv_bandwidth = 0;  // bytes/s of A^T y on the main model's A
  double bandwidth = 0;       // the larger: the floor's divisor
  double gemm_flops = 0;      // float GEMM 2048^3, flop/s
  std::string cpu;
};

// About a second: a 256 MiB stream, 20 GEMVs on the model's A, three SGEMMs.
MachineLimits MeasureMachine(const Model& model);

struct LoadedModel {
  std::string scene_path;
  Scene scene;
  Model model;
  double build_seconds = 0;  // 0 = loaded from the cache
};

// The scene's model from spec.model_cache if up to date, else built (in
// parallel) and saved there.
LoadedModel GetModel(const ReportSpec& spec, const std::string& scene_path, bool quiet);

// Every setting on one model: the exact reference first (deviations are
// measured against it, written to *exact_out), then each run with its
// limits, then the front.
std::vector<SolverRun> CompareSolvers(const Model& model, const TestSet& set, const std::vector<SolverOptions>& settings,
                                      const ReportSpec& spec, const MachineLimits& machine, SolverFactory* factory,
                                      Eigen::MatrixXd* exact_out);

}  // namespace umbra::report
