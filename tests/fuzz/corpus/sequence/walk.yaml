# A person (capsule 1.75 m x 0.45 m, albedo 0.1) walks past the demo scene
# at 0.6 m/s, 2.5-2.9 m from the bunny, outside the camera's view; the
# camera runs at 25 fps. Absent on frames 0-24 (the daemon's reference),
# walking from (2.5, -1.5) to (2.5, 1.5) on frames 25-149 (azimuth -31 to
# +31 degrees, 0.5 degrees per frame), gone again on frames 150-174. The
# renderer uses common random numbers (one seed for every frame), so its
# Monte Carlo error is the same in every frame, as a real scene's static part
# is; the sensor noise is drawn anew per frame.
frames: 175
fps: 25
start_time: "2026-06-01T12:00:00Z"
kind: walking_occluder
render_seed: common
path_start: [2.5, -1.5]
path_end: [2.5, 1.5]
present_frames: [25, 149]
