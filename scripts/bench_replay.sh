#!/usr/bin/env bash
# Replay throughput of the whole `umbra replay` pipeline (decode, preprocess,
# solve, detection, event log; no map files) on a long 8-bit recording of
# the demo scene: recordings/demo/walk (256 x 256 sRGB PNG, 175 frames)
# looped to N frames (default 10000) by links in out/bench/walkN/, replayed
# frame by frame (--batch 1, the live path's arithmetic) and batched
# (--batch 16, the default), and the two event logs compared. Prints frames/s, CPU
# seconds, max RSS and the start-up (model load to noise propagation ready).
#   scripts/bench_replay.sh [N]      (after scripts/setup.sh and scripts/demo.sh's model build)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
N="${1:-10000}"
U=build/cli/umbra
[[ -f out/demo/demo.model ]] || $U build scenes/demo/scene.yaml -o out/demo/demo.model -q
source scripts/loop_walk.sh
loop_walk "$N"
REC="$LOOPED"
echo "machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
for batch in 1 16; do
  out="out/bench/replay-b$batch"
  rm -rf "$out"
  /usr/bin/time -f "%e %U %S %M" -o "$out.time" $U replay scenes/bench/replay.yaml "$REC" --batch "$batch" --out "$out" \
    > "$out.log" 2>&1 || { tail -5 "$out.log"; exit 1; }
  read -r wall user sys rss < "$out.time"
  start=$(grep -m1 "loading model" "$out.log" | sed 's/^\[\([0-9:.]*\)\].*/\1/')
  # (the last: the coarse scale's propagation follows the fine one's)
  ready=$(grep "noise propagation ready" "$out.log" | tail -1 | sed 's/^\[\([0-9:.]*\)\].*/\1/')
  startup=$(python3 -c "import sys; f=lambda t: sum(float(x)*m for x,m in zip(t.split(':'),(3600,60,1))); print(f'{f(sys.argv[2])-f(sys.argv[1]):.3f}')" "$start" "$ready")
  fps=$(python3 -c "import json; s=json.load(open('$out/summary.json')); print(s['fps'], s['batched'], s['solved'])")
  read -r f b s <<<"$fps"
  echo "batch $batch: $N frames, $f frames/s (replay loop), wall $wall s, CPU $(python3 -c "print(round($user+$sys,2))") s, max RSS $((rss / 1024)) MB, start-up $startup s, batched $b of $s solved"
done
python3 - "$ROOT/out/bench/replay-b1/events.jsonl" "$ROOT/out/bench/replay-b16/events.jsonl" <<'PY'
import json, sys
a = [json.loads(l) for l in open(sys.argv[1])]
b = [json.loads(l) for l in open(sys.argv[2])]
worst, bad = 0.0, 0
for x, y in zip(a, b):
    x.pop("run", None); y.pop("run", None)
    if x.keys() != y.keys(): bad += 1; continue
    for k in x:
        if isinstance(x[k], float): worst = max(worst, abs(x[k] - y[k]) / max(1.0, abs(x[k])))
        elif x[k] != y[k]: bad += 1
print(f"events: {len(a)} lines frame by frame, {len(b)} batched; {bad} differ beyond numbers; largest relative difference {worst:.2g}")
sys.exit(0 if len(a) == len(b) and bad == 0 and worst <= 1e-6 else 1)
PY
