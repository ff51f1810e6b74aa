#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
# With CI set (.ci/run) it then builds the Debian package
# (scripts/make_deb.sh: its own portable release build, build-deb/) and runs
# the package test on it (deb_package_test: contents, control data, lintian,
# systemd-analyze verify); locally, run those two lines by hand.
# Then, with CI set (or UMBRA_SANITIZE=1 locally), the instrumented run: one
# clang-14 ASan+UBSan tree, build-asan/ (scripts/sanitize.sh), in which only
# the unit tests' executables and the libFuzzer targets are built
# (UMBRA_ASAN_SELECTED_ONLY: the same ctest selection for the build and the
# run, so nothing is "Not Run"); it runs every test not labelled
# integration, hardware or package, but for the two slowest under ASan
# (named below), under ASan+UBSan+LeakSanitizer, then a smoke run of every
# fuzz target on that build (scripts/fuzz.sh smoke). Any report fails the
# script, and so CI. Contents and measured times: docs/ROBUSTNESS.md, "CI time".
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
  # Left to the normal run above, to keep this part within the CI budget (docs/ROBUSTNESS.md, "CI time"):
  # the integration tests, and alignment_test and calibration_test, which path-trace 384 x 384 frames and
  # took 9.5 and 13 min under ASan on the loaded 2-core machine (15 s each normally; both passed).
  # `scripts/sanitize.sh -LE package` (GCC) builds and runs every test but the package's, and passes: 12 min
  # after a 16 min cold build (docs/ROBUSTNESS.md, "The whole suite").
  UMBRA_ASAN_FUZZERS=1 UMBRA_ASAN_SELECTED_ONLY=1 bash "$ROOT/scripts/sanitize.sh" \
    -LE "integration|hardware|package" -E "^(alignment_test|calibration_test)$"
  UMBRA_FUZZ_BUILD_DIR="$ROOT/build-asan" UMBRA_FUZZ_PREBUILT=1 bash "$ROOT/scripts/fuzz.sh" smoke
fi
