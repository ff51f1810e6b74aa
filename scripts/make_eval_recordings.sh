#!/usr/bin/env bash
# Renders the detector's evaluation recordings into out/eval/ (not committed:
# about 60 MB). Their noise is not the one our own model describes:
#   null200            200 noise-only frames from the independent path tracer,
#                      512 spp, 4 bounces, a new renderer seed per frame, linear
#                      EXR, no sensor noise (Monte Carlo noise only);
#   distant_walk       5 empty frames, then a distant occluder walking the
#                      horizon 0-110 deg, one frame per position, same renderer;
#   distant_walk_wide  the same with a 30 deg wide, 0-45 deg high, opaque occluder;
#   distant_walk_sun   the distant_walk occluder walking 160-270 deg, across the sun;
#   near_box           5 empty frames, then a 15 cm box in view 0.45 m behind
#                      the bunny (a change in the scene: one unexplained_change);
#   defects_static_25  1000 static 8-bit sRGB frames with shot and read noise,
#   defects_static_30  1% PRNU, 10 hot pixels and 2% 100 Hz flicker, at 25 and
#                      30 fps (the flicker beats at 10 Hz against 30 fps);
#   defects_walk_30    the demo walk through that camera at 30 fps;
#   near_{sun,away}_{2,3,5}m  a person (capsule) walking past at 2, 3 and 5 m,
#                      across the low sun and away from it, 5 empty frames then
#                      one frame per position, the path-traced settings above;
#   distant_walk_long, distant_walk_wide_long, distant_walk_sun_long  not rendered: null200's first
#                      120 frames, then the walk's 11 occluder frames (linked;
#                      scripts/compose_eval_recording.py), so that the
#                      detector's empirical null has event-free maps to learn.
# Each is skipped when its recording.yaml exists. On the 2-core machine the
# path-traced ones take about 7 s a frame when the machine is otherwise idle.
# Then: bash scripts/eval_detector.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U="${UMBRA:-build/cli/umbra}"
SPECS=recordings/eval/specs
OUT=out/eval
mkdir -p "$OUT"
render() {  # NAME ARGS...
  local name=$1; shift
  if [[ -f "$OUT/$name/recording.yaml" ]]; then echo "[eval] $name: present"; return; fi
  rm -rf "$OUT/$name"
  echo "[eval] rendering $name"
  "$U" render scenes/demo/scene.yaml --env assets/hdri/park.exr --sequence "$SPECS/$name.yaml" -o "$OUT/$name" -q "$@"
}
PT=(--spp 512 --max-bounces 4 --width 128 --exposure 1.2 --photons-per-unit 0 --read-noise 0 --vignetting 0 --linear)
render null200 "${PT[@]}" --seed 1000
render distant_walk "${PT[@]}" --seed 5000
render distant_walk_wide "${PT[@]}" --seed 6000
render distant_walk_sun "${PT[@]}" --seed 9000
render near_box "${PT[@]}" --seed 7000
seed=8000
for kind in sun away; do
  for d in 2 3 5; do
    render "near_${kind}_${d}m" "${PT[@]}" --seed "$seed"
    seed=$((seed + 100))
  done
done
CAM=(--spp 64 --max-bounces 3 --seed 7 --width 256 --exposure 1.2 --photons-per-unit 2500 --read-noise 0.004
     --vignetting 0 --bits 8 --prnu 0.01 --hot-pixels 10 --flicker-depth 0.02 --flicker-hz 100 --exposure-time 0.004)
render defects_static_25 "${CAM[@]}"
render defects_static_30 "${CAM[@]}"
render defects_walk_30 "${CAM[@]}"
for walk in distant_walk distant_walk_wide distant_walk_sun; do
  if [[ -f "$OUT/${walk}_long/recording.yaml" ]]; then echo "[eval] ${walk}_long: present"; continue; fi
  python3 scripts/compose_eval_recording.py "$OUT/${walk}_long" "$OUT/null200" 120 "$OUT/$walk" 5 15
done
