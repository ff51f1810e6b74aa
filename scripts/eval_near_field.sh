#!/usr/bin/env bash
# The near-field model's figures (docs/NEAR_FIELD.md): replays the bundled
# walk, the walking people, the composited distant occluders and the box in
# view (scripts/make_eval_recordings.sh)
# with near_field on, with the reference's estimated environment and with
# the surveyed sky, and prints per run: events started, how many fitted
# frames were taken as near, the median azimuth and distance errors of the
# near frames against the truth, and the fit's cost per fitted frame.
# Results go to out/eval/replay/near_NAME/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/eval_replay.sh"
run() {  # NAME CONFIG RECORDING
  local name=$1 rec=$3
  replay_into "$@" || return 0
  python3 - "$name" "$OUT/$name" "$rec" <<'PY'
import csv, json, math, re, statistics, sys
name, d, rec = sys.argv[1:4]
s = json.load(open(d + "/summary.json"))
types = [json.loads(line)["type"] for line in open(d + "/events.jsonl")]
starts, unexplained = types.count("start"), types.count("unexplained_change")
def truth(frame):
    try:
        text = open(f"{rec}/truth/frame_{frame:05d}.yaml").read()
    except OSError:
        return None
    m = re.search(r"position_m: \[([-\d.e+]+), ([-\d.e+]+)", text)
    return (float(m.group(1)), float(m.group(2))) if m else None
fitted = near = 0
az_err, dist_err, cost = [], [], []
for r in csv.DictReader(open(d + "/frames.csv")):
    if r["near_fitted"] != "1":
        continue
    fitted += 1
    cost.append(float(r["near_ms"]))
    if r["near"] != "1":
        continue
    near += 1
    p = truth(int(r["frame"]))
    if p:
        az = math.degrees(math.atan2(p[1], p[0])) % 360
        az_err.append(abs((float(r["near_azimuth_deg"]) - az + 180) % 360 - 180))
        dist_err.append(abs(float(r["near_distance_m"]) - math.hypot(*p)) / math.hypot(*p))
med = lambda v, f: (f % statistics.median(v)) if v else "-"
print(f"{name}: {starts} events, {unexplained} unexplained_change; {near} of {fitted} fitted frames near; near azimuth error median "
      f"{med(az_err, '%.2f')} deg, distance error median {med([100 * e for e in dist_err], '%.0f')} %; "
      f"fit {med(cost, '%.0f')} ms per fitted frame; tracked {s['tracked_frames']}/{s['detectable_frames']}")
PY
}
run near_walk scenes/eval/near_walk.yaml recordings/demo/walk
run near_walk_survey scenes/eval/near_walk_survey.yaml recordings/demo/walk
run near_distant_walk scenes/eval/near_distant_walk.yaml out/eval/distant_walk
run near_distant_walk_survey scenes/eval/near_distant_walk_survey.yaml out/eval/distant_walk
run near_distant_walk_wide scenes/eval/near_distant_walk_wide.yaml out/eval/distant_walk_wide
run near_distant_walk_wide_survey scenes/eval/near_distant_walk_wide_survey.yaml out/eval/distant_walk_wide
run near_near_box scenes/eval/near_near_box.yaml out/eval/near_box
# The walking people at 2, 3 and 5 m (one frame per position after a
# 5-frame reference: the distant-walk settings), each with the estimated
# environment and with the surveyed sky; their configs are written here.
mkdir -p out/eval/replay/configs
for kind in sun away; do
  for d in 2 3 5; do
    name="near_${kind}_${d}m"
    for env in estimated survey; do
      config="out/eval/replay/configs/${name}_${env}.yaml"
      extra=""
      if [[ $env == survey ]]; then extra=", environment: $ROOT/recordings/demo/truth_env.exr, environment_scale: 2.4"; fi
      cat > "$config" <<YAML
state_dir: $ROOT/out/eval/state_near
defaults:
  scene: $ROOT/scenes/demo/scene.yaml
  model: $ROOT/out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1.0e-3}
  events: {min_frames: 1}
  maps: {write: none}
  near_field: {enabled: true$extra}
cameras:
  - name: near
    source: $ROOT/out/eval/$name
YAML
      run "${name}_${env}" "$config" "out/eval/$name"
    done
  done
done
