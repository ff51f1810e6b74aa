#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
# With CI set (.ci/run) it then builds the Debian package
# (scripts/make_deb.sh: its own portable release build, build-deb/) and runs
# the package test on it (deb_package_test: contents, control data, lintian,
# systemd-analyze verify); locally, run those two lines by hand.
# With UMBRA_SANITIZE=1 it then builds one clang ASan+UBSan tree with the
# libFuzzer targets (scripts/sanitize.sh, build-asan/), runs the unit tests
# in it and a smoke run of every fuzz target (scripts/fuzz.sh smoke). Not yet
# part of CI: that instrumented run has not completed on the 2-core machine
# (docs/ROBUSTNESS.md, "CI time").
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# -LE package: deb_package_test checks a .deb from scripts/make_deb.sh (a separate, slow portable build).
ctest --test-dir "$ROOT/build" --output-on-failure -j2 -LE package
if [[ -n "${CI:-}" ]]; then
  # The package costs a second full build of the libraries, umbra and umbrad
  # (nothing of build/ is reusable: other -march, hardening flags); measured
  # in docs/WEB.md ("The Debian package"). Its lintian run is the test's.
  UMBRA_DEB_LINTIAN=0 bash "$ROOT/scripts/make_deb.sh"
  ctest --test-dir "$ROOT/build" --output-on-failure -L package
fi
if [[ -n "${UMBRA_SANITIZE:-}" ]]; then
  UMBRA_ASAN_FUZZERS=1 bash "$ROOT/scripts/sanitize.sh" -LE "integration|hardware|package"
  UMBRA_FUZZ_BUILD_DIR="$ROOT/build-asan" UMBRA_FUZZ_PREBUILT=1 bash "$ROOT/scripts/fuzz.sh" smoke
fi
