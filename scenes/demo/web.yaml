# The demo with the live web view (docs/WEB.md): the walk recording replayed
# in real time, over and over, and the page at http://127.0.0.1:8478/.
#   build/daemon/umbrad --config scenes/demo/web.yaml      (Ctrl-C stops it)
# The model is the one scripts/demo.sh builds (built here if missing, about
# 15 s). State goes to out/demo/web/demo/. Paths are relative to this file.
state_dir: ../../out/demo/web
defaults:
  scene: scene.yaml
  model: ../../out/demo/demo.model
  realtime: true
  loop: true
  maps: {write: none}
cameras:
  - name: demo
    source: ../../recordings/demo/walk
http:
  listen: 127.0.0.1:8478
