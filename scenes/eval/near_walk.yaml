# The bundled walk (a 1.75 m capsule walking past at 2.5-2.9 m) with the
# near-field model on (docs/NEAR_FIELD.md), the environment behind it the
# reference's absolute estimate; near_walk_survey.yaml gives it the sky instead.
state_dir: ../../out/eval/state_near
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  realtime: false
  maps: {write: none}
  near_field: {enabled: true}
cameras:
  - name: walk
    source: ../../recordings/demo/walk
