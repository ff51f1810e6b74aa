# The demo walk (a person, capsule 1.75 m x 0.45 m, walking past 2.5-2.9 m
# from the bunny outside the camera's view, frames 25-149 of 175) through the
# defect camera of defects_static_30: 8-bit sRGB, 1% PRNU, 10 hot pixels, 2%
# light flicker at 100 Hz beating against 30 fps. Common render seed: the
# sensor noise and the defects' flicker change from frame to frame.
frames: 175
fps: 30
start_time: "2026-06-01T12:20:00Z"
kind: walking_occluder
render_seed: common
path_start: [2.5, -1.5]
path_end: [2.5, 1.5]
present_frames: [25, 149]
