// The NumPy/SciPy peer (scripts/peer_solve.py): the main model's matrices
// and frames exported to OUT/peer/ with a manifest.json, the script run
// single-threaded, and its JSON read back. A missing interpreter or a
// failing script is a note in the report, never an error.
#pragma once

#include <string>

#include "cli/report/measurements.h"

namespace umbra::report {

// Writes A, B, dy, the exact/default/dense maps, D's edges and
// manifest.json into OUT/peer/ (after RunAbsolute, which adds the absolute
// frame's y and ADMM map). Throws if a file cannot be written.
void ExportForPeer(const Report& r);

// Runs the peer unless `skip` or the spec has none; fills r->peer and
// r->peer_ran, or r->peer_note with the reason it did not run.
void RunPeer(Report* r, bool skip);

// The peer's number `key`, NAN if the peer did not run or the key is
// missing, null or not a number.
double PeerNumber(const Report& r, const std::string& key);

// The peer's BLAS by name, from the library paths it loaded ("unknown" if
// the peer did not run).
std::string PeerBlas(const Report& r);

}  // namespace umbra::report
