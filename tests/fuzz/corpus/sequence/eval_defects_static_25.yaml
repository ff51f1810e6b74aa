# 1000 frames of the static demo scene through an 8-bit sRGB sensor with the
# defects of a real camera: 1% PRNU, 10 hot pixels, 2% light flicker at
# 100 Hz (50 Hz mains) beating against 25 fps. Common render seed: only
# the sensor noise changes from frame to frame.
frames: 1000
fps: 25
start_time: "2026-06-01T12:10:00Z"
kind: static
render_seed: common
