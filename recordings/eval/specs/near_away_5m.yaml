# A person (1.75 m x 0.45 m capsule, albedo 0.1) walking past at 5 m,
# on the side away from the sun (azimuth 30 deg): it blocks sky only; the path is a straight line sweeping +-25 deg of azimuth seen
# from the origin, one frame per position (11 positions) after 5 empty
# reference frames; independent renderer seeds (near-field evaluation,
# docs/NEAR_FIELD.md).
frames: 16
fps: 1
start_time: "2026-06-01T12:30:00Z"
kind: walking_occluder
render_seed: per_frame
path_start: [5.4959, 0.4808]
path_end: [3.1644, 4.5192]
present_frames: [5, 15]
