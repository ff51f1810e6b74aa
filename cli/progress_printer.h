// The CLI's progress printer for long work (transport builds, renders,
// report runs): a redrawn bar on a terminal, a log line every 10% otherwise.
#pragma once

#include <string>

#include "estimator/progress.h"

namespace umbra {

// Nothing (an empty callback) when quiet.
ProgressCallback MakeProgressPrinter(const std::string& label, const std::string& unit, bool quiet);

}  // namespace umbra
