#!/usr/bin/env bash
# The albedo evaluation of docs/ALBEDO.md: builds the white and the true
# model of scenes/eval/albedo, path-traces the true scene under four HDRIs
# (4 bounces, 128 spp, independent seeds, exposures that keep every frame
# below the clip level), estimates the albedo from them with `umbra albedo`
# and scores it against the true scene's model, and each frame's env map
# against the HDRI itself next to the true-albedo model's. Then the same from frames
# rendered direct-only (--max-bounces 0), which separates what the
# interreflections cost from what the alternation costs.
# Each set of frames is estimated three times: with the white direct model,
# with the grey model that has a bounce pass (scenes/eval/albedo/grey.yaml),
# and with the white model and one rebuild of the transport with the estimate
# on the points the bounces reach (--rebuilds 1). Env maps against the sky are
# compared with the true scene's direct model and, for the rebuild, with its
# model with a bounce pass (scenes/eval/albedo/true_bounces.yaml).
# Usage: scripts/eval_albedo.sh [OUT_DIR (default out/albedo)] [ITERATIONS (default 30, a cap: the
# tolerance 1e-3 stops earlier)]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/albedo}
ITERATIONS=${2:-30}
UMBRA=${UMBRA:-build/cli/umbra}
mkdir -p "$OUT"
"$UMBRA" build scenes/eval/albedo/white.yaml -o "$OUT/white.model" -q
"$UMBRA" build scenes/eval/albedo/true.yaml -o "$OUT/true.model" -q
"$UMBRA" build scenes/eval/albedo/grey.yaml -o "$OUT/grey.model" -q
"$UMBRA" build scenes/eval/albedo/true_bounces.yaml -o "$OUT/true_bounces.model" -q
# HDRI:exposure (radiance -> image value; each frame's brightest pixels stay below 1).
LIGHTS="park:0.5 sunset:0.6 studio:0.08 city:0.5"
for BOUNCES in 4 0; do
  FRAMES=()
  SKIES=()
  SEED=100
  for LIGHT in $LIGHTS; do
    HDRI=${LIGHT%%:*}
    EXPOSURE=${LIGHT##*:}
    SEED=$((SEED + 1))
    FRAME="$OUT/frame_${HDRI}_b${BOUNCES}.exr"
    if [ ! -f "$FRAME" ]; then
      "$UMBRA" render scenes/eval/albedo/true.yaml --env "assets/hdri/$HDRI.exr" -o "$FRAME" --linear --spp 128 \
        --max-bounces "$BOUNCES" --exposure "$EXPOSURE" --seed "$SEED" -q
    fi
    FRAMES+=("$FRAME")
    SKIES+=("assets/hdri/$HDRI.exr")
  done
  echo "== frames with $BOUNCES bounces, $ITERATIONS albedo updates"
  "$UMBRA" albedo "$OUT/white.model" "${FRAMES[@]}" -o "$OUT/albedo_b${BOUNCES}.exr" \
    --model-out "$OUT/albedo_b${BOUNCES}.model" --env-out "$OUT/env_b${BOUNCES}" --iterations "$ITERATIONS" \
    --truth-model "$OUT/true.model" --truth-out "$OUT/true_albedo.exr" --truth-env "${SKIES[@]}"
  echo "== frames with $BOUNCES bounces, $ITERATIONS albedo updates, the grey model with 2 bounces"
  "$UMBRA" albedo "$OUT/grey.model" "${FRAMES[@]}" -o "$OUT/albedo_grey_b${BOUNCES}.exr" --iterations "$ITERATIONS" \
    --truth-model "$OUT/true.model" --truth-white "$OUT/white.model" --truth-env "${SKIES[@]}"
  echo "== frames with $BOUNCES bounces, $ITERATIONS albedo updates, the white model and one rebuild"
  "$UMBRA" albedo "$OUT/white.model" "${FRAMES[@]}" -o "$OUT/albedo_rebuilt_b${BOUNCES}.exr" --iterations "$ITERATIONS" \
    --rebuilds 1 -q --model-out "$OUT/albedo_rebuilt_b${BOUNCES}.model" --truth-model "$OUT/true.model" \
    --truth-env "${SKIES[@]}" --truth-env-model "$OUT/true_bounces.model"
done
