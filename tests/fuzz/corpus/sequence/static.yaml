# The static companion of walk.yaml: same scene, light and sensor, nothing
# moves; only the sensor noise changes from frame to frame. Used to measure
# false alarms.
frames: 100
fps: 25
start_time: "2026-06-01T12:10:00Z"
kind: static
render_seed: common
