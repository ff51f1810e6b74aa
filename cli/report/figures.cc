// One function per figure family; each skips its figures when the report
// has nothing to draw in them (no batches, no sweep, ...).
#include "cli/report/figures.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numeric>

#include <spdlog/fmt/fmt.h>

#include "cli/report/plots.h"

namespace umbra::report {
namespace {

namespace fs = std::filesystem;

// Error vs per-frame time, one series per solver kind (iterative and
// low-rank settings joined in order), the Pareto front ringed; and the
// deviation from the exact solve vs time.
void ErrorPlots(const Report& r, const std::vector<SolverRun>& runs, const std::string& suffix,
                const std::string& note) {
  const fs::path dir(r.out_dir);
  for (int deviation = 0; deviation < 2; ++deviation) {
    PlotSpec p;
    p.title = (deviation ? "Deviation from the exact solve vs per-frame time (single thread)"
                         : "Error vs per-frame time (single thread; truth: path-traced test set)") + note;
    p.xlabel = "median per-frame solve time (ms)";
    p.ylabel = deviation ? "||dx - dx_exact|| / ||dx_exact||" : "RMSE of dx vs true differential (kept texels)";
    std::map<std::string, Series> by_kind;
    std::vector<std::string> order;
    for (const SolverRun& run : runs) {
      std::string key = SolverKindName(run.options.kind);
      if (run.options.kind == SolverKind::kConjugateGradient && !run.options.warm_start) key += " (cold)";
      if (run.options.kind == SolverKind::kConjugateGradient && run.options.warm_start) key += " (warm)";
      const double y = deviation ? run.dev_exact : run.errors.rmse;
      if (deviation && !(y > 0)) continue;
      if (!by_kind.count(key)) {
        order.push_back(key);
        Series s;
        s.name = key;
        s.color = static_cast<int>(order.size() - 1);
        s.marker = static_cast<int>(order.size() - 1);
        s.line = run.options.kind == SolverKind::kLowRank || run.options.kind == SolverKind::kConjugateGradient ||
                 run.options.kind == SolverKind::kGradientDescent;
        by_kind[key] = s;
      }
      by_kind[key].x.push_back(run.t_median_ms);
      by_kind[key].y.push_back(y);
      std::string tag;
      if (run.options.kind == SolverKind::kLowRank) tag = fmt::format("k{}", run.options.rank);
      if (run.options.kind == SolverKind::kConjugateGradient || run.options.kind == SolverKind::kGradientDescent)
        tag = fmt::format("{}", run.options.max_iterations);
      if (!tag.empty()) p.labels.push_back({{run.t_median_ms, y}, tag});
      if (!deviation && run.pareto) p.front.push_back({run.t_median_ms, y});
      if (!deviation && run.dominated_by.empty()) p.front_line.push_back({run.t_median_ms, y});
    }
    for (const std::string& k : order) p.series.push_back(by_kind[k]);
    if (!deviation && std::isfinite(r.machine.bandwidth)) {
      const SolverRun* dense = FindRun(r, "dense");
      if (dense) p.vlines.push_back({dense->floor_ms, "bandwidth floor (A-sized operator)"});
    }
    WritePlot(p, (dir / ((deviation ? "deviation_vs_time" : "error_vs_time") + suffix + ".png")).string());
  }
}

void BatchPlot(const Report& r) {
  if (r.batches.empty()) return;
  const fs::path dir(r.out_dir);
  PlotSpec p;
  p.title = "Batched replay: frames per second vs batch size K (single thread)";
  p.xlabel = "frames per batch K";
  p.ylabel = "frames per second";
  std::map<std::string, int> index;
  for (const Report::Batch& b : r.batches) {
    if (!index.count(b.solver)) {
      index[b.solver] = static_cast<int>(p.series.size());
      Series s;
      s.name = b.solver;
      s.color = static_cast<int>(p.series.size());
      s.marker = static_cast<int>(p.series.size());
      p.series.push_back(s);
    }
    Series& s = p.series[index[b.solver]];
    s.x.push_back(b.k);
    s.y.push_back(b.fps);
  }
  WritePlot(p, (dir / "batched_fps.png").string());
}

// The L-curve, GCV and RMSE against lambda_s, one series per lambda_r.
void LambdaPlots(const Report& r) {
  if (r.lambdas.empty()) return;
  const fs::path dir(r.out_dir);
  const Regularization& def = r.main_facts.regularization;
  for (int which = 0; which < 3; ++which) {
    PlotSpec p;
    p.title = which == 0   ? "L-curve: residual vs solution norm (one curve per lambda_r, lambda_s varies)"
              : which == 1 ? "Generalised cross-validation vs lambda_s"
                           : "RMSE against the true differential vs lambda_s";
    p.xlabel = which == 0 ? "residual norm ||A dx - dy||" : "lambda_s";
    p.ylabel = which == 0 ? "solution norm ||dx||" : which == 1 ? "GCV" : "RMSE vs truth";
    std::map<double, int> index;
    for (const Report::Lambda& l : r.lambdas) {
      if (!l.point.ok) continue;
      if (!index.count(l.point.lambda_r)) {
        index[l.point.lambda_r] = static_cast<int>(p.series.size());
        Series s;
        s.name = fmt::format("lambda_r {:g}", l.point.lambda_r);
        s.color = static_cast<int>(p.series.size());
        s.marker = static_cast<int>(p.series.size());
        p.series.push_back(s);
      }
      Series& s = p.series[index[l.point.lambda_r]];
      const double lsx = l.point.lambda_s > 0 ? l.point.lambda_s : NAN;
      const double x = which == 0 ? l.point.residual_norm : lsx;
      const double y = which == 0 ? l.point.solution_norm : which == 1 ? l.point.gcv : l.errors.rmse;
      s.x.push_back(x);
      s.y.push_back(y);
      const bool is_default = l.point.lambda_s == def.lambda_s && l.point.lambda_r == def.lambda_r;
      if (which == 0 && l.point.lambda_r == def.lambda_r)
        p.labels.push_back({{x, y}, fmt::format("lambda_s {:g}{}", l.point.lambda_s, is_default ? " (shipped default)" : "")});
      else if (is_default)
        p.labels.push_back({{x, y}, "shipped default"});
    }
    if (which > 0) p.vlines.push_back({def.lambda_s, "default lambda_s"});
    WritePlot(p, (dir / (which == 0 ? "lambda_lcurve.png" : which == 1 ? "lambda_gcv.png" : "lambda_rmse.png"))
                       .string());
  }
}

void SnrPlot(const Report& r) {
  if (r.snr.empty()) return;
  const fs::path dir(r.out_dir);
  PlotSpec p;
  p.title = "SSIM of the differential map vs image SNR (Poisson + Gaussian sensor noise)";
  p.xlabel = "image SNR (dB)";
  p.ylabel = "SSIM vs true differential";
  p.logx = p.logy = false;
  Series s;
  s.name = "dense / cholesky";
  for (const Report::Snr& x : r.snr)
    if (std::isfinite(x.snr_image_db)) {
      s.x.push_back(x.snr_image_db);
      s.y.push_back(x.ssim);
    } else {
      p.hlines.push_back({x.ssim, "noise-free frames"});
    }
  p.series.push_back(s);
  WritePlot(p, (dir / "ssim_vs_snr.png").string());
}

// Error vs env resolution, time vs problem size, error vs samples per texel.
void SweepPlots(const Report& r) {
  const fs::path dir(r.out_dir);
  for (int which = 0; which < 3; ++which) {
    PlotSpec p;
    Series chol, dense;
    chol.name = "cholesky (default)";
    dense.name = "dense";
    dense.color = 1;
    dense.marker = 1;
    for (const Report::Sweep& s : r.sweeps) {
      if ((which < 2 && !s.in_resolution) || (which == 2 && !s.in_samples)) continue;
      const double size = static_cast<double>(s.kept_texels) * s.kept_pixels;
      if (which == 0) {
        chol.x.push_back(s.kept_texels), chol.y.push_back(s.cholesky.rmse);
        p.labels.push_back({{static_cast<double>(s.kept_texels), s.cholesky.rmse},
                            fmt::format("{}x{} env, {}x{} px", s.env_h, s.env_w, s.image_w, s.image_h)});
      } else if (which == 1) {
        chol.x.push_back(size), chol.y.push_back(s.t_cholesky_ms);
        dense.x.push_back(size), dense.y.push_back(s.t_dense_ms);
        p.labels.push_back({{size, s.t_cholesky_ms}, fmt::format("{}x{} env, {}x{} px", s.env_h, s.env_w, s.image_w,
                                                                 s.image_h)});
      } else {
        chol.x.push_back(s.spt), chol.y.push_back(s.cholesky.rmse);
      }
    }
    if (chol.x.empty()) continue;
    p.series.push_back(chol);
    if (which == 1) p.series.push_back(dense);
    p.title = which == 0   ? "Error vs env resolution (kept texels)"
              : which == 1 ? "Per-frame time vs problem size (kept pixels x kept texels)"
                           : "Error vs transport samples per texel";
    p.xlabel = which == 0 ? "kept texels N" : which == 1 ? "M x N" : "samples per texel";
    p.ylabel = which == 1 ? "median per-frame ms" : "RMSE vs truth";
    // Keep points in x order for the lines.
    for (Series& s : p.series) {
      std::vector<std::size_t> idx(s.x.size());
      std::iota(idx.begin(), idx.end(), 0);
      std::sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return s.x[a] < s.x[b]; });
      std::vector<double> x, y;
      for (std::size_t i : idx) x.push_back(s.x[i]), y.push_back(s.y[i]);
      s.x = x, s.y = y;
    }
    WritePlot(p, (dir / (which == 0 ? "error_vs_resolution.png" : which == 1 ? "cost_vs_size.png" : "error_vs_samples.png"))
                     .string());
  }
}

}  // namespace

void WritePlots(const Report& r) {
  ErrorPlots(r, r.runs, "", "");
  if (!r.runs_best.empty())
    ErrorPlots(r, r.runs_best, "_best_lambda",
               fmt::format(", lambda_s {:g}, lambda_r {:g}", r.best_lambda_s, r.best_lambda_r));
  BatchPlot(r);
  LambdaPlots(r);
  SnrPlot(r);
  SweepPlots(r);
}

}  // namespace umbra::report
