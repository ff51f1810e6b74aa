# A person (1.75 m x 0.45 m capsule, albedo 0.1) walking past at 3 m,
# across the low sun (azimuth about 210 deg, elevation about 15 deg): its shadow sweeps the view; the path is a straight line sweeping +-25 deg of azimuth seen
# from the origin, one frame per position (11 positions) after 5 empty
# reference frames; independent renderer seeds (near-field evaluation,
# docs/NEAR_FIELD.md).
frames: 16
fps: 1
start_time: "2026-06-01T12:30:00Z"
kind: walking_occluder
render_seed: per_frame
path_start: [-3.2975, -0.2885]
path_end: [-1.8986, -2.7115]
present_frames: [5, 15]
