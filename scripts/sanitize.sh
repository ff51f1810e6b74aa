#!/usr/bin/env bash
# AddressSanitizer + UndefinedBehaviorSanitizer run of the whole test suite:
# configures build-asan/ (GCC, -O1 -g1, portable, no benchmarks), builds every
# test and runs ctest on it. Any ASan report, leak or UB fails the run
# (-fno-sanitize-recover=undefined, halt_on_error). The uninstrumented system
# libraries' own reports are suppressed in tests/sanitize/*.supp, one reason a
# line. scripts/test.sh runs it when CI is set; docs/ROBUSTNESS.md gives timings.
#   scripts/sanitize.sh            configure, build, test
#   scripts/sanitize.sh ARGS       ctest ARGS (-R NAME, -LE LABELS...) instead of every test
# UMBRA_ASAN_SELECTED_ONLY=1: build only the executables of the tests that
# ARGS select (`ctest --show-only=json-v1 ARGS`: the command, or for a test
# not built yet its name, which umbra_test makes the target's), not `all`
# (umbra, umbrad, the integration tests). The build and the ctest run use the
# same selection, so a test is never left unbuilt and then "Not Run"; a
# selected test whose target is missing fails the run before the build.
# scripts/test.sh uses it in CI (docs/ROBUSTNESS.md, "CI time").
# UMBRA_ASAN_DEMO_MODEL=FILE: the demo_model fixture copies FILE (a demo model
# the normal build made from the same checkout) instead of building it.
# UMBRA_ASAN_FUZZERS=1: compile with clang-14 and -fsanitize=fuzzer-no-link
# too, and build the libFuzzer targets in the same directory, so that
# `UMBRA_FUZZ_BUILD_DIR=build-asan UMBRA_FUZZ_PREBUILT=1 scripts/fuzz.sh smoke`
# needs no build of its own (what scripts/test.sh does in CI: one
# instrumented build instead of two).
# (GCC: Debian's GCC 12 ships no sanitizer headers; daemon/status.cc declares
# the one function it needs then.)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${UMBRA_ASAN_BUILD_DIR:-$ROOT/build-asan}"
say() { printf '\033[1m[sanitize]\033[0m %s\n' "$*" >&2; }

# Debug info: line tables only (-g1; clang's -gline-tables-only), which is
# what a sanitizer report's file:line needs. Full -g made GCC's compile of
# estimator/solvers.cc 1.6x slower and its object 3.7x larger; use gdb on a
# -g build for variables.
SAN_FLAGS="-O1 -g1 -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined"
CXX_ASAN="${UMBRA_ASAN_CXX:-g++}"
FUZZ_ARGS=()
if [[ -n "${UMBRA_ASAN_FUZZERS:-}" ]]; then
  CXX_ASAN=clang++-14
  SAN_FLAGS="${SAN_FLAGS/-g1/-gline-tables-only} -fsanitize=fuzzer-no-link"
  FUZZ_ARGS=(-DUMBRA_BUILD_FUZZERS=ON)
fi
CMAKE_ARGS=(-G Ninja -DCMAKE_BUILD_TYPE=Asan -DCMAKE_CXX_COMPILER="$CXX_ASAN" "${FUZZ_ARGS[@]}"
  "-DCMAKE_CXX_FLAGS_ASAN=$SAN_FLAGS" "-DCMAKE_EXE_LINKER_FLAGS_ASAN=-fsanitize=address,undefined"
  -DUMBRA_NATIVE=OFF -DUMBRA_BUILD_BENCHMARKS=OFF -DUMBRA_BUILD_TESTS=ON
  # ASan multiplies run time by ~2-5: every test's timeout by 4 (never a skip).
  -DUMBRA_TEST_TIMEOUT_FACTOR=4
  # UMBRA_ASAN_DEMO_MODEL: the demo_model fixture copies this model instead of building it (tests/CMakeLists.txt).
  "-DUMBRA_TEST_DEMO_MODEL_FROM=${UMBRA_ASAN_DEMO_MODEL:-}")
if command -v ccache >/dev/null 2>&1; then CMAKE_ARGS+=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache); fi
# A tree configured with the other compiler would be wiped and rebuilt in full by CMake: refuse instead.
if [[ -f "$BUILD/CMakeCache.txt" ]]; then
  had=$(sed -n 's/^CMAKE_CXX_COMPILER:[A-Z]*=//p' "$BUILD/CMakeCache.txt" | head -1)
  resolve() { readlink -f "$(command -v "$1" || echo "$1")"; }
  if [[ -n "$had" && "$(resolve "$had")" != "$(resolve "$CXX_ASAN")" ]]; then
    say "$BUILD was configured with $had, this run asks for $CXX_ASAN (set or unset UMBRA_ASAN_FUZZERS to match, or remove $BUILD)"
    exit 1
  fi
fi
say "configuring $BUILD"
cmake -S "$ROOT" -B "$BUILD" "${CMAKE_ARGS[@]}" >/dev/null
start=$(date +%s)
TARGETS=()
if [[ -n "${UMBRA_ASAN_SELECTED_ONLY:-}" ]]; then
  # Each selected test's executable under $BUILD, by its command (or its name before the first build).
  # (Assigned first, so that a failure of ctest or python stops the script: set -e, pipefail.)
  selected=$(ctest --test-dir "$BUILD" --show-only=json-v1 "$@" | python3 -c '
import json, os, sys
build = os.path.realpath(sys.argv[1])
for test in json.load(sys.stdin)["tests"]:
    command = test.get("command")
    if not command:
        # Not built yet: umbra_test names the test after its target; any other test names its target in
        # UMBRA_TEST_TARGET (tests/CMakeLists.txt).
        env = [v for p in test.get("properties", []) if p["name"] == "ENVIRONMENT" for v in p["value"]]
        target = [v.split("=", 1)[1] for v in env if v.startswith("UMBRA_TEST_TARGET=")]
        print(target[0] if target else test["name"])
    elif os.path.realpath(command[0]).startswith(build + os.sep):
        print(os.path.basename(command[0]))
    # else a tool outside the build (include_rule_test: cmake, which builds its own probes)
' "$BUILD")
  if [[ -n "$selected" ]]; then mapfile -t TARGETS <<<"$selected"; fi
  known=$(cmake --build "$BUILD" --target help)
  for t in "${TARGETS[@]}"; do
    grep -q "^$t:" <<<"$known" || { say "test $t: no target of that name to build"; exit 1; }
  done
  if [[ -n "${UMBRA_ASAN_FUZZERS:-}" ]]; then TARGETS+=(umbra_fuzzers); fi
  say "building (ASan+UBSan) ${#TARGETS[@]} targets: the selected tests' executables${UMBRA_ASAN_FUZZERS:+ and the fuzz targets}"
  if ((${#TARGETS[@]})); then cmake --build "$BUILD" -j"$(nproc)" --target "${TARGETS[@]}"; fi
else
  say "building (ASan+UBSan)"
  cmake --build "$BUILD" -j"$(nproc)"
fi
built=$(date +%s)

SUPP="$ROOT/tests/sanitize"
# detect_leaks=1: LeakSanitizer works here (it needs ptrace-free /proc access, which a plain container has).
export ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=1:check_initialization_order=1:suppressions=$SUPP/asan.supp"
export LSAN_OPTIONS="suppressions=$SUPP/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$SUPP/ubsan.supp"
say "running ctest under ASan+UBSan"
# --no-tests=error: a selection that matches nothing is a mistake, not a pass.
ctest --test-dir "$BUILD" --output-on-failure --no-tests=error -j"$(nproc)" "$@"
done_at=$(date +%s)
say "build $((built - start)) s, tests $((done_at - built)) s"
