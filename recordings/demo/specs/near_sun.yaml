# A person (capsule 1.75 m x 0.45 m, albedo 0.1) walks past the demo scene
# 2.0-2.2 m from the bunny, across the low sun (azimuth about 210 deg,
# elevation about 15 deg), so that their shadow sweeps the view; outside the
# camera's view. 25 fps; absent on frames 0-24 (the daemon's reference),
# walking 1.87 m at 1.2 m/s on frames 25-63 (azimuth 185 to 235 deg), gone
# on 64-74. The near-field model's short recording (docs/NEAR_FIELD.md); the
# camera and renderer settings are the walk's (common random numbers).
frames: 75
fps: 25
start_time: "2026-06-01T12:30:00Z"
kind: walking_occluder
render_seed: common
path_start: [-2.198, -0.192]
path_end: [-1.266, -1.808]
present_frames: [25, 63]
