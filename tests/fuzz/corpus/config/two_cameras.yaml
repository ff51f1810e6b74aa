state_dir: state
log_level: debug
defaults:
  scene: scene.yaml
  realtime: false
  maps: {write: every, every: 5}
  filter: {kind: mean, window: 4}
cameras:
  - name: a
    source: frames
    reference: {policy: ema, frames: 3}
  - name: b-2
    source: v4l2:/dev/video9
    fps: 0
    hooks: {on_start: [/bin/true, --x], timeout_s: 1}
