# out/eval/distant_walk_sun's occluder (across the sun) frames after 120 noise-only frames of null200
# (out/eval/distant_walk_sun_long, joined by scripts/compose_eval_recording.py): the
# same harsh settings, with event-free maps for the empirical null to learn
# from before the occluder comes.
state_dir: ../../out/eval/state
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1.0e-3}
  events: {min_frames: 1}
  maps: {write: none}
cameras:
  - name: distant
    source: ../../out/eval/distant_walk_sun_long
