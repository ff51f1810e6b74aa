# 200 noise-only frames: nothing changes; the renderer's seed differs per frame
# (independent Monte Carlo noise, which our own noise model does not describe).
frames: 200
fps: 25
start_time: "2026-06-01T12:10:00Z"
kind: static
render_seed: per_frame
