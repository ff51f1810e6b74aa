// summary.md and results.csv (cli/report/summary.h) from a small hand-made
// Report: the acceptance rows, the Pareto front and the lambda verdict say
// what the numbers imply, the tables carry the numbers, and a report
// without differential frames gives text without example maps.
#include "cli/report/summary.h"

#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cli/report/runs.h"

namespace umbra::report {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

SolverRun Run(SolverKind kind, int rank, double t_ms, double rmse, double dev, double floor_ms) {
  SolverRun run;
  run.options.kind = kind;
  run.options.rank = rank;
  run.label = run.options.Label();
  run.t_median_ms = t_ms;
  run.t_p99_ms = 1.5 * t_ms;
  run.samples = 100;
  run.errors.rmse = rmse;
  run.errors.ssim = 0.5;
  run.dev_exact = dev;
  run.floor_ms = floor_ms;
  run.bandwidth_fraction = floor_ms / t_ms;
  run.gemm_fraction = 0.1;
  run.cost.bytes_per_frame = 1048576;
  return run;
}

Report::Lambda Lambda(double ls, double lr, double gcv, double rmse) {
  Report::Lambda l;
  l.point.lambda_s = ls;
  l.point.lambda_r = lr;
  l.point.gcv = gcv;
  l.point.ok = true;
  l.errors.rmse = rmse;
  return l;
}

// Three frames (reference 0), a 100-texel model at lambdas (1, 0.01); dense
// is faster than cholesky and more than 1% more accurate: cholesky is off
// the front, and so is cholesky_double.
Report HandMade() {
  Report r;
  r.spec.file = "spec.yaml";
  r.spec.recording = "frames";
  r.recording.frames.resize(3);
  r.set.dy = Eigen::MatrixXf::Zero(4, 2);
  r.set.frame_index = {1, 2};
  r.main_facts.scene_path = "scene.yaml";
  r.main_facts.env_height = 8;
  r.main_facts.env_width = 16;
  r.main_facts.kept_texels = 100;
  r.main_facts.kept_pixels = 256;
  r.main_facts.regularization = Regularization{1.0, 0.01};
  r.machine.cpu = "Test CPU";
  r.machine.bandwidth = r.machine.read_bandwidth = r.machine.gemv_bandwidth = 10e9;
  r.machine.gemm_flops = 100e9;
  r.runs = {Run(SolverKind::kCholeskyDouble, 0, 2.0, 0.100, 0, 1.6),
            Run(SolverKind::kCholesky, 0, 1.0, 0.100, 1e-5, 0.8),
            Run(SolverKind::kDenseOperator, 0, 0.5, 0.098, 1e-4, 0.25),
            Run(SolverKind::kLowRank, 4, 0.1, 0.200, 0.5, 0.05),
            Run(SolverKind::kLowRank, 16, 0.2, 0.1005, 0.005, 0.1)};
  MarkPareto(&r.runs);
  r.zero.rmse = 0.15;
  r.lambdas = {Lambda(0.1, 0.01, 1.0, 0.12), Lambda(1.0, 0.01, 1.1, 0.098)};
  r.peer_note = "--skip-peer: the NumPy/SciPy peer was not run";
  return r;
}

TEST(Summary, ParetoFrontIsWhatTheNumbersImply) {
  const Report r = HandMade();
  const std::string md = SummaryMarkdown(r);
  EXPECT_THAT(md, HasSubstr("solvers missing: cg, gd, refactor; cholesky dominated, dense on the front; at any "
                            "margin: cholesky by dense | **NOT met** |"));
  EXPECT_THAT(md, HasSubstr("| (front at the shipped lambdas) | dense, lowrank_k4, lowrank_k16 | |"));
  // The solver table: P only on the front.
  EXPECT_THAT(md, HasSubstr("| cholesky | 0.1 |"));
  EXPECT_THAT(md, HasSubstr("| 1.00 | 1.50 | 100 |"));
  EXPECT_THAT(md, HasSubstr("| 0.1005 |"));
  EXPECT_THAT(md, HasSubstr("| dense | 0.098 | 0 (-: -) | 0.5 | - / - | 0.0001 | 0.50 | 0.75 | 100 | 0.0 MiB | 0.25 | "
                            "50% | 10.0% | P |"));
  EXPECT_THAT(md, HasSubstr("| cholesky_double | 0.1 | 0 (-: -) | 0.5 | - / - | 0 | 2.00 | 3.00 | 100 | 0.0 MiB | "
                            "1.60 | 80% | 10.0% |  |"));
}

TEST(Summary, AcceptanceRowsFollowTheNumbers) {
  const std::string md = SummaryMarkdown(HandMade());
  // 1.0 ms against a 0.8 ms floor is within 1.5x; 0.5 against 0.25 is not.
  EXPECT_THAT(md, HasSubstr("| cholesky: within 1.5x of the bandwidth floor of its bytes (1.0 MiB per frame) | "
                            "1.00 ms vs floor 0.80 ms: 1.25x | **met** |"));
  EXPECT_THAT(md, HasSubstr("| dense: within 1.5x of the bandwidth floor of its bytes (1.0 MiB per frame) | "
                            "0.50 ms vs floor 0.25 ms: 2.00x | **NOT met** |"));
  // The fastest rank within 1% of the exact RMSE (0.1): k16, not the faster k4.
  EXPECT_THAT(md, HasSubstr("fastest such rank: lowrank_k16 (RMSE 0.1005 vs exact 0.1, +0.50%)"));
  EXPECT_THAT(md, HasSubstr("lowrank_k16: deviation 0.005, 0.20 ms"));
  // Without the peer its rows say so rather than pass or fail.
  EXPECT_THAT(md, HasSubstr("maps agree to - | not run |"));
  EXPECT_THAT(md, HasSubstr("- The NumPy/SciPy peer did not run: --skip-peer"));
}

TEST(Summary, LambdaVerdictFollowsTheSweep) {
  const std::string md = SummaryMarkdown(HandMade());
  EXPECT_THAT(md, HasSubstr("GCV picks lambda_s 0.1, lambda_r 0.01 (RMSE 0.12); the truth's best is lambda_s 1, "
                            "lambda_r 0.01 (RMSE 0.098); the shipped default (lambda_s 1, lambda_r 0.01) has RMSE "
                            "0.098 (+0.0% vs the best); the default's GCV exceeds the minimum by 10.000%"));
  EXPECT_THAT(md, HasSubstr("| **met** by the truth's minimum on the rendered test set"));
  EXPECT_THAT(md, HasSubstr("| 0.1 | 0.01 | 0 | 0 | 0.0 | 1 **min** | 0.12 | 0 | - |"));
  EXPECT_THAT(md, HasSubstr("| 1 (default) | 0.01 | 0 | 0 | 0.0 | 1.1 | 0.098 **min** | 0 | - |"));

  // The default off the truth's minimum and not GCV's pick: not met.
  Report r = HandMade();
  r.lambdas = {Lambda(0.1, 0.01, 1.0, 0.09), Lambda(1.0, 0.01, 1.1, 0.098)};
  const std::string other = SummaryMarkdown(r);
  EXPECT_THAT(other, HasSubstr("(+8.9% vs the best); the default's GCV exceeds the minimum by 10.000% | **NOT met** |"));
  EXPECT_THAT(other, HasSubstr("consider shipping it"));

  // No default pair in the sweep.
  r.lambdas = {Lambda(0.1, 0.01, 1.0, 0.09)};
  EXPECT_THAT(SummaryMarkdown(r), HasSubstr("the sweep does not include the default pair | **NOT met** |"));
}

TEST(Summary, CsvHasOneRowPerMeasurement) {
  const std::string csv = ResultsCsv(HandMade());
  EXPECT_THAT(csv, HasSubstr("section,name,param,metric,value\n"));
  EXPECT_THAT(csv, HasSubstr("\nmachine,sgemm_2048,,GFLOP_per_s,100\n"));
  EXPECT_THAT(csv, HasSubstr("\nsolvers,cholesky,,rmse,0.1\n"));
  EXPECT_THAT(csv, HasSubstr("\nsolvers,cholesky,,pareto,0\n"));
  EXPECT_THAT(csv, HasSubstr("\nsolvers,lowrank_k16,rank=16,pareto,1\n"));
  EXPECT_THAT(csv, HasSubstr("\nlambda,sweep,lambda_s=1;lambda_r=0.01,gcv,1.1\n"));
}

TEST(Summary, NoDifferentialFramesNoMapsNoCrash) {
  Report r = HandMade();
  r.set.dy.resize(4, 0);
  r.set.frame_index.clear();
  const std::string md = SummaryMarkdown(r);
  EXPECT_THAT(md, HasSubstr("0 differential frames"));
  EXPECT_THAT(md, Not(HasSubstr("Maps of differential frame")));
  EXPECT_THAT(md, HasSubstr("- One test set: 0 differential frames"));
  // Nothing measured at all: still a summary and a CSV header.
  Report empty;
  empty.recording.frames.resize(1);
  const std::string bare = SummaryMarkdown(empty);
  EXPECT_THAT(bare, HasSubstr("# umbra solver report"));
  EXPECT_THAT(bare, HasSubstr("no rank in the spec is within 1% of the exact RMSE | **NOT met** |"));
  EXPECT_THAT(ResultsCsv(empty), HasSubstr("section,name,param,metric,value\n"));
}

}  // namespace
}  // namespace umbra::report
