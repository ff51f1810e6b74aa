#!/usr/bin/env bash
# Soak runs (not CI; docs/ROBUSTNESS.md has the figures):
#   1. unplug: the emulated V4L2 camera unplugged and replugged CYCLES times
#      (default 100) through the daemon's pipeline (umbrad_v4l2_test
#      RepeatedUnplugCyclesEachEndInCameraFound): every camera_lost matched
#      by a camera_found, resident memory from half way to the end < 1 MB.
#   2. replay: umbrad itself on recordings/demo/walk in a loop (`loop: true`,
#      as fast as it goes, no map files) until FRAMES frames (default 10^6),
#      its resident memory and status.json's whole-frame p50/p99 sampled
#      every 2 s and compared early and late. (`umbra replay` keeps every
#      frame's record for its summary, about 0.8 KB a frame: not a soak.)
#   scripts/soak.sh [unplug [CYCLES]] [replay [FRAMES]]    (default: both)
# After scripts/setup.sh. 10^6 frames take about 45 min on the idle 2-core
# machine (about 390 frames/s).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U=build/cli/umbra
OUT=out/soak
mkdir -p "$OUT"
what=("$@")
((${#what[@]})) || what=(unplug replay)

unplug() {
  local cycles=$1
  echo "[soak] unplug: $cycles cycles"
  UMBRA_SOURCE_DIR="$ROOT" UMBRA_BINARY_DIR="$ROOT/build" UMBRA_SOAK_CYCLES="$cycles" \
    build/tests/umbrad_v4l2_test --gtest_filter='*RepeatedUnplugCycles*' > "$OUT/unplug.log" 2>&1 ||
    { grep -E "Failure|Expected|Which" "$OUT/unplug.log" | head; echo "[soak] unplug: FAILED, see $OUT/unplug.log"; return 1; }
  grep "unplug cycles" "$OUT/unplug.log"
}

replay() {
  local frames=$1
  [[ -f out/demo/demo.model ]] || { mkdir -p out/demo; $U build scenes/demo/scene.yaml -o out/demo/demo.model -q; }
  rm -rf "$OUT/state" && mkdir -p "$OUT/state"
  cat > "$OUT/umbrad.yaml" <<YAML
# scripts/soak.sh: umbrad on recordings/demo/walk in a loop, as fast as it goes, no map files
state_dir: $ROOT/$OUT/state
defaults:
  scene: $ROOT/scenes/demo/scene.yaml
  model: $ROOT/out/demo/demo.model
  maps: {write: none}
  status: {interval_s: 1}
cameras:
  - name: soak
    source: $ROOT/recordings/demo/walk
    realtime: false
    loop: true
YAML
  echo "[soak] replay: umbrad, $frames frames ($(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg))"
  build/daemon/umbrad --config "$OUT/umbrad.yaml" > "$OUT/umbrad.log" 2>&1 &
  local pid=$! start=$SECONDS stopping=0
  : > "$OUT/samples.csv"
  while kill -0 "$pid" 2> /dev/null; do
    sleep 2
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$pid/status" 2> /dev/null || true)
    line=$(python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(s['frames_in'], s['frame_ms_p50'], s['frame_ms_p99'], s['events'], s.get('heap_in_use_mb', 0))" \
      "$OUT/state/soak/status.json" 2> /dev/null || true)
    [[ -n "$rss" && -n "$line" ]] && echo "$((SECONDS - start)) $rss $line" >> "$OUT/samples.csv"
    if [[ -n "$line" ]] && ((stopping == 0 && ${line%% *} >= frames)); then kill -TERM "$pid"; stopping=1; fi
  done
  wait "$pid" || { tail -5 "$OUT/umbrad.log"; echo "[soak] replay: umbrad exited non-zero"; return 1; }
  python3 - "$OUT/samples.csv" <<'PY'
import sys
rows = [l.split() for l in open(sys.argv[1]) if l.strip()]
rows = [r for r in rows if "None" not in r]  # status.json's null (no frame timed yet)
t = [int(r[0]) for r in rows]; rss = [int(r[1]) / 1024 for r in rows]; n = [int(r[2]) for r in rows]
p50 = [float(r[3]) for r in rows]; p99 = [float(r[4]) for r in rows]; ev = [int(r[5]) for r in rows]
heap = [float(r[6]) if len(r) > 6 else 0.0 for r in rows]
if len(rows) < 4: sys.exit("[soak] replay: too few samples")
# After the start-up (model load, noise set-up, allocator pools): from the first sample
# past a tenth of the run, and at least 30 s in, to the last.
warm = [i for i in range(len(t)) if t[i] >= max(30, t[-1] / 10)] or list(range(len(t)))
tenth = max(1, len(warm) // 10)
head, tail = warm[:tenth], warm[-tenth:]
mean = lambda v, idx: sum(v[i] for i in idx) / len(idx)
print(f"[soak] replay: {n[-1]} frames in {t[-1]} s ({n[-1] / max(1, t[-1]):.0f} frames/s), {ev[-1]} event lines; "
      f"resident memory {rss[warm[0]]:.1f} MB at {t[warm[0]]} s, {rss[-1]:.1f} MB at the end ({rss[-1] - rss[warm[0]]:+.2f} MB), "
      f"peak {max(rss):.1f} MB; heap in use {heap[warm[0]]:.1f} MB -> {heap[-1]:.1f} MB ({heap[-1] - heap[warm[0]]:+.2f}); whole-frame time p50/p99 (status.json, recent frames) {mean(p50, head):.2f}/{mean(p99, head):.2f} ms "
      f"early, {mean(p50, tail):.2f}/{mean(p99, tail):.2f} ms late")
PY
}

i=0
while ((i < ${#what[@]})); do
  case "${what[$i]}" in
    unplug) n=100; [[ "${what[$((i + 1))]:-}" =~ ^[0-9]+$ ]] && n=${what[$((i + 1))]} && ((i++)) || true; unplug "$n" ;;
    replay) n=1000000; [[ "${what[$((i + 1))]:-}" =~ ^[0-9]+$ ]] && n=${what[$((i + 1))]} && ((i++)) || true; replay "$n" ;;
    *) echo "usage: scripts/soak.sh [unplug [CYCLES]] [replay [FRAMES]]" >&2; exit 2 ;;
  esac
  ((i++)) || true
done
