#!/usr/bin/env bash
# Renders the solver report's test set (scenes/report/report.yaml names it)
# into out/report-frames/ with the independent path tracer, never with the
# transport matrix: the demo scene (bunny on a white plane) under the Poly
# Haven "park" HDRI, 256x256 pixels (the demo camera's optics at half its
# resolution), 32 samples per pixel, up to 2 interreflection bounces (the
# model has none: an honest mismatch), linear float EXR frames without sensor
# noise (`umbra report` applies the sensor model itself, at the noise levels
# its spec lists). 9 frames of scenes/report/occluder.yaml with ground truth
# (truth/diff_%05d.exr). Not committed; regenerated on demand: skips the
# render if out/report-frames/recording.yaml exists (FORCE=1 re-renders).
# About 2-4 s per frame on the 2-core machine.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U="${UMBRA:-build/cli/umbra}"
OUT=out/report-frames
if [[ -f "$OUT/recording.yaml" && "${FORCE:-0}" != 1 ]]; then
  echo "$OUT is up to date (FORCE=1 re-renders)"
  exit 0
fi
if [[ ! -x "$U" ]]; then
  echo "$U is missing: build umbra first (or set UMBRA=path/to/umbra)" >&2
  exit 1
fi
rm -rf "$OUT.tmp"
"$U" render scenes/demo/scene.yaml --env assets/hdri/park.exr --sequence scenes/report/occluder.yaml \
  -o "$OUT.tmp" --spp 32 --max-bounces 2 --width 256 --linear --exposure 1.2 --seed 7 -q
rm -rf "$OUT"
mv "$OUT.tmp" "$OUT"
echo "wrote $OUT"
