#!/usr/bin/env bash
# Replays the detector's evaluation recordings (scripts/make_eval_recordings.sh
# renders them into out/eval/) and the bundled demo recordings, and prints one
# line per run: events started, false-alarm events, tracking, the noise sigma
# and the false-alarm rate configured / measured with the threshold in use.
# Results go to out/eval/replay/NAME/ (summary.md, events.jsonl, frames.csv).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/eval_replay.sh"
run() {  # NAME MODEL_OR_CONFIG RECORDING
  local name=$1
  replay_into "$@" || return 0
  python3 - "$name" "$OUT/$name" <<'PY'
import json, sys
name, d = sys.argv[1], sys.argv[2]
s = json.load(open(d + "/summary.json"))
st = json.load(open(d + "/status.json"))
types = {}
for line in open(d + "/events.jsonl"):
    t = json.loads(line)["type"]
    types[t] = types.get(t, 0) + 1
extra = ", ".join(f"{k} {v}" for k, v in sorted(types.items()) if k not in ("start", "update", "end"))
track = (f"tracked {s['tracked_frames']}/{s['detectable_frames']}, median error {s['median_error_deg']} deg, "
         if s["detectable_frames"] else "")
print(f"{name}: {s['solved']} solved frames, {s['events']} events ({s['false_alarm_events']} without an occluder)"
      f"{', ' + extra if extra else ''}; {track}noise sigma {st['noise_sigma']:.4g}; false alarms per map "
      f"configured {s['false_alarm_configured']:g}, measured {s['false_alarm_measured']:.3g} on {s['null_maps']} "
      f"null maps, threshold |z| >= {s['threshold_z']:.2f} ({s['threshold_method']}); solve p50 {s['solve_ms_p50']} ms")
PY
}
run null_1e-3 scenes/eval/null_1e-3.yaml out/eval/null200
run null_1e-2 scenes/eval/null_1e-2.yaml out/eval/null200
run distant_walk scenes/eval/distant_walk.yaml out/eval/distant_walk
run distant_walk_wide scenes/eval/distant_walk_wide.yaml out/eval/distant_walk_wide
run distant_walk_long scenes/eval/distant_walk_long.yaml out/eval/distant_walk_long
run distant_walk_wide_long scenes/eval/distant_walk_wide_long.yaml out/eval/distant_walk_wide_long
run distant_walk_sun_long scenes/eval/distant_walk_sun_long.yaml out/eval/distant_walk_sun_long
run defects_static_25 out/demo/demo.model out/eval/defects_static_25
run defects_static_30 out/demo/demo.model out/eval/defects_static_30
run defects_walk_30 out/demo/demo.model out/eval/defects_walk_30
run walk out/demo/demo.model recordings/demo/walk
run static out/demo/demo.model recordings/demo/static
run near_box scenes/eval/near_box.yaml out/eval/near_box
