# umbrad with the experimental near-field model (docs/NEAR_FIELD.md) on the
# bundled near_sun recording: a person walking past 2 m away across the low
# sun. The environment behind them is the site's sky (the park HDRI at the
# model's 32 x 64, recordings/demo/truth_env.exr, made at exposure 0.5; the
# recording is at 1.2, so times 2.4) rather than the reference's absolute
# estimate, which misplaces the light. Events carry kind: near, distance_m and
# position_m; `umbra replay scenes/demo/near.yaml recordings/demo/near_sun
# --out DIR` draws the path from above in DIR/tracking.png.
state_dir: ../../out/demo/umbrad
defaults:
  scene: scene.yaml
  model: ../../out/demo/demo.model
  realtime: true
  maps: {write: events}
  near_field: {enabled: true, environment: ../../recordings/demo/truth_env.exr, environment_scale: 2.4}
cameras:
  - name: near
    source: ../../recordings/demo/near_sun
