# A distant occluder (the supplement's Fig. 4 model): a person-sized dark
# silhouette (15 degrees wide, elevation 0-30 degrees, 5% transmission)
# composited into the HDRI, absent on frame 0 and moving from azimuth 60 to
# 240 degrees over frames 1-4. 16-bit frames with mild noise: the single
# frame pairs `umbra diff` is shown on (truth/diff_*.exr has the true
# differential map at the model's resolution).
frames: 5
fps: 1
start_time: "2026-06-01T12:20:00Z"
kind: distant_occluder
render_seed: common
azimuth_start_deg: 60
azimuth_end_deg: 240
elevation_deg: [0, 30]
width_deg: 15
transmission: 0.05
present_frames: [1, 4]
