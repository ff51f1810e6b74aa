#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
ctest --test-dir "$ROOT/build" --output-on-failure -j2
