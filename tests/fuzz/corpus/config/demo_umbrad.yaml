# umbrad on the bundled demo: the demo scene's model, replaying the walking
# occluder recording at its recorded rate (25 fps, 175 frames: 7 s) as a camera would
# deliver it. `bash scripts/demo.sh` runs it; state (events.jsonl, maps/,
# status.json) goes to out/demo/umbrad/demo/. Paths are relative to this file.
state_dir: ../../out/demo/umbrad
defaults:
  scene: scene.yaml
  model: ../../out/demo/demo.model
  realtime: true
  maps: {write: events}
cameras:
  - name: demo
    source: ../../recordings/demo/walk
