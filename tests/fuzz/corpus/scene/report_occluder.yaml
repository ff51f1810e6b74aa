# The report's test sequence (scripts/make_report_frames.sh): a person-sized
# dark silhouette (15 x 30 degrees, 5% transmission) standing on the horizon
# of the park HDRI, absent on frame 0 (the reference) and sweeping azimuth
# 30 -> 300 degrees over frames 1-8. One render seed for every frame (common
# random numbers): the renderer's Monte Carlo error is the same in every frame
# and cancels in the differences, as a real scene's static part does. Frames
# are rendered noise-free and linear; `umbra report` applies the sensor noise.
frames: 9
fps: 25
start_time: "2026-06-01T12:00:00Z"
kind: distant_occluder
render_seed: common
present_frames: [1, 8]
azimuth_start_deg: 30
azimuth_end_deg: 300
elevation_deg: [0, 30]
width_deg: 15
transmission: 0.05
