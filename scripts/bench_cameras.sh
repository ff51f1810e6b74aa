#!/usr/bin/env bash
# Live latency of umbrad with N cameras in one process (default 1 and 4):
# each camera replays recordings/demo/walk looped to FRAMES frames (default
# 1000: 40 s at its 25 fps), paced as a camera would deliver them
# (realtime: true), umbrad's defaults otherwise, the noise-propagation cache
# warm (one run forms it first). Prints, per camera, frames in / solved /
# skipped and the whole-frame p50/p99 from its status.json, and the process's
# max RSS. scenes/bench/four_cameras.yaml is the same set-up on the walk as it
# is (175 frames), for a quick look.
#   scripts/bench_cameras.sh [FRAMES] [N...]   (after scripts/setup.sh and the demo model build)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
FRAMES="${1:-1000}"
shift || true
COUNTS=("$@")
((${#COUNTS[@]})) || COUNTS=(1 4)
UMBRAD=build/daemon/umbrad
[[ -f out/demo/demo.model ]] || build/cli/umbra build scenes/demo/scene.yaml -o out/demo/demo.model -q
source scripts/loop_walk.sh
loop_walk "$FRAMES"
REC="$LOOPED"
export UMBRA_CACHE_DIR="$ROOT/out/bench/cache"
echo "machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
for n in "${COUNTS[@]}"; do
  dir="out/bench/cameras$n"
  rm -rf "$dir"
  mkdir -p "$dir"
  {
    echo "state_dir: state"
    echo "defaults:"
    echo "  scene: $ROOT/scenes/demo/scene.yaml"
    echo "  model: $ROOT/out/demo/demo.model"
    echo "  realtime: true"
    echo "  maps: {write: none}"
    echo "cameras:"
    for ((c = 1; c <= n; c++)); do echo "  - {name: cam$c, source: $ROOT/$REC}"; done
  } > "$dir/umbrad.yaml"
  /usr/bin/time -f "%e %M" -o "$dir/time" "$UMBRAD" --config "$dir/umbrad.yaml" > "$dir/log" 2>&1 ||
    { tail -5 "$dir/log"; exit 1; }
  read -r wall rss < "$dir/time"
  echo "$n camera(s), $FRAMES frames each at 25 fps: wall $wall s, max RSS $((rss / 1024)) MB"
  for ((c = 1; c <= n; c++)); do
    python3 - "$dir/state/cam$c/status.json" "cam$c" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"  {sys.argv[2]}: {s['frames_in']} in, {s['frames_solved']} solved, {s['frames_skipped']} skipped; "
      f"frame p50 {s['frame_ms_p50']:.2f} ms, p99 {s['frame_ms_p99']:.2f} ms; solve p99 {s['solve_ms_p99']:.2f} ms")
PY
  done
done
