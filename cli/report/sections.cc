// Each step measures on r->main's model in the calling thread; the solve
// loops are the ones whose timings summary.md reports.
#include "cli/report/sections.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include <spdlog/fmt/fmt.h>

#include "estimator/conventions.h"
#include "estimator/metrics.h"
#include "estimator/regularizer.h"
#include "io/image_io.h"
#include "io/model_file.h"
#include "io/model_images.h"

namespace umbra::report {

namespace fs = std::filesystem;

// Previews of one frame's maps (the middle differential frame): the truth
// and a few solvers, each PNG scaled to its own 99th percentile of |value|.
void WriteExampleMaps(const Report& r, const Model& model, const std::vector<SolverRun>& runs,
                      const std::string& prefix) {
  const fs::path dir = fs::path(r.out_dir) / "maps";
  fs::create_directories(dir);
  if (r.set.dy.cols() == 0) return;
  const Eigen::Index j = r.set.dy.cols() / 2;
  const int frame = r.set.frame_index[static_cast<std::size_t>(j)];
  if (prefix.empty()) {
    const EnvImage truth = KeptToEnvImage(model.transport, r.set.truth.col(j));
    WriteEnvPreviewPng((dir / fmt::format("frame_{:05d}_truth.png", frame)).string(), truth, PreviewKind::kDifferential);
  }
  for (const SolverRun& run : runs) {
    const std::string& l = run.label;
    if (l != "cholesky" && l != "lowrank_k16" && l != "lowrank_k128" && l != "cg_it5_cold" && l != "gd_it10" &&
        l != "gd_it1000")
      continue;
    const EnvImage map = KeptToEnvImage(model.transport, run.dx.col(j));
    WriteEnvPreviewPng((dir / fmt::format("frame_{:05d}_{}{}.png", frame, prefix, l)).string(), map,
                       PreviewKind::kDifferential);
  }
}

void RunBatches(Report* r, SolverFactory* factory) {
  const Model& model = r->main->model;
  const Eigen::MatrixXf& dy = r->set.dy;
  if (dy.cols() == 0) return;  // the batches cycle through the frames: none, no batches
  std::vector<SolverOptions> solvers;
  SolverOptions o;
  // The batches are float GEMMs whatever the per-frame product: dense_f32
  // is the per-frame solver they must equal.
  o.kind = SolverKind::kDenseFloat;
  solvers.push_back(o);
  o.kind = SolverKind::kCholeskyNoCheck;
  solvers.push_back(o);
  o.kind = SolverKind::kLowRank;
  o.rank = std::min(128, model.kept_texels());
  solvers.push_back(o);
  for (const SolverOptions& options : solvers) {
    auto solver = factory->Make(options);
    const std::string name = options.kind == SolverKind::kCholeskyNoCheck ? "cholesky"
                             : options.kind == SolverKind::kDenseFloat    ? "dense"
                                                                          : options.Label();
    for (int k : r->spec.batch_sizes) {
      Eigen::MatrixXf batch(dy.rows(), k), dx;
      for (int j = 0; j < k; ++j) batch.col(j) = dy.col(j % dy.cols());
      solver->SolveBatch(batch, &dx);  // warm-up
      std::vector<double> times;
      const auto start = Clock::now();
      while (times.size() < 3 || (Seconds(start, Clock::now()) < 0.2 && times.size() < 200)) {
        const auto a = Clock::now();
        const SolveStatus status = solver->SolveBatch(batch, &dx);
        times.push_back(Seconds(a, Clock::now()));
        if (!status.ok()) throw std::runtime_error("batched " + name + " failed: " + status.message);
        if (Seconds(start, Clock::now()) > 3) break;
      }
      Report::Batch b;
      b.solver = name;
      b.k = k;
      b.ms_per_batch = 1e3 * Median(times);
      b.ms_per_frame = b.ms_per_batch / k;
      b.fps = 1e3 / b.ms_per_frame;
      b.gflops = solver->cost().flops_per_frame * k / (b.ms_per_batch / 1e3) / 1e9;
      b.gemm_fraction = b.gflops * 1e9 / r->machine.gemm_flops;
      r->batches.push_back(b);
      if (options.kind == SolverKind::kDenseFloat && k == std::min<int>(8, static_cast<int>(dy.cols()))) {
        Eigen::MatrixXd one, per_frame(model.kept_texels(), k);
        for (int j = 0; j < k; ++j) {
          solver->Solve(batch.col(j), &one);
          per_frame.col(j) = one.col(0);
        }
        r->batch_vs_frame_rel = RelDiff(dx.cast<double>(), per_frame);
      }
    }
  }
}

void RunLambdaSweep(Report* r) {
  const Model& model = r->main->model;
  if (r->spec.lambda_s.empty()) return;
  const Eigen::MatrixXd ata = NormalMatrix(model);
  const Eigen::MatrixXd dtd = SmoothnessGram(model.transport.grid, model.transport.kept_texels);
  for (double ls : r->spec.lambda_s)
    for (double lr : r->spec.lambda_r) {
      Report::Lambda l;
      l.point = EvaluateLambdas(model, ata, dtd, r->set.dy, ls, lr);
      if (l.point.ok) l.errors = Errors(model, r->set, l.point.dx);
      l.point.dx.resize(0, 0);
      r->lambdas.push_back(std::move(l));
    }
}

void RunBestLambdaComparison(Report* r, const std::vector<SolverOptions>& settings) {
  if (!r->spec.lambda_compare_solvers) return;
  // The same comparison at the sweep's best lambdas by the truth: is the
  // exact solve dominated because of the solver or because of the lambdas?
  const Model& model = r->main->model;
  const Report::Lambda* best = nullptr;
  for (const Report::Lambda& l : r->lambdas)
    if (l.point.ok && (!best || l.errors.rmse < best->errors.rmse)) best = &l;
  if (!best) return;
  r->best_lambda_s = best->point.lambda_s;
  r->best_lambda_r = best->point.lambda_r;
  r->best_model = std::make_unique<Model>(model);
  r->best_model->regularization = Regularization{r->best_lambda_s, r->best_lambda_r};
  for (std::size_t g = 0; g < r->best_model->systems.size(); ++g)
    r->best_model->systems[g] = BuildChannelSystem(model.transport.A[g], model.transport.grid,
                                                   model.transport.kept_texels, r->best_model->regularization,
                                                   "model at the best lambdas");
  Log()->info("report: solvers again at lambda_s {:g}, lambda_r {:g}", r->best_lambda_s, r->best_lambda_r);
  SolverFactory best_factory(*r->best_model);
  Eigen::MatrixXd exact;
  r->runs_best = CompareSolvers(*r->best_model, r->set, settings, r->spec, r->machine, &best_factory, &exact);
  WriteExampleMaps(*r, *r->best_model, r->runs_best, "best_lambda_");
  for (SolverRun& run : r->runs_best) run.dx.resize(0, 0);
}

void RunAbsolute(Report* r) {
  const Model& model = r->main->model;
  if (r->spec.hdri.empty()) {
    r->absolute_note = "no `hdri` in the spec: the absolute estimates were not scored";
    return;
  }
  if (!r->recording.env.empty() && fs::path(r->recording.env).filename() != fs::path(r->spec.hdri).filename())
    Log()->warn("{}: hdri '{}' is not the recording's env '{}'", r->spec.file, r->spec.hdri, r->recording.env);
  const Transport& t = model.transport;
  const EnvImage env = LoadHdriAsEnv(r->spec.hdri, t.grid.height, t.grid.width, r->recording.rotation_deg);
  Eigen::VectorXd truth(model.kept_texels());
  for (int k = 0; k < model.kept_texels(); ++k) {
    const int texel = t.kept_texels[k];
    const int row = texel / t.grid.width, col = texel % t.grid.width;
    const double lum = env.channels == 3 ? Luminance<double>(env.at(row, col, 0), env.at(row, col, 1), env.at(row, col, 2))
                                          : env.at(row, col, 0);
    truth[k] = lum * r->recording.exposure;
  }
  const Eigen::MatrixXf y = r->set.y.col(r->spec.reference_frame);
  auto score = [&](Report::Absolute* a, const Eigen::MatrixXd& x) {
    const Eigen::VectorXd e = Full(t, x.col(0)), tr = Full(t, truth);
    std::vector<std::uint8_t> mask = r->set.mask;
    a->rmse = MaskedRmse(e, tr, mask);
    a->rel_rmse = (x.col(0) - truth).norm() / truth.norm();
    a->ssim = MaskedSsim(t.grid, e, tr, mask);
    const Eigen::VectorXd xc = x.col(0).array() - x.col(0).mean(), tc = truth.array() - truth.mean();
    a->correlation = xc.dot(tc) / std::max(xc.norm() * tc.norm(), 1e-300);
  };
  {
    NonNegativeOptions options;
    options.max_iterations = r->spec.absolute_max_iterations;
    options.tolerance = r->spec.absolute_tolerance;
    Eigen::MatrixXd x;
    NonNegativeReport rep;
    const auto a = Clock::now();
    const SolveStatus status = EstimateNonNegative(model, y, {}, options, &x, &rep);
    Report::Absolute abs;
    abs.method = "nonnegative_admm";
    abs.ms = 1e3 * Seconds(a, Clock::now());
    if (!status.ok()) throw std::runtime_error("EstimateNonNegative failed: " + status.message);
    abs.iterations = rep.iterations;
    abs.converged = rep.converged;
    score(&abs, x);
    r->absolute.push_back(abs);
    // For the peer's NNLS.
    WriteRaw((fs::path(r->out_dir) / "peer" / "x_admm.f64").string(), x.data(), static_cast<std::size_t>(x.size()));
    WriteRaw((fs::path(r->out_dir) / "peer" / "y_abs.f32").string(), y.data(), static_cast<std::size_t>(y.size()));
  }
  {
    Eigen::MatrixXd x;
    std::vector<double> times;
    for (int i = 0; i < 5; ++i) {
      const auto a = Clock::now();
      const SolveStatus status = EstimateClippedUnconstrained(model, y, {}, &x);
      times.push_back(Seconds(a, Clock::now()));
      if (!status.ok()) throw std::runtime_error("EstimateClippedUnconstrained failed: " + status.message);
    }
    Report::Absolute abs;
    abs.method = "unconstrained_clipped";
    abs.ms = 1e3 * Median(times);
    score(&abs, x);
    r->absolute.push_back(abs);
  }
  r->absolute_note = fmt::format(
      "truth: '{}' resampled to {}x{} (solid-angle averages), luminance times the exposure {}; the frames have "
      "interreflections (the model has none), so both estimates carry that model error",
      r->spec.hdri, t.grid.height, t.grid.width, r->recording.exposure);
}

void RunSweeps(Report* r, const std::vector<const LoadedModel*>& models) {
  for (const LoadedModel* lm : models) {
    const Model& model = lm->model;
    Report::Sweep s;
    s.scene = lm->scene_path;
    s.env_h = model.transport.grid.height;
    s.env_w = model.transport.grid.width;
    s.image_w = model.transport.image_width;
    s.image_h = model.transport.image_height;
    s.spt = lm->scene.model.samples_per_texel;
    s.kept_texels = model.kept_texels();
    s.kept_pixels = model.kept_pixels();
    s.build_seconds = lm->build_seconds;
    s.in_resolution = std::find(r->spec.resolution_sweep.begin(), r->spec.resolution_sweep.end(), lm->scene_path) !=
                      r->spec.resolution_sweep.end();
    s.in_samples = std::find(r->spec.samples_sweep.begin(), r->spec.samples_sweep.end(), lm->scene_path) !=
                   r->spec.samples_sweep.end();
    const TestSet set = MakeTestSet(model, r->recording, r->spec, r->spec.sensor, r->spec.sensor_seed, lm->scene_path);
    SolverFactory factory(model);
    SolverOptions o;
    o.kind = SolverKind::kCholesky;
    const SolverRun chol = RunSolver(&factory, o, model, set, r->spec.min_samples, r->spec.seconds_per_solver);
    o.kind = SolverKind::kDenseOperator;
    const SolverRun dense = RunSolver(&factory, o, model, set, r->spec.min_samples, r->spec.seconds_per_solver);
    s.cholesky = chol.errors;
    s.dense = dense.errors;
    s.t_cholesky_ms = chol.t_median_ms;
    s.t_cholesky_p99 = chol.t_p99_ms;
    s.t_dense_ms = dense.t_median_ms;
    s.t_dense_p99 = dense.t_p99_ms;
    const ModelMemory mem = MemoryOf(model);
    s.a_bytes = static_cast<double>(mem.transport_bytes);
    s.model_bytes = static_cast<double>(mem.Total());
    s.p_bytes = static_cast<double>(dense.cost.operator_bytes);
    r->sweeps.push_back(s);
    Log()->info("sweep {}: env {}x{}, image {}x{}, spt {}: RMSE {:.4g}, cholesky {:.3f} ms, dense {:.3f} ms", s.scene,
                s.env_h, s.env_w, s.image_w, s.image_h, s.spt, s.cholesky.rmse, s.t_cholesky_ms, s.t_dense_ms);
  }
}

void RunSnr(Report* r) {
  if (r->spec.snr_sweep.empty()) return;
  const Model& model = r->main->model;
  const TestSet clean =
      MakeTestSet(model, r->recording, r->spec, NoiseLevel{0, 0}, r->spec.sensor_seed, r->main->scene_path);
  SolverFactory factory(model);
  SolverOptions o;
  o.kind = SolverKind::kDenseOperator;
  auto solver = factory.Make(o);
  for (std::size_t l = 0; l < r->spec.snr_sweep.size(); ++l) {
    const NoiseLevel& level = r->spec.snr_sweep[l];
    const TestSet set =
        MakeTestSet(model, r->recording, r->spec, level, r->spec.sensor_seed + 1000 * (l + 1), r->main->scene_path);
    Eigen::MatrixXd dx(model.kept_texels(), set.dy.cols()), one;
    for (Eigen::Index j = 0; j < set.dy.cols(); ++j) {
      solver->Solve(set.dy.col(j), &one);
      dx.col(j) = one.col(0);
    }
    Report::Snr s;
    s.level = level;
    const double noise_image = (set.y - clean.y).cast<double>().squaredNorm();
    const double noise_diff = (set.dy - clean.dy).cast<double>().squaredNorm();
    s.snr_image_db = noise_image > 0 ? 10 * std::log10(clean.y.cast<double>().squaredNorm() / noise_image) : INFINITY;
    s.snr_diff_db = noise_diff > 0 ? 10 * std::log10(clean.dy.cast<double>().squaredNorm() / noise_diff) : INFINITY;
    const MapErrors e = Errors(model, set, dx);
    s.ssim = e.ssim;
    s.rmse = e.rmse;
    s.rel_rmse = e.rel_rmse;
    s.scale = e.scale;
    s.rel_rmse_scaled = e.rel_rmse_scaled;
    s.loc_median = e.loc_median_deg;
    r->snr.push_back(s);
  }
}

}  // namespace umbra::report
