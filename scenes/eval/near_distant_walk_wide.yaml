# near_field on (estimated environment): the composited distant occluder must stay `distant`.
# The stronger distant occluder (out/eval/distant_walk_wide: 30 deg wide,
# 0-45 deg high, opaque) walking the horizon 0-110 deg, one frame per
# position, after a 5-frame reference.
state_dir: ../../out/eval/state_near
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  # A loose threshold, so that the fit runs on the occluder frames (their change is at z 3.7-5.7,
  # below the 1e-3 threshold): how it classifies is the question, not whether an event starts.
  detection: {false_alarm: 0.5}
  events: {min_frames: 1}
  maps: {write: none}
  near_field: {enabled: true}
cameras:
  - name: distant
    source: ../../out/eval/distant_walk_wide
