// Start-up check that the CPU runs the instruction set the binary was
// compiled for (UMBRA_NATIVE=ON compiles with -march=native, so a binary
// copied to an older CPU would die of SIGILL somewhere in Eigen). Linked into
// every executable (umbra_executable in CMakeLists.txt): a constructor in
// isa_check.cc, compiled for plain x86-64, runs it before main and before the
// static initialisers of the natively compiled code, prints one line and exits
// with status 1 if an extension is missing. C strings only: an inline
// std::string member could be linked from a natively compiled object.
// Thread-safety: runs once, before any thread exists; the functions are pure.
#pragma once

#include <cstddef>

namespace umbra {

// Writes into `missing` (NUL-terminated, at most `missing_size` bytes) the
// extensions of `built_for` (comma-separated names as __builtin_cpu_supports
// spells them: "avx2,fma,avx512f") for which `supports` is false,
// comma-separated; "" when all are present. Returns true when none is missing.
bool AllIsaExtensionsPresent(const char* built_for, bool (*supports)(const char* name), char* missing,
                             std::size_t missing_size);

// __builtin_cpu_supports for "avx2", "fma" and "avx512f" (false for any other name).
bool CpuSupports(const char* name);

// What this binary was compiled for ("" for a portable build).
const char* BuildIsaExtensions();

}  // namespace umbra
