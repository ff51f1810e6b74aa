// `umbra report SPEC.yaml -o DIR`: error against run time for every solver
// of estimator/solvers.h, on frames rendered by the independent path tracer
// (never A x), plus the lambda sweep, batched replay, the machine's limits,
// the NumPy/SciPy peer and the sweeps over env resolution, samples per texel
// and sensor noise (docs/BENCHMARKS.md shows the latest run).
//
// The spec is cli/report/spec.h. The steps: runs.h (test set, solver runs,
// machine, models), sections.h (batches, lambdas, absolute maps, sweeps),
// peer.h (the NumPy/SciPy peer), figures.h / plots.h (PNG plots) and
// summary.h (summary.md, results.csv); measurements.h holds what they share.
//
// DIR receives results.csv (one row per measurement, a `section` column),
// summary.md (tables, the acceptance list with measured numbers,
// the lambda recommendation), *.png plots (OpenCV), maps/ (previews of one
// frame's maps) and peer/ (the exported matrices and the peer's JSON).
// Timings run single-threaded.
#pragma once

#include <string>

#include "cli/report/spec.h"

namespace umbra {

struct ReportOptions {
  std::string spec;
  std::string output_dir;
  bool skip_peer = false;  // do not run the Python peer even if the spec names it
  // If set: also write DOCS/BENCHMARKS.md (how to regenerate, then the
  // summary) and copy the plots to DOCS/benchmarks/*.png.
  std::string docs_dir;
  bool quiet = false;
};

// Runs the report and writes DIR; returns the exit code (0). Throws on a bad
// spec (ConfigError), a missing recording ("run scripts/make_report_frames.sh")
// or a model that cannot be built.
int RunReport(const ReportOptions& options);

}  // namespace umbra
