# The detector's false-alarm check: noise-only frames (out/eval/null200, made
# by scripts/make_eval_recordings.sh), every event is a false alarm. Single
# frames, no temporal filter, one frame starts an event: the harshest use.
state_dir: ../../out/eval/state
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1e-2}
  events: {min_frames: 1}
  maps: {write: none}
cameras:
  - name: noise
    source: ../../out/eval/null200
