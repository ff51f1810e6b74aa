#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
# With CI set (.ci/run) it then builds the Debian package
# (scripts/make_deb.sh: its own portable release build, build-deb/) and runs
# the package test on it (deb_package_test: contents, control data, lintian,
# systemd-analyze verify); locally, run those two lines by hand.
# Then, with CI set (or UMBRA_SANITIZE=1 locally), the instrumented runs
# (scripts/sanitize.sh), which between them run every test but the package's
# under ASan+UBSan+LeakSanitizer: a clang-14 tree, build-asan/, for the unit
# tests and the libFuzzer targets (a smoke run of each, scripts/fuzz.sh
# smoke), and a GCC tree, build-asan-gcc/, for the integration tests and the
# two labelled slow. Each builds only its selection's executables
# (UMBRA_ASAN_SELECTED_ONLY: the same ctest selection for the build and the
# run, so nothing is "Not Run"). Any report fails the script, and so CI.
# Contents and measured times: docs/ROBUSTNESS.md, "CI time".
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
if [[ -n "${CI:-}" || -n "${UMBRA_SANITIZE:-}" ]]; then
  # Two instrumented trees, so that every test runs under ASan+UBSan+LeakSanitizer in one of them and the
  # whole stays within the CI budget (docs/ROBUSTNESS.md, "CI time"). clang-14, build-asan/: the unit
  # tests, and the fuzz targets built in the same tree. GCC, build-asan-gcc/: the integration tests and the
  # two labelled slow, which clang's -O1 tree runs 2-3x slower than GCC's (Eigen left out of line).
  # Only the selected tests' executables are built in each (UMBRA_ASAN_SELECTED_ONLY).
  UMBRA_ASAN_FUZZERS=1 UMBRA_ASAN_SELECTED_ONLY=1 bash "$ROOT/scripts/sanitize.sh" \
    -LE "integration|hardware|package|slow"
  UMBRA_FUZZ_BUILD_DIR="$ROOT/build-asan" UMBRA_FUZZ_PREBUILT=1 bash "$ROOT/scripts/fuzz.sh" smoke
  # The demo model: the one the normal run above built (tests/CMakeLists.txt, UMBRA_TEST_DEMO_MODEL_FROM).
  UMBRA_ASAN_DEMO_MODEL="$ROOT/build/tests/demo_model/demo.model" \
  UMBRA_ASAN_BUILD_DIR="$ROOT/build-asan-gcc" UMBRA_ASAN_SELECTED_ONLY=1 bash "$ROOT/scripts/sanitize.sh" \
    -L "integration|slow|hardware"
fi
