#!/usr/bin/env bash
# The main job on the bundled demo: set up (install, build, assets), build
# the demo scene's model (reused when up to date), show what it left out,
# then run the daemon umbrad on the bundled recording of a person walking
# past (recordings/demo/walk, replayed at its 25 fps) and show its events as
# they happen; then score the same run against the recording's ground truth
# with `umbra replay`, and solve the bundled single frame pair (the
# differential and the absolute map). Outputs go to out/demo/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
cd "$ROOT"
U=build/cli/umbra
OUT=out/demo
mkdir -p "$OUT"
say() { printf '\n\033[1m[demo]\033[0m %s\n' "$*" >&2; }

say "umbra build scenes/demo/scene.yaml -o $OUT/demo.model"
$U build scenes/demo/scene.yaml -o "$OUT/demo.model"
say "umbra inspect $OUT/demo.model"
$U inspect "$OUT/demo.model"
say "umbrad --config scenes/demo/umbrad.yaml: a person walks past, outside the camera's view (7 s, real time)"
rm -rf "$OUT/umbrad"
build/daemon/umbrad --config scenes/demo/umbrad.yaml 2>&1 | grep --line-buffered -E "event|ready|error|warn" || true
say "the event log: $OUT/umbrad/demo/events.jsonl (start/end lines)"
grep -E '"type":"(start|end|camera_lost|camera_found|rebaseline|camera_moved)"' "$OUT/umbrad/demo/events.jsonl" || true
say "umbra replay: the same pipeline as a command, scored against the ground truth"
$U replay "$OUT/demo.model" recordings/demo/walk --out "$OUT/replay"
say "static companion recording (false alarms)"
$U replay "$OUT/demo.model" recordings/demo/static --out "$OUT/replay-static"
say "umbra diff: recordings/demo/reference.png -> recordings/demo/frame.png"
$U diff "$OUT/demo.model" recordings/demo/reference.png recordings/demo/frame.png -o "$OUT/diff.exr"
say "truth: an occluder at azimuth 120 deg, elevation 8 deg, radius 8 deg (recordings/demo/README.md)"
$U compare "$OUT/diff.exr" recordings/demo/truth_diff.exr
say "umbra estimate recordings/demo/reference.png"
$U estimate "$OUT/demo.model" recordings/demo/reference.png -o "$OUT/env.exr"
$U compare "$OUT/env.exr" recordings/demo/truth_env.exr
say "done: $OUT/replay/summary.md (tracking.png, frames.csv, maps/), $OUT/umbrad/demo/ (events.jsonl, maps/, status.json), $OUT/ (diff, env maps)"
