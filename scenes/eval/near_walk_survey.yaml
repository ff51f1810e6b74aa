# The bundled walk with the near-field model given the site's sky: the
# recordings' park HDRI area-averaged to the model's 32 x 64
# (recordings/demo/truth_env.exr, made at exposure 0.5; the walk was
# rendered at 1.2, so times 2.4), as a user would survey a site once with a
# 360-degree photo, instead of the reference frame's absolute estimate.
state_dir: ../../out/eval/state_near
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  realtime: false
  maps: {write: none}
  near_field: {enabled: true, environment: ../../recordings/demo/truth_env.exr, environment_scale: 2.4}
cameras:
  - name: walk
    source: ../../recordings/demo/walk
