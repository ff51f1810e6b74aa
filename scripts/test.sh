#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
# -LE package: deb_package_test checks a .deb from scripts/make_deb.sh (a separate, slow portable build).
ctest --test-dir "$ROOT/build" --output-on-failure -j2 -LE package
