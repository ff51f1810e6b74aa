#include "estimator/isa_check.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>

// This file is compiled with -march=x86-64 (CMakeLists.txt): its code must
// run on any x86-64 CPU, since it is what tells the user theirs is too old.
// UMBRA_BUILD_ISA (a string such as "avx2,fma") names what the rest of the
// binary was compiled with; CMake reads it from the compiler's -march=native
// macros (__AVX2__, __FMA__, __AVX512F__).
#ifndef UMBRA_BUILD_ISA
#define UMBRA_BUILD_ISA ""
#endif

namespace umbra {

bool AllIsaExtensionsPresent(const char* built_for, bool (*supports)(const char* name), char* missing,
                             std::size_t missing_size) {
  if (missing_size == 0) std::abort();
  missing[0] = '\0';
  std::size_t used = 0;
  bool all = true;
  for (const char* begin = built_for; *begin;) {
    const char* end = std::strchr(begin, ',');
    if (!end) end = begin + std::strlen(begin);
    char name[32];
    const std::size_t length = static_cast<std::size_t>(end - begin);
    if (length > 0 && length < sizeof name) {
      std::memcpy(name, begin, length);
      name[length] = '\0';
      if (!supports(name)) {
        all = false;
        const int n = std::snprintf(missing + used, missing_size - used, "%s%s", used ? "," : "", name);
        if (n > 0) used = used + static_cast<std::size_t>(n) < missing_size ? used + static_cast<std::size_t>(n) : missing_size - 1;
      }
    }
    begin = *end ? end + 1 : end;
  }
  return all;
}

bool CpuSupports(const char* name) {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();  // constructors may run before libgcc has initialised its CPU model
  // __builtin_cpu_supports takes only string literals.
  if (std::strcmp(name, "avx2") == 0) return __builtin_cpu_supports("avx2");
  if (std::strcmp(name, "fma") == 0) return __builtin_cpu_supports("fma");
  if (std::strcmp(name, "avx512f") == 0) return __builtin_cpu_supports("avx512f");
#endif
  return false;
}

const char* BuildIsaExtensions() { return UMBRA_BUILD_ISA; }

namespace {

// Priority 101: before the default-priority static initialisers of this executable.
__attribute__((constructor(101))) void ExitUnlessCpuRunsBuildIsa() {
  char missing[128];
  if (AllIsaExtensionsPresent(UMBRA_BUILD_ISA, &CpuSupports, missing, sizeof missing)) return;
  std::fprintf(stderr,
               "%s: this binary was compiled for a CPU with %s (UMBRA_NATIVE=ON, -march=native) but this CPU "
               "lacks %s: rebuild it on this machine or with -DUMBRA_NATIVE=OFF\n",
               program_invocation_short_name, UMBRA_BUILD_ISA, missing);
  std::exit(1);
}

}  // namespace
}  // namespace umbra
