# Four cameras in one umbrad (scripts/bench_cameras.sh runs it longer): the demo model and
# the walk recording each, paced at its 25 fps, umbrad's defaults otherwise.
state_dir: ../../out/bench/four
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  realtime: true
  maps: {write: none}
cameras:
  - {name: cam1, source: ../../recordings/demo/walk}
  - {name: cam2, source: ../../recordings/demo/walk}
  - {name: cam3, source: ../../recordings/demo/walk}
  - {name: cam4, source: ../../recordings/demo/walk}
