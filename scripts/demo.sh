#!/usr/bin/env bash
# The main job on the bundled demo: set up (install, build, assets), build
# the demo scene's model (reused when up to date), show what it left out,
# and solve the bundled frame pair: the differential map (what got darker or
# brighter) and an absolute estimate of the reference's surroundings.
# Outputs go to out/demo/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
U=build/daemon/umbra
OUT=out/demo
mkdir -p "$OUT"
say() { printf '\n\033[1m[demo]\033[0m %s\n' "$*" >&2; }

say "umbra build scenes/demo/scene.yaml -o $OUT/demo.model"
$U build scenes/demo/scene.yaml -o "$OUT/demo.model"
say "umbra inspect $OUT/demo.model"
$U inspect "$OUT/demo.model"
say "umbra diff: recordings/demo/reference.png -> recordings/demo/frame.png"
$U diff "$OUT/demo.model" recordings/demo/reference.png recordings/demo/frame.png -o "$OUT/diff.exr"
say "truth: an occluder at azimuth 120 deg, elevation 8 deg, radius 8 deg (recordings/demo/README.md)"
$U compare "$OUT/diff.exr" recordings/demo/truth_diff.exr
say "umbra estimate recordings/demo/reference.png"
$U estimate "$OUT/demo.model" recordings/demo/reference.png -o "$OUT/env.exr"
$U compare "$OUT/env.exr" recordings/demo/truth_env.exr
say "done: maps in $OUT/ (diff.exr/.png, env.exr/.png)"
