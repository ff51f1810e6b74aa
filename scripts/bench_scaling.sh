#!/usr/bin/env bash
# How the replay's cost grows (docs/THROUGHPUT.md, "Scaling"): `umbra replay`
# of recordings/demo/walk looped to N frames (default 2000; the links
# scripts/loop_walk.sh makes) (1) on the demo model at --batch 1, 8, 64 and
# 256, and (2) batched (64) on models of the demo scene at other sizes: the
# env 16x32, 32x64 (the demo) and 64x128 at 128x128 model pixels, and 64x64,
# 128x128 and 192x192 model pixels at the 32x64 env. The scene variants and
# their models go to out/bench/scaling/ (built once; the 64x128 one takes
# about a minute and 1 GB). Prints one line per run: frames/s, CPU s, max
# RSS, start-up, the model's kept pixels and texels.
#   scripts/bench_scaling.sh [N]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
N="${1:-2000}"
U=build/cli/umbra
OUT=out/bench/scaling
mkdir -p "$OUT"
[[ -f out/demo/demo.model ]] || $U build scenes/demo/scene.yaml -o out/demo/demo.model -q
source scripts/loop_walk.sh
loop_walk "$N"
REC="$LOOPED"
echo "machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
run() {  # NAME MODEL BATCH
  local name=$1 model=$2 batch=$3 out="$OUT/run-$1-b$3"
  rm -rf "$out"
  sed -e "s#^  model: .*#  model: $ROOT/$model#; s#^  scene: .*#  scene: $ROOT/${4:-scenes/demo/scene.yaml}#" \
      -e "s#^state_dir: .*#state_dir: $ROOT/out/bench/state#; s#^    source: .*#    source: $ROOT/recordings/demo/walk#" \
      scenes/bench/replay.yaml > "$OUT/$name.yaml"
  /usr/bin/time -f "%e %U %S %M" -o "$out.time" $U replay "$OUT/$name.yaml" "$REC" --batch "$batch" --out "$out" \
    > "$out.log" 2>&1 || { echo "$name: replay failed, see $out.log"; return; }
  read -r wall user sys rss < "$out.time"
  local start ready
  start=$(grep -m1 "loading model" "$out.log" | sed 's/^\[\([0-9:.]*\)\].*/\1/')
  ready=$(grep "noise propagation ready" "$out.log" | tail -1 | sed 's/^\[\([0-9:.]*\)\].*/\1/')
  python3 - "$name" "$batch" "$out/summary.json" "$start" "$ready" "$user" "$sys" "$rss" \
    "$($U inspect "$model" | sed -n 's/^pixels *kept \([0-9]*\).*/\1/p')" \
    "$($U inspect "$model" | sed -n 's/^texels *kept \([0-9]*\).*/\1/p')" <<'PY'
import json, sys
name, batch, summary, start, ready, user, sys_, rss, pixels, texels = sys.argv[1:]
s = json.load(open(summary))
f = lambda t: sum(float(x) * m for x, m in zip(t.split(":"), (3600, 60, 1)))
print(f"{name}: --batch {batch}: {s['fps']} frames/s, CPU {float(user) + float(sys_):.1f} s, max RSS {int(rss) // 1024} MB, "
      f"start-up {f(ready) - f(start):.2f} s; {pixels} pixels x {texels} texels")
PY
}
for batch in 1 8 64 256; do run demo out/demo/demo.model "$batch"; done
variant() {  # NAME WIDTH HEIGHT ENV_H ENV_W
  local name=$1 scene="$OUT/$1.scene.yaml" model="$OUT/$1.model"
  sed -e "s#^  width: 128#  width: $2#; s#^  height: 128#  height: $3#; s#env: {height: 32, width: 64}#env: {height: $4, width: $5}#" \
      -e "s#\.\./\.\./assets/#$ROOT/assets/#" scenes/demo/scene.yaml > "$scene"
  [[ -f "$model" ]] || $U build "$scene" -o "$model" -q
  run "$name" "$model" 64 "$scene"
}
variant env16x32 128 128 16 32
variant env64x128 128 128 64 128
variant img64 64 64 32 64
variant img192 192 192 32 64
