#!/usr/bin/env bash
# libFuzzer runs of the parsers (tests/fuzz/README.md): builds build-fuzz/
# with clang-14 (-fsanitize=fuzzer-no-link,address,undefined over the whole
# project's libraries), then runs every target from its seed corpus.
#   scripts/fuzz.sh smoke [TARGET...]   each target ~20 s (UMBRA_FUZZ_SMOKE_SECONDS), one per core at a
#                                       time (UMBRA_FUZZ_JOBS); scripts/test.sh in CI
#   scripts/fuzz.sh long  [TARGET...]   each target up to 10^6 executions (UMBRA_FUZZ_LONG_RUNS) or
#                                       UMBRA_FUZZ_LONG_SECONDS (default 1800), whichever comes first
#                                       (one process per target, one at a time: 2 shared cores)
#   scripts/fuzz.sh build               only the build
#   scripts/fuzz.sh repro TARGET FILE...  runs the given inputs once (a reproducer from tests/fuzz/findings/)
# Exit status: non-zero if a target found a crash; its input is in
# build-fuzz/artifacts/TARGET/ and the log names it. New corpus entries go to
# build-fuzz/corpus/TARGET/ (the committed seeds are only read).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${UMBRA_FUZZ_BUILD_DIR:-$ROOT/build-fuzz}"
CXX_FUZZ="${UMBRA_FUZZ_CXX:-clang++-14}"
ALL_TARGETS=(scene config recording sequence model ply obj frame)
say() { printf '\033[1m[fuzz]\033[0m %s\n' "$*" >&2; }

mode="${1:-smoke}"
shift || true

build() {
  # A build that already has the targets (scripts/sanitize.sh with UMBRA_ASAN_FUZZERS=1): use it as it is.
  if [[ -n "${UMBRA_FUZZ_PREBUILT:-}" && -x "$BUILD/tests/fuzz/fuzz_scene" ]]; then
    say "using the fuzz targets already built in $BUILD"
    return
  fi
  # Line tables only: what a finding's stack needs (scripts/sanitize.sh says why not -g).
  local flags="-O1 -gline-tables-only -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined"
  local args=(-G Ninja -DCMAKE_BUILD_TYPE=Fuzz -DCMAKE_CXX_COMPILER="$CXX_FUZZ"
    "-DCMAKE_CXX_FLAGS_FUZZ=$flags" "-DCMAKE_EXE_LINKER_FLAGS_FUZZ=-fsanitize=address,undefined"
    -DUMBRA_NATIVE=OFF -DUMBRA_BUILD_TESTS=OFF -DUMBRA_BUILD_BENCHMARKS=OFF -DUMBRA_BUILD_FUZZERS=ON)
  if command -v ccache >/dev/null 2>&1; then args+=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache); fi
  say "configuring $BUILD ($CXX_FUZZ)"
  cmake -S "$ROOT" -B "$BUILD" "${args[@]}" >/dev/null
  say "building the fuzz targets"
  cmake --build "$BUILD" -j"$(nproc)" --target umbra_fuzzers
}

# Largest input per target: a bound on the parsers' own cost, not a way around a bug.
max_len() {
  case "$1" in
    model | frame) echo 65536 ;;
    ply | obj) echo 16384 ;;
    *) echo 8192 ;;
  esac
}

# run TARGET LIBFUZZER-ARGS...: one target from its seeds; prints "TARGET: N execs in S s (R exec/s)".
run() {
  local t="$1"
  shift
  local work="$BUILD/corpus/$t" art="$BUILD/artifacts/$t" log="$BUILD/logs/$t.log"
  mkdir -p "$work" "$art" "$BUILD/logs"
  local rc=0
  # halt_on_error / abort: any sanitizer report ends the run as a crash with its input saved.
  ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:suppressions=$ROOT/tests/sanitize/asan.supp" \
  LSAN_OPTIONS="suppressions=$ROOT/tests/sanitize/lsan.supp:print_suppressions=0" \
  UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$ROOT/tests/sanitize/ubsan.supp" \
    "$BUILD/tests/fuzz/fuzz_$t" -max_len="$(max_len "$t")" -timeout=30 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$art/" "$@" "$work" "$ROOT/tests/fuzz/corpus/$t" >"$log" 2>&1 &
  local pid=$!
  wait "$pid" || rc=$?
  # The harness's input directory (tests/fuzz/fuzz_input.h) outlives a crash: remove it here.
  rm -rf "/dev/shm/umbra-fuzz-$pid" "${TMPDIR:-/tmp}/umbra-fuzz-$pid"
  local execs secs rate
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
  if ((rc != 0)); then
    say "$t: FINDING (exit $rc), log $log:"
    grep -E "ERROR:|SUMMARY:|Test unit written|runtime error|deadly signal" "$log" | head -20 >&2
    return 1
  fi
  say "$t: ${execs:-?} execs in ${secs:-?} s (${rate:-?} exec/s), no finding"
}

case "$mode" in
  build) build ;;
  smoke | long)
    targets=("$@")
    ((${#targets[@]})) || targets=("${ALL_TARGETS[@]}")
    build
    failed=()
    # Smoke runs are bounded in time, not in executions: one per core at a
    # time (UMBRA_FUZZ_JOBS), so the 8 targets take 4 x 20 s on two cores.
    # Long runs stay one at a time.
    jobs_max=1
    if [[ $mode == smoke ]]; then jobs_max="${UMBRA_FUZZ_JOBS:-$(nproc)}"; fi
    for ((i = 0; i < ${#targets[@]}; i += jobs_max)); do
      group=("${targets[@]:i:jobs_max}")
      pids=()
      for t in "${group[@]}"; do
        if [[ $mode == smoke ]]; then
          run "$t" -max_total_time="${UMBRA_FUZZ_SMOKE_SECONDS:-20}" &
        else
          run "$t" -runs="${UMBRA_FUZZ_LONG_RUNS:-1000000}" -max_total_time="${UMBRA_FUZZ_LONG_SECONDS:-1800}" &
        fi
        pids+=($!)
      done
      for k in "${!pids[@]}"; do
        wait "${pids[$k]}" || failed+=("${group[$k]}")
      done
    done
    if ((${#failed[@]})); then
      say "findings in: ${failed[*]}"
      exit 1
    fi
    ;;
  repro)
    t="${1:?repro TARGET FILE...}"
    shift
    UBSAN_OPTIONS="print_stacktrace=1" "$BUILD/tests/fuzz/fuzz_$t" -runs=1 "$@"
    ;;
  *)
    echo "usage: scripts/fuzz.sh smoke|long|build|repro [TARGET...]" >&2
    exit 2
    ;;
esac
