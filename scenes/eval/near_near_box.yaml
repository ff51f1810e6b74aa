# near_field on: a box in view is still an unexplained_change, not a near person.
# A box appearing in view 0.45 m behind the bunny (out/eval/near_box, made by
# scripts/make_eval_recordings.sh): one unexplained_change, no occluder event.
# The same harsh settings as the false-alarm check.
state_dir: ../../out/eval/state_near
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  reference: {policy: fixed, frames: 5}
  filter: {kind: none}
  detection: {false_alarm: 1e-3}
  events: {min_frames: 1}
  maps: {write: none}
  near_field: {enabled: true}
cameras:
  - name: near
    source: ../../out/eval/near_box
