// The report's measuring steps after the solver comparison, each filling
// its part of a Report from r->main's model: batched replay, the lambda
// sweep (and the comparison again at its best pair), the absolute maps, the
// model sweeps and the sensor-noise sweep; and the example map previews.
// Single-threaded callers only (they time what they run).
#pragma once

#include <string>
#include <vector>

#include "cli/report/measurements.h"

namespace umbra::report {

// Previews of one frame's maps (the middle differential frame) into
// OUT/maps/: the truth (if prefix is empty) and a few solvers, each PNG
// scaled to its own 99th percentile of |value|. Nothing without frames.
void WriteExampleMaps(const Report& r, const Model& model, const std::vector<SolverRun>& runs,
                      const std::string& prefix);

// Batched solves of dense_f32, cholesky_nocheck and lowrank (rank <= 128) at
// every spec.batch_sizes, and the batch-vs-per-frame agreement at K = 8.
void RunBatches(Report* r, SolverFactory* factory);

// Every (lambda_s, lambda_r) pair of the spec, scored against the truth.
void RunLambdaSweep(Report* r);

// If the spec asks (lambda_sweep.compare_solvers): the solver comparison
// again at the sweep's best pair by the truth, into r->runs_best.
void RunBestLambdaComparison(Report* r, const std::vector<SolverOptions>& settings);

// The reference frame's absolute map (ADMM and clipped unconstrained)
// against the HDRI; a note instead if the spec has no hdri. Writes the
// peer's NNLS inputs to OUT/peer/.
void RunAbsolute(Report* r);

// Cholesky and dense on every sweep model.
void RunSweeps(Report* r, const std::vector<const LoadedModel*>& models);

// The dense solver at every spec.snr_sweep noise level.
void RunSnr(Report* r);

}  // namespace umbra::report
