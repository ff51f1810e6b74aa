// The report's text from a filled Report: summary.md (the acceptance list
// with measured numbers, the tables, the lambda recommendation, the limits
// of the run) and results.csv (one row per measurement: section, name,
// param, metric, value). Pure functions of the Report: no file is touched,
// no model is needed (r.main is not read), so a hand-made Report works. A
// report without differential frames gives text without example maps.
#pragma once

#include <string>

#include "cli/report/measurements.h"

namespace umbra::report {

std::string SummaryMarkdown(const Report& r);
std::string ResultsCsv(const Report& r);

}  // namespace umbra::report
