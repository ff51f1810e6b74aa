#!/usr/bin/env bash
# Runs the whole test suite: set up (install, build, assets), then every
# ctest test (unit and integration; hardware tests report skipped without a
# device). Benchmarks are separate: build/benchmarks/umbra_benchmarks.
# In CI (CI set) it then runs the suite again under ASan+UBSan
# (scripts/sanitize.sh, build-asan/) and a smoke run of every fuzz target
# (scripts/fuzz.sh smoke, build-fuzz/); docs/ROBUSTNESS.md gives their times.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
ctest --test-dir "$ROOT/build" --output-on-failure -j2
if [[ -n "${CI:-}" ]]; then
  bash "$ROOT/scripts/sanitize.sh"
  bash "$ROOT/scripts/fuzz.sh" smoke
fi
