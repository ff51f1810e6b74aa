# near_field on (estimated environment): the composited distant occluder must stay `distant`.
# The stronger distant occluder (out/eval/distant_walk_wide: 30 deg wide,
# 0-45 deg high, opaque) walking the horizon 0-110 deg, one frame per
# position, after a 5-frame reference; the settings of the false-alarm check.
state_dir: ../../out/eval/state_near
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1.0e-3}
  events: {min_frames: 1}
  maps: {write: none}
  near_field: {enabled: true}
cameras:
  - name: distant
    source: ../../out/eval/distant_walk_wide
