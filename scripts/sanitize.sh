#!/usr/bin/env bash
# AddressSanitizer + UndefinedBehaviorSanitizer run of the whole test suite:
# configures build-asan/ (GCC, -O1 -g, portable, no benchmarks), builds every
# test and runs ctest on it. Any ASan report, leak or UB fails the run
# (-fno-sanitize-recover=undefined, halt_on_error). The uninstrumented system
# libraries' own reports are suppressed in tests/sanitize/*.supp, one reason a
# line. scripts/test.sh runs it when CI is set; docs/ROBUSTNESS.md gives timings.
#   scripts/sanitize.sh            configure, build, test
#   scripts/sanitize.sh -R NAME    only the ctest tests matching NAME
# UMBRA_ASAN_FUZZERS=1: compile with clang-14 and -fsanitize=fuzzer-no-link
# too, and build the libFuzzer targets in the same directory, so that
# `UMBRA_FUZZ_BUILD_DIR=build-asan UMBRA_FUZZ_PREBUILT=1 scripts/fuzz.sh smoke`
# needs no build of its own (what scripts/test.sh does in CI: one
# instrumented build instead of two).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${UMBRA_ASAN_BUILD_DIR:-$ROOT/build-asan}"
say() { printf '\033[1m[sanitize]\033[0m %s\n' "$*" >&2; }

SAN_FLAGS="-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined"
CXX_ASAN="${UMBRA_ASAN_CXX:-g++}"
FUZZ_ARGS=()
if [[ -n "${UMBRA_ASAN_FUZZERS:-}" ]]; then
  CXX_ASAN=clang++-14
  SAN_FLAGS="$SAN_FLAGS -fsanitize=fuzzer-no-link"
  FUZZ_ARGS=(-DUMBRA_BUILD_FUZZERS=ON)
fi
CMAKE_ARGS=(-G Ninja -DCMAKE_BUILD_TYPE=Asan -DCMAKE_CXX_COMPILER="$CXX_ASAN" "${FUZZ_ARGS[@]}"
  "-DCMAKE_CXX_FLAGS_ASAN=$SAN_FLAGS" "-DCMAKE_EXE_LINKER_FLAGS_ASAN=-fsanitize=address,undefined"
  -DUMBRA_NATIVE=OFF -DUMBRA_BUILD_BENCHMARKS=OFF -DUMBRA_BUILD_TESTS=ON
  # ASan multiplies run time by ~2-5: every test's timeout by 4 (never a skip).
  -DUMBRA_TEST_TIMEOUT_FACTOR=4)
if command -v ccache >/dev/null 2>&1; then CMAKE_ARGS+=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache); fi
say "configuring $BUILD"
cmake -S "$ROOT" -B "$BUILD" "${CMAKE_ARGS[@]}" >/dev/null
start=$(date +%s)
say "building (ASan+UBSan)"
cmake --build "$BUILD" -j"$(nproc)"
built=$(date +%s)

SUPP="$ROOT/tests/sanitize"
# detect_leaks=1: LeakSanitizer works here (it needs ptrace-free /proc access, which a plain container has).
export ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=1:check_initialization_order=1:suppressions=$SUPP/asan.supp"
export LSAN_OPTIONS="suppressions=$SUPP/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$SUPP/ubsan.supp"
say "running ctest under ASan+UBSan"
ctest --test-dir "$BUILD" --output-on-failure -j"$(nproc)" "$@"
done_at=$(date +%s)
say "build $((built - start)) s, tests $((done_at - built)) s"
