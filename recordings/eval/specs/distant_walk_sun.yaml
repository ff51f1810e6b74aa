# A distant occluder (15 deg wide, elevation 0-30 deg, 5% transmission)
# walking the horizon 160-270 deg, across the sun (216 deg, 20 deg up), one frame per position (11 positions, 11 deg
# apart), after 5 empty reference frames; independent renderer seeds.
frames: 16
fps: 1
start_time: "2026-06-01T12:20:00Z"
kind: distant_occluder
render_seed: per_frame
azimuth_start_deg: 160
azimuth_end_deg: 270
elevation_deg: [0, 30]
width_deg: 15
transmission: 0.05
present_frames: [5, 15]
