#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
# With CI set (.ci/run) it then builds the Debian package
# (scripts/make_deb.sh: its own portable release tree, build-deb/, whose
# objects CI's build/ already compiled: ccache) and runs the package test on
# it (deb_package_test: contents, control data, lintian, systemd-analyze
# verify); locally, run those two lines by hand.
# Then, with CI set (or UMBRA_SANITIZE=1 locally), the instrumented runs:
# every test but the package's under ASan+UBSan+LeakSanitizer in a GCC tree,
# build-asan-gcc/ (scripts/sanitize.sh; it builds only the selection's
# executables, UMBRA_ASAN_SELECTED_ONLY, so nothing is "Not Run"), and a
# smoke run of each libFuzzer target in a clang-14 tree, build-fuzz/
# (scripts/fuzz.sh smoke). Any report fails the script, and so CI.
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
  # Every test under ASan+UBSan+LeakSanitizer in one GCC tree, build-asan-gcc/
  # (clang's -O1 runs the integration tests 2-3x slower, Eigen left out of
  # line), and the libFuzzer targets alone in a clang-14 tree, build-fuzz/
  # (scripts/fuzz.sh: only the libraries the parsers need), with a smoke run
  # of each. Until 2026-12-25 the unit tests ran in the clang tree, which
  # then compiled the daemon, the CLI and 52 test programs a second time
  # (docs/ROBUSTNESS.md, "CI time"). Only the selected tests' executables are
  # built (UMBRA_ASAN_SELECTED_ONLY); the demo model is the one the normal run
  # above built (tests/CMakeLists.txt, UMBRA_TEST_DEMO_MODEL_FROM).
  UMBRA_ASAN_DEMO_MODEL="$ROOT/build/tests/demo_model/demo.model" \
  UMBRA_ASAN_BUILD_DIR="$ROOT/build-asan-gcc" UMBRA_ASAN_SELECTED_ONLY=1 bash "$ROOT/scripts/sanitize.sh" \
    -LE package
  bash "$ROOT/scripts/fuzz.sh" smoke
fi
