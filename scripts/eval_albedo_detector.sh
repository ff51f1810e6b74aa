#!/usr/bin/env bash
# The detector with an estimated albedo (docs/ALBEDO.md, "The detector"):
# renders a distant occluder walking past the albedo evaluation scene
# (SPEC, default recordings/eval/specs/distant_walk_sun.yaml: 15 deg wide,
# 0-30 deg up, 5% transmission, walking 160-270 deg across the park HDRI's
# sun after 5 empty frames; the true scene, 512 spp, 4 bounces, independent
# seeds), estimates the albedo from scripts/eval_albedo.sh's
# 4-bounce frames with the white and with the grey model, and replays the walk
# with the white model, both estimates and the true-albedo model under the
# same detector settings as the detector's evaluation (fixed 5-frame
# reference, no temporal filter, min_frames 1, false_alarm 1e-3). One line
# per model: events, false events, frames tracked within 6 deg, median error.
# Usage: scripts/eval_albedo_detector.sh [OUT_DIR (default out/albedo); run scripts/eval_albedo.sh OUT_DIR first] [SPEC]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=$(cd "${1:-out/albedo}" && pwd)
UMBRA=${UMBRA:-build/cli/umbra}
for f in white.model grey.model true.model frame_park_b4.exr; do
  [[ -f "$OUT/$f" ]] || { echo "$OUT/$f missing: run scripts/eval_albedo.sh $OUT first"; exit 1; }
done
SPEC=${2:-recordings/eval/specs/distant_walk_sun.yaml}
WALK="$OUT/walk_$(basename "$SPEC" .yaml)"
if [[ ! -f "$WALK/recording.yaml" ]]; then
  "$UMBRA" render scenes/eval/albedo/true.yaml --env assets/hdri/park.exr \
    --sequence "$SPEC" -o "$WALK" --spp 512 --max-bounces 4 --exposure 0.5 \
    --photons-per-unit 0 --read-noise 0 --vignetting 0 --linear --seed 7100 -q
fi
FRAMES=("$OUT"/frame_{park,sunset,studio,city}_b4.exr)
"$UMBRA" albedo "$OUT/white.model" "${FRAMES[@]}" -o "$OUT/est_white.exr" --model-out "$OUT/est_white.model" > /dev/null
"$UMBRA" albedo "$OUT/grey.model" "${FRAMES[@]}" -o "$OUT/est_grey.exr" --model-out "$OUT/est_grey.model" > /dev/null
for NAME in white est_white est_grey true; do
  cat > "$OUT/replay_$NAME.yaml" <<EOF
state_dir: $OUT/state
defaults:
  model: $OUT/$NAME.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1.0e-3}
  events: {min_frames: 1}
  maps: {write: none}
cameras:
  - name: walk
    source: $WALK
EOF
  rm -rf "$OUT/replay_$NAME"
  "$UMBRA" replay "$OUT/replay_$NAME.yaml" "$WALK" --out "$OUT/replay_$NAME" > "$OUT/replay_$NAME.log" 2>&1 || {
    echo "$NAME: replay failed, see $OUT/replay_$NAME.log"
    continue
  }
  python3 - "$NAME" "$OUT/replay_$NAME/summary.json" <<'PY'
import json, sys
name, path = sys.argv[1], sys.argv[2]
s = json.load(open(path))
print(f"{name}: {s['events']} events ({s['false_alarm_events']} without the occluder); tracked "
      f"{s['tracked_frames']}/{s['detectable_frames']} within 6 deg, median error {s['median_error_deg']} deg; "
      f"threshold |z| >= {s['threshold_z']:.2f}")
PY
done
