// The report's figures (PNG, plots.h) from a filled Report, into its
// out_dir: error_vs_time.png, deviation_vs_time.png (and *_best_lambda.png),
// batched_fps.png, lambda_{lcurve,gcv,rmse}.png, ssim_vs_snr.png,
// error_vs_resolution.png, cost_vs_size.png, error_vs_samples.png; each only
// when the report has its data. Throws if a file cannot be written.
#pragma once

#include "cli/report/measurements.h"

namespace umbra::report {

void WritePlots(const Report& r);

}  // namespace umbra::report
