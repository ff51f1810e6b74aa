// libFuzzer harness support: hands a fuzz input to a loader that only takes
// a path. The bytes go to a file in a per-process directory on tmpfs
// (/dev/shm, else $TMPDIR), rewritten for every input: a few microseconds,
// far below the parsers' own cost. Side files that a seed may name (a tiny
// mesh, texture, mask) are written once next to it, so that inputs reach the
// code behind a file reference instead of stopping at "no such file".
// Not thread-safe (libFuzzer runs one input at a time per process).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace umbra::fuzz {

// The directory for this process's inputs (created on first use; removed at exit).
const std::string& InputDir();

// Writes `data` to InputDir()/name and returns that path. Aborts if it cannot be
// written (a broken harness must not pass for a robust parser).
std::string WriteInput(const std::uint8_t* data, std::size_t size, const std::string& name);

// Writes the side files once: tri.obj, tri.ply (one triangle), tex.png (2x2
// 8-bit grey), mask.png (4x4), frame.png (8x8) in InputDir().
void WriteSideFiles();

}  // namespace umbra::fuzz
