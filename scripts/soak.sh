#!/usr/bin/env bash
# Soak runs (not CI; docs/ROBUSTNESS.md has the figures):
#   1. unplug: the emulated V4L2 camera unplugged and replugged CYCLES times
#      (default 100) through the daemon's pipeline (umbrad_v4l2_test
#      RepeatedUnplugCyclesEachEndInCameraFound): every camera_lost matched
#      by a camera_found, resident memory from half way to the end < 1 MB.
#   2. replay: recordings/demo/walk looped to FRAMES frames (default 10^6)
#      through `umbra replay` (batched, no map files), its resident memory
#      sampled every 2 s, and the per-frame time of the first and last tenth
#      of the frames compared (frames.csv total_ms).
#   scripts/soak.sh [unplug [CYCLES]] [replay [FRAMES]]    (default: both)
# After scripts/setup.sh. The replay of 10^6 frames takes about 1.5-2 h on the
# 2-core machine (it runs at 150-250 frames/s).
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
  local frames=$1 rec="$OUT/walk$1"
  [[ -f out/demo/demo.model ]] || { mkdir -p out/demo; $U build scenes/demo/scene.yaml -o out/demo/demo.model -q; }
  if [[ ! -f "$rec/recording.yaml" ]]; then
    python3 - "$ROOT/recordings/demo/walk" "$rec" "$frames" <<'PY'
import os, sys
src, dst, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
os.makedirs(dst, exist_ok=True)
for i in range(n):
    link = os.path.join(dst, "frame_%07d.png" % i)
    if not os.path.lexists(link):
        os.symlink(os.path.join(src, "frame_%05d.png" % (i % 175)), link)
with open(os.path.join(dst, "recording.yaml"), "w") as f:
    f.write(f"# recordings/demo/walk looped to {n} frames (scripts/soak.sh)\nfps: 25\n"
            f"start_time: \"2026-06-01T12:00:00Z\"\nframes: {{pattern: \"frame_%07d.png\", count: {n}}}\n"
            "encoding: srgb\nbit_depth: 8\n")
PY
  fi
  echo "[soak] replay: $frames frames ($(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg))"
  rm -rf "$OUT/replay"
  $U replay scenes/bench/replay.yaml "$rec" --out "$OUT/replay" > "$OUT/replay.log" 2>&1 &
  local pid=$! start=$SECONDS
  : > "$OUT/rss.csv"
  while kill -0 "$pid" 2> /dev/null; do
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$pid/status" 2> /dev/null || true)
    [[ -n "$rss" ]] && echo "$((SECONDS - start)),$rss" >> "$OUT/rss.csv"
    sleep 2
  done
  wait "$pid" || { tail -5 "$OUT/replay.log"; echo "[soak] replay: FAILED"; return 1; }
  python3 - "$OUT/rss.csv" "$OUT/replay/frames.csv" "$OUT/replay/summary.json" <<'PY'
import csv, json, sys
samples = [tuple(map(int, l.split(","))) for l in open(sys.argv[1]) if "," in l]
rss = [kb / 1024 for _, kb in samples]
rows = [float(r["total_ms"]) for r in csv.DictReader(open(sys.argv[2])) if r["kind"] == "solved"]
s = json.load(open(sys.argv[3]))
def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")
tenth = max(1, len(rows) // 10)
first, last = rows[:tenth], rows[-tenth:]
# The trend after the start-up (model load, noise set-up, the first batches): from the first
# sample past a tenth of the run, and at least 30 s in, to the last.
duration = samples[-1][0] if samples else 0
warm = [kb / 1024 for t, kb in samples if t >= max(30, duration / 10)]
trend = (f"{warm[-1] - warm[0]:+.2f} MB from {max(30, duration // 10)} s to the end ({duration} s)"
         if len(warm) >= 2 else "the run is too short for a trend")
print(f"[soak] replay: {s['solved']} frames solved at {s['fps']} frames/s, {s['events']} events; resident memory "
      f"{max(rss):.1f} MB peak, {trend}; "
      f"per-frame time p50/p99 {pct(first, .5):.2f}/{pct(first, .99):.2f} ms in the first tenth, "
      f"{pct(last, .5):.2f}/{pct(last, .99):.2f} ms in the last")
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
